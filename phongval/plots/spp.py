"""The error-against-run-time figure of a material page (spp.png), from phongval.analysis.spp's history."""

from __future__ import annotations

import math

import numpy as np

from ..analysis.spp import WIDTH_PARAMS, format_seconds, format_spp
from .figure import pyplot, save_figure, timed

WIDTH_LABELS = {"k_d.g": "K_D (g)", "k_s.g": "K_S (g)", "n": "n"}


WIDTH_STYLES = {"k_d.g": ("#4477aa", "o"), "k_s.g": ("#228833", "s"), "n": ("#ccbb44", "^")}


NOISE_COLOUR, MISFIT_COLOUR, CROSS_COLOUR, STOP_COLOUR = "black", "#cc3311", "#aa3377", "#777777"


def _law_segments(h: dict) -> list[np.ndarray]:
    """spp grids of the noise's extrapolation: from the last point to the right, up to max_spp and past the
    crossover (and at least twice the last spp), and from the crossover up to the first point when it lies left of
    it."""
    first, end, x = h["points"][0]["spp"], h["points"][-1]["spp"], h["crossover"]["spp"]
    out = [np.geomspace(end, max(h["max_spp"], 1.5 * (x or 0.0), 2.0 * end), 32)]
    if x is not None and x < first:
        out.append(np.geomspace(x, first, 16))
    return out


def _panel_x(h: dict, axis: str) -> tuple[list | None, list | None, object, str]:
    """The x of the widths and of the noise on this panel (None when not known), the map spp -> x of the noise's
    extrapolation and the crossover (None when not known) and the panel's title."""
    pts, rate = h["points"], h["seconds_per_spp"]
    if axis == "spp":
        xs = [p["spp"] for p in pts]
        return xs, xs, (lambda s: s), "against samples per pixel"
    wall = [p["seconds"] for p in pts]
    wall = wall if all(x is not None and x > 0 for x in wall) else None
    if rate is None:
        return wall, None, None, "against seconds (Mitsuba's render time not known: cached)"
    return (wall, [p["render_seconds"] for p in pts], (lambda s: np.asarray(s) * rate),
            f"against seconds (Mitsuba renders {1e3 * rate:.3g} ms per spp)")


def _draw_widths(ax, h: dict, xs: list) -> None:
    """The relative 68% widths (markers and lines), the final fit's posterior widths as hollow markers."""
    pts, end, posterior = h["points"], h["points"][-1], False
    for k in WIDTH_PARAMS:
        sel = [(x, p["widths"][k]) for x, p in zip(xs, pts) if k in p["widths"]]
        colour, marker = WIDTH_STYLES[k]
        if sel:
            ax.plot(*zip(*sel), color=colour, marker=marker, ms=4, lw=1,
                    label=f"{WIDTH_LABELS[k]}: 68% width / |optimum|")
        if k in h["posterior_widths"] and h["posterior_widths"] != end["widths"]:
            ax.plot([xs[-1]], [h["posterior_widths"][k]], ls="none", marker=marker, ms=7, mfc="none", color=colour)
            posterior = True
    if posterior:  # one legend entry for the three hollow markers
        ax.plot([], [], ls="none", marker="o", ms=7, mfc="none", color="grey",
                label="hollow: the final fit's posterior 68% width / |optimum|")


def _draw_panel(ax, h: dict, axis: str) -> None:
    """One panel: the relative widths, the reference's noise (measured and extrapolated as 1/sqrt(spp)), Phong's
    misfit, the crossover and the stop."""
    wx, nx, to_x, title = _panel_x(h, axis)
    ax.set_title(title, fontsize=9)
    if wx is None and nx is None:
        ax.text(0.5, 0.5, "no run time known", transform=ax.transAxes, ha="center", fontsize=9)
        return
    pts, end, c = h["points"], h["points"][-1], h["crossover"]
    if wx is not None:
        _draw_widths(ax, h, wx)
    if any(p["noise"] is None for p in pts):  # a black material: no signal to be relative to
        nx, to_x = None, None
    if nx is not None:
        ax.plot(nx, [p["noise"] for p in pts], color=NOISE_COLOUR, lw=1.6, marker=".",
                label="reference noise: noise_rms / signal_rms")
    if to_x is not None:
        for i, seg in enumerate(_law_segments(h)):
            ax.plot(to_x(seg), end["noise"] * np.sqrt(end["spp"] / seg), color=NOISE_COLOUR, lw=1, ls="--",
                    label=None if i else "reference noise extrapolated, ~ 1/sqrt(spp)")
    if not c["phong_exact"] and end["misfit"] is not None:
        ax.axhline(end["misfit"], color=MISFIT_COLOUR, lw=1.2, ls="--",
                   label="Phong's misfit: sigma_model / signal_rms")
        if to_x is not None:
            xc = float(to_x(c["spp"]))
            ax.axvline(xc, color=CROSS_COLOUR, lw=1, ls=":", label="equal-error crossover")
            when = f"({format_seconds(c['seconds'])}) " if axis == "seconds" else ""
            label = f" {format_spp(c['spp'])} spp " + when
            # along the line, on its side towards the data
            ax.text(xc, 0.5, label, transform=ax.get_xaxis_transform(), rotation=90, va="center", fontsize=7,
                    ha="left" if c["spp"] < end["spp"] else "right", color=CROSS_COLOUR)
    rule = h["stop"]["rule"]
    ax.axvline((wx or nx)[-1], color=STOP_COLOUR, lw=2.5, alpha=0.35,
               label=rule if rule.startswith("fixed") else f"stop at {format_spp(h['stop']['spp'])} spp: "
               + rule.replace(" (here", "\n(here"))


def _axes_style(axes) -> None:
    """Log axes with plain-number ticks at 1, 2 and 5 per decade (powers of 2 on the spp axis) and no minor ticks
    (log-axis minor ticks cost more than the plot itself)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    axes[0].set_xscale("log", base=2)
    if axes[1].lines:
        axes[1].set_xscale("log")
        axes[1].xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    for ax in axes:
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(plain)
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_minor_locator(NullLocator())
        ax.tick_params(labelsize=7)
        ax.grid(True, which="major", lw=0.3, alpha=0.5)


@timed
def figure_spp(h: dict, path: str) -> bytes:
    """spp.png: the history (spp_history) against spp (log2 axis) and against cumulative seconds (log axis: the
    widths at the run's wall time, the noise and the crossover at Mitsuba's render time), in
    units of the material's RMS signal (log axis); returns the PNG's bytes."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10.24, 3.8), sharey=True)
    for ax, axis in zip(axes, ("spp", "seconds")):
        _draw_panel(ax, h, axis)
    _axes_style(axes)
    axes[0].set_xlabel("samples per pixel (spp) of the reference", fontsize=8)
    axes[1].set_xlabel("seconds, cumulative (widths: the run's wall time, render and fits;\nnoise and crossover: "
                       "Mitsuba's render time)", fontsize=8)
    axes[0].set_ylabel("relative to the RMS signal", fontsize=8)
    exact = " (Phong exact within the noise: no crossover)" if h["crossover"]["phong_exact"] else ""
    bare = "" if h["posterior_widths"] or any(p["widths"] for p in h["points"]) else " (no widths: no posterior)"
    fig.suptitle(f"{h['material']}: error against run time{exact}{bare}", fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    cols = 3
    fig.legend(handles, labels, loc="lower center", ncol=cols, fontsize=7, frameon=False)
    rows = math.ceil(len(labels) / cols)
    fig.subplots_adjust(left=0.07, right=0.99, top=0.88, wspace=0.06, bottom=0.19 + 0.05 * rows)
    return save_figure(fig, path)
