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
    fig, axes = plt.subplots(K, len(cols), subplot_kw={"projection": "polar"},
                             figsize=(2.75 * len(cols) + 1.0, 1.75 * K + 1.3), squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.86, top=1 - 0.75 / (1.75 * K + 1.3), bottom=0.1, wspace=0.1, hspace=0.12)
    # one logarithmic scale for every panel, RADIAL_DECADES deep: a grazing lobe many times the normal one leaves
    # every row readable
    rmax = max(float(np.max(lum["total"])), float(np.max(phys)), 1e-12) * 1.15
    rmin = rmax * 10.0 ** -RADIAL_DECADES
    ticks = 10.0 ** np.arange(np.ceil(np.log10(rmin)), np.floor(np.log10(rmax)) + 1)
    clip = lambda x: np.maximum(x, rmin)  # noqa: E731  (below the scale: drawn at its centre)
    for r in range(K):
        for c, name in enumerate(cols):
            ax = axes[r, c]
            ax.set_theta_zero_location("N")
            ax.set_theta_direction(-1)
            ax.set_thetamin(-90)
            ax.set_thetamax(90)
            ax.set_rscale("log")
            ax.set_ylim(rmin, rmax)
            ax.set_yticks(ticks)
            ax.set_yticklabels([f"{t:.0e}".replace("e-0", "e-").replace("e+0", "e") for t in ticks], fontsize=5)
            ax.set_rlabel_position(88)
            ax.set_xticks(np.radians([-60, -30, 0, 30, 60]))
            ax.tick_params(labelsize=6)
            rng = observed[r]
            if rng is not None:
                ax.fill_between(np.radians(np.linspace(rng[0], rng[1], 50)), rmin, rmax, color="gold", alpha=0.25,
                                lw=0)
            ax.plot(slices.theta_o, clip(phys[r]), "--", color="0.35", lw=1.0)
            ax.plot(slices.theta_o, clip(lum[name][r]), color="C0" if name != "total" else "C3", lw=1.4)
            ti = float(slices.incidence[r])
            ax.annotate("", xy=(0, rmin), xytext=(-ti, 0.95 * rmax),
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
