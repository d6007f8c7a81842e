"""The seed's lobe table drawn: polar slices of the fitted Phong's lobes beside the physical BSDF."""

from __future__ import annotations

import math

import numpy as np

from ..bsdf.lobes import luminance
from ..bsdf.views import LobeSlices
from ..errors import InputError
from .figure import figure_png, pyplot, timed, write_png

RADIAL_LABEL = "luminance of f cos theta_L (radiance per unit irradiance, 1/sr)"  # phongval.bsdf.lobes's units
RADIAL_DECADES = 3.0  # the radial axis: log10, this many decades below the largest value of any panel


@timed
def plot_lobe_slices(slices: LobeSlices, path: str, observed=None, title: str = "", dpi: int = 100) -> str:
    """Write the seed's table as a PNG: one row per incidence, columns ambient (left out when its lobe is zero
    everywhere, as when it is drawn without the ambient light), diffuse, specular, total; each panel a polar slice
    (radius = luminance of the lobe on one logarithmic scale for every panel, labelled in its units; normal up) with the
    physical lobe dashed beside it, the light's direction as an arrow and the observed theta_o range shaded, every
    mark in the legend. observed : None, one (lo, hi) pair in degrees for every row, or one pair (or None) per row,
    as `observed_ranges` returns. Returns path."""
    plt = pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    K = len(slices.incidence)
    if observed is None or (len(observed) == 2 and all(isinstance(x, (int, float)) for x in observed)):
        observed = [observed] * K
    if len(observed) != K:
        raise InputError(f"lobe plot: observed: expected {K} ranges (one per incidence), got {len(observed)}")
    phys = luminance(slices.physical)
    lum = {c: luminance(getattr(slices, c)) for c in ("ambient", "diffuse", "specular", "total")}
    cols = tuple(c for c in ("ambient", "diffuse", "specular", "total") if c != "ambient" or np.any(lum[c] > 0))
    fig, axes = plt.subplots(K, len(cols), figsize=(2.75 * len(cols) + 1.0, 1.75 * K + 1.3), squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.86, top=1 - 0.75 / (1.75 * K + 1.3), bottom=0.1, wspace=0.1, hspace=0.12)
    # one logarithmic scale for every panel, RADIAL_DECADES deep: a grazing lobe many times the normal one leaves
    # every row readable
    rmax = max(float(np.max(lum["total"])), float(np.max(phys)), 1e-12) * 1.15
    rmin = rmax * 10.0 ** -RADIAL_DECADES
    ticks = 10.0 ** np.arange(np.ceil(np.log10(rmin)), np.floor(np.log10(rmax)) + 1)
    for r in range(K):
        for c, name in enumerate(cols):
            ax = axes[r, c]
            _half_disc(ax, ticks, rmin, rmax)
            rng = observed[r]
            if rng is not None:
                from matplotlib.patches import Wedge

                ax.add_patch(Wedge((0.0, 0.0), 1.0, 90.0 - rng[1], 90.0 - rng[0], color="gold", alpha=0.25, lw=0))
            ax.plot(*polar_xy(slices.theta_o, phys[r], rmin, rmax), "--", color="0.35", lw=1.0)
            ax.plot(*polar_xy(slices.theta_o, lum[name][r], rmin, rmax), color="C0" if name != "total" else "C3",
                    lw=1.4)
            ti = float(slices.incidence[r])
            tail = polar_xy(np.array([-ti]), np.array([0.95 * rmax]), rmin, rmax)
            ax.annotate("", xy=(0.0, 0.0), xytext=(float(tail[0][0]), float(tail[1][0])),
                        arrowprops=dict(arrowstyle="->", color="orange", lw=1.2))
            if r == 0:
                ax.set_title(f"R_{name}", fontsize=9)
            if c == 0:
                ax.text(-0.2, 0.35, f"theta_i = {math.degrees(ti):.0f} deg", transform=ax.transAxes,
                        rotation=90, va="center", fontsize=8)
    handles = [Line2D([], [], ls="--", color="0.35", lw=1.0, label="physical BSDF"),
               Line2D([], [], color="C0", lw=1.4, label=f"{slices.model}: the column's term"),
               Line2D([], [], color="C3", lw=1.4, label=f"{slices.model}: total"),
               Line2D([], [], color="orange", lw=1.2, marker=">", ms=4, label="light direction (towards the centre)"),
               Patch(color="gold", alpha=0.25, label="theta_o the pixels observe")]
    fig.legend(handles=handles, loc="upper right", fontsize=6, frameon=False)
    fig.text(0.5, 0.02, f"radius (log, one scale for every panel): {RADIAL_LABEL}; angle: theta_o from the normal",
             ha="center", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    write_png(figure_png(fig, dpi, palette=True), path)
    return path


def polar_xy(theta: np.ndarray, value: np.ndarray, rmin: float, rmax: float) -> tuple[np.ndarray, np.ndarray]:
    """A slice's points on the panel's half disc: angle theta (rad) from the normal (up), positive to the right
    (the mirror side), radius log10(value / rmin) / log10(rmax / rmin) in [0, 1] (a value below rmin at the
    centre)."""
    rho = np.log10(np.maximum(np.asarray(value, float), rmin) / rmin) / math.log10(rmax / rmin)
    return rho * np.sin(theta), rho * np.cos(theta)


ANGLE_TICKS_DEG = (-60, -30, 0, 30, 60)


def _half_disc(ax, ticks: np.ndarray, rmin: float, rmax: float) -> None:
    """A polar panel's frame on plain axes (matplotlib's polar axes took 0.1 s each to draw): the rim, a dotted
    circle and label per radial tick, a spoke and label per ANGLE_TICKS_DEG."""
    phi = np.linspace(-math.pi / 2, math.pi / 2, 91)
    ax.plot(np.sin(phi), np.cos(phi), color="0.2", lw=0.8)
    ax.plot([-1.0, 1.0], [0.0, 0.0], color="0.2", lw=0.8)
    for t in ticks:
        x, y = polar_xy(phi, np.full_like(phi, t), rmin, rmax)
        ax.plot(x, y, ":", color="0.6", lw=0.5)
        ax.text(float(x[-1]) + 0.02, -0.02, f"{t:.0e}".replace("e-0", "e-").replace("e+0", "e"), fontsize=5,
                ha="center", va="top", color="0.3")
    for deg in ANGLE_TICKS_DEG:
        a = math.radians(deg)
        ax.plot([0.0, math.sin(a)], [0.0, math.cos(a)], ":", color="0.6", lw=0.5)
        ax.text(1.1 * math.sin(a), 1.1 * math.cos(a), f"{deg}\N{DEGREE SIGN}", fontsize=6, ha="center",
                va="center")
    ax.set_xlim(-1.2, 1.2)
    ax.set_ylim(-0.12, 1.2)
    ax.set_aspect("equal")
    ax.axis("off")
