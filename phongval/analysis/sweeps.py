"""Plots of a batch's sweeps: the fitted shininess n, with its 68% interval, and FLIP against each swept parameter.

A batch manifest sweeps one BSDF parameter (a roughness alpha, say) over a set of values. Its table row per job and
material (batch._rows) carries the swept value in the column "param:<bsdf>.<param>". For each swept parameter, the
rows that differ only in its value form a series (same scene, material, integrator and spp, every other swept value
equal). Where the parameter is a microfacet roughness (its name ends in "alpha"), the n panel also draws Walter et
al. 2007's conversion for the classic (mirror-vector) Phong exponent, (2 / alpha^2 - 2) / 4 (lobe.mirror_phong_exponent),
so a reader sees where the fitted n follows it and where it departs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

MIN_POINTS = 2  # a series needs at least this many distinct swept values to be drawn


LOG_SPAN = 4.0  # an axis is logarithmic when its positive values span at least this ratio


@dataclass
class SweepSeries:
    """One material's fits along one swept parameter, sorted by the swept value."""

    param: str
    label: str
    x: list = field(default_factory=list)
    n: list = field(default_factory=list)  # the optimum; None where the chosen model has no specular term
    n_lo68: list = field(default_factory=list)
    n_hi68: list = field(default_factory=list)
    flip: list = field(default_factory=list)


def _num(v) -> float | None:
    """A finite float, else None (the table holds None, '' or NaN for a value that does not exist)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def sweep_series(rows: list[dict], param_columns) -> dict[str, list[SweepSeries]]:
    """{param: [series]} from the batch table's rows (status "ok" only), one series per (scene, material,
    integrator, spp, the other swept values) with at least MIN_POINTS distinct values of the parameter."""
    out = {}
    for param in param_columns:
        col = f"param:{param}"
        groups: dict[tuple, list[dict]] = {}
        for r in rows:
            if r.get("status") != "ok" or _num(r.get(col)) is None:
                continue
            others = tuple((p, str(r.get(f"param:{p}"))) for p in param_columns if p != param)
            key = (r["scene"], r["material"], r["integrator"], int(r["spp"]), others)
            groups.setdefault(key, []).append(r)
        series = []
        for (scene, material, integrator, spp, others), members in groups.items():
            members = sorted(members, key=lambda r: _num(r[col]))
            if len({_num(r[col]) for r in members}) < MIN_POINTS:
                continue
            extra = "".join(f", {p}={v}" for p, v in others)
            s = SweepSeries(param=param, label=f"{scene}: {material} ({integrator}, {spp} spp{extra})")
            for r in members:
                s.x.append(_num(r[col]))
                s.n.append(_num(r.get("n")))
                s.n_lo68.append(_num(r.get("n_lo68")))
                s.n_hi68.append(_num(r.get("n_hi68")))
                s.flip.append(_num(r.get("flip")))
            series.append(s)
        if series:
            out[param] = series
    return out
