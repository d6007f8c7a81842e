"""The posterior's corner plot, drawn by the `corner` package."""

from __future__ import annotations

import math

import numpy as np

from .figure import pyplot, save_figure, timed

KNOWN_COLOUR = "#228833"  # the known answer's lines (green: the optimum's are red)


@timed
def figure_corner(fit, path: str, known: dict | None = None) -> bytes | None:
    """The posterior's corner plot (the `corner` package): the lower triangle of the green channel's K_A, K_D, K_S,
    log10 n and log10 sigma_model, the fitted optimum marked, the 68% and 95% levels (contours enclosing that share
    of the samples in 2-D, dashed interval bounds in 1-D), each diagonal titled with its median and 68% interval;
    known: {parameter: value} of answers the BSDF gives (a Lambertian's K_D = rho/pi), marked in KNOWN_COLOUR.
    Written as PNG to `path`; returns its bytes, or None when the fit holds fewer than 10 posterior samples."""
    samples = fit.correlations.get("samples_thinned")
    samples = np.asarray(samples if samples is not None else [], dtype=float)
    names = fit.correlations.get("names") or []
    if samples.ndim != 2 or len(samples) < 10:
        return None
    want = [n for n in ("k_a.g", "k_d.g", "k_s.g", "log10_n", "log10_sigma_model") if n in names]
    if not want:
        return None
    data = samples[:, [names.index(n) for n in want]]
    def optimum_of(name: str) -> float | None:
        if name.startswith("log10_"):
            value = fit.params.value(name[len("log10_"):])
            return math.log10(value) if value else None
        return fit.params.value(name)

    truths = [optimum_of(n) for n in want]
    # every panel spans its samples, the optimum and a known answer; a parameter the walkers did not move (pinned
    # at a bound) gets a small span of its own, since corner refuses an empty range
    marks = [(known or {}).get(n) for n in want]
    span = []
    for col, t, k in zip(data.T, truths, marks):
        lo, hi = float(col.min()), float(col.max())
        for v in (t, k):  # the optimum and a known answer stay inside the panel, however far
            if v is not None and math.isfinite(v):
                lo, hi = min(lo, v), max(hi, v)
        pad = 0.02 * (hi - lo) if hi > lo else 1e-6 * max(abs(lo), 1e-12)
        span.append((lo - pad, hi + pad))
    plt = pyplot()
    # imported here, after pyplot() chose the Agg backend: corner imports matplotlib, which this module loads lazily
    import corner

    k = len(want)
    fig, _ = plt.subplots(k, k, figsize=(5.12, 5.12))
    corner.corner(data, fig=fig, bins=30, range=span, labels=want, label_kwargs={"fontsize": 6},
                  truths=truths, truth_color="#cc3311", color="#4477aa", levels=(0.68, 0.95),
                  quantiles=(0.025, 0.16, 0.84, 0.975), plot_datapoints=True, quiet=True, max_n_ticks=3,
                  show_titles=True, title_quantiles=(0.16, 0.5, 0.84), title_fmt=".3g", title_kwargs={"fontsize": 5},
                  data_kwargs={"alpha": 0.15, "ms": 1.0}, hist_kwargs={"linewidth": 0.8})
    if any(m is not None for m in marks):
        corner.overplot_lines(fig, marks, color=KNOWN_COLOUR, lw=1.6)
    for ax in fig.axes:
        ax.tick_params(labelsize=5)
    fig.subplots_adjust(left=0.12, right=0.92, bottom=0.12, top=0.93, wspace=0.06, hspace=0.18)
    return save_figure(fig, path)
