"""A batch sweep's figures: each fitted parameter against the swept BSDF parameter, with error bars."""

from __future__ import annotations

import os

import numpy as np

from ..analysis.sweeps import LOG_SPAN, SweepSeries, sweep_series
from ..bsdf.conversion import mirror_phong_exponent
from .figure import pyplot, save_figure, timed


def _log_axis(values) -> bool:
    v = [x for x in values if x is not None]
    return bool(v) and min(v) > 0 and max(v) / min(v) >= LOG_SPAN


def _errorbars(s: SweepSeries):
    """(x, n, [below, above]) of the points that have an optimum n; a missing interval is a zero-length bar."""
    pts = [(x, n, lo, hi) for x, n, lo, hi in zip(s.x, s.n, s.n_lo68, s.n_hi68) if n is not None]
    if not pts:
        return None
    x, n, lo, hi = (np.array([p[i] if p[i] is not None else p[1] for p in pts], dtype=float) for i in range(4))
    return x, n, np.vstack([np.maximum(n - lo, 0), np.maximum(hi - n, 0)])


@timed
def plot_sweep(param: str, series: list[SweepSeries]):
    """The figure of one swept parameter: n [68%] against it (with Walter's curve for a roughness), FLIP beside."""
    plt = pyplot()
    fig, (ax_n, ax_f) = plt.subplots(1, 2, figsize=(11, 4.2))
    from matplotlib.ticker import NullFormatter

    xs = [x for s in series for x in s.x]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, s in enumerate(series):
        c = colours[i % len(colours)]  # one colour per series in both panels
        bars = _errorbars(s)
        if bars is not None:
            ax_n.errorbar(bars[0], bars[1], yerr=bars[2], marker="o", ms=4, capsize=3, color=c, label=s.label)
        fx = [(x, f) for x, f in zip(s.x, s.flip) if f is not None]
        if fx:
            ax_f.plot(*zip(*fx), marker="o", ms=4, color=c, label=s.label)
    if param.split(".")[-1].lower().endswith("alpha"):
        a = np.geomspace(min(xs), max(xs), 200) if _log_axis(xs) else np.linspace(min(xs), max(xs), 200)
        a = a[(a > 0) & (a < 1)]  # the conversion gives n > 0 for alpha < 1 only
        if a.size:
            ax_n.plot(a, mirror_phong_exponent(a), "k--", lw=1, label="Walter 2007: (2/alpha^2 - 2) / 4")
    for ax in (ax_n, ax_f):
        ax.set_xlabel(param)
        if _log_axis(xs):
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ticks = sorted(set(xs))  # the swept values themselves, labelled
            ax.set_xticks(ticks, [f"{t:g}" for t in ticks], fontsize=8)
        ax.grid(alpha=0.3)
    if _log_axis([n for s in series for n in s.n] + [n for s in series for n in s.n_lo68]):
        ax_n.set_yscale("log")
    ax_n.set_ylabel("fitted n (68% interval)")
    ax_f.set_ylabel("FLIP (mean)")
    ax_n.set_title(f"shininess against {param}")
    ax_f.set_title(f"FLIP against {param}")
    ax_n.legend(fontsize=7)
    ax_f.legend(fontsize=7)
    fig.tight_layout()
    return fig


@timed
def write_sweep_plots(out: str, rows: list[dict], param_columns) -> list[tuple[str, str, bytes]]:
    """Write sweep_<param>.png into `out` for every swept parameter with a series; [(param, file name, png)]."""
    written = []
    for param, series in sweep_series(rows, param_columns).items():
        name = "sweep_" + "".join(c if c.isalnum() or c in "._-" else "_" for c in param) + ".png"
        written.append((param, name, save_figure(plot_sweep(param, series), os.path.join(out, name))))
    return written
