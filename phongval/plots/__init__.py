"""The plotting layer: every matplotlib call of phongval, and nothing else (colour-science's colour/plotting is the
model). No computing module imports matplotlib or this package; the report and the pipeline do. Agg is set up once,
in `figure.pyplot`.

- `maps`: reference, Phong and residual images, the exact split; `angles`: residuals by angle; `corner`: the
  posterior; `spp`: error against run time;
- `lobes`, `albedo`, `halfdiff`: the BSDF-space view; `study`: the time study; `sweeps`: batch sweeps.
"""
