"""The seed's lobe table drawn: polar slices of the fitted Phong's lobes beside the physical BSDF."""

from __future__ import annotations

import math

import numpy as np

from ..bsdf.lobes import luminance
from ..bsdf.views import LobeSlices
from ..errors import InputError
from .figure import figure_png, pyplot, timed, write_png


@timed
def plot_lobe_slices(slices: LobeSlices, path: str, observed=None, title: str = "", dpi: int = 100) -> str:
    """Write the seed's table as a PNG: one row per incidence, columns ambient, diffuse, specular, total; each
    panel a polar slice (radius = luminance of the lobe, normal up) with the physical lobe dashed beside it, the
    light's direction as an arrow and the observed theta_o range shaded. observed : None, one (lo, hi) pair in
    degrees for every row, or one pair (or None) per row, as `observed_ranges` returns. Returns path."""
    plt = pyplot()

    K = len(slices.incidence)
    if observed is None or (len(observed) == 2 and all(isinstance(x, (int, float)) for x in observed)):
        observed = [observed] * K
    if len(observed) != K:
        raise InputError(f"lobe plot: observed: expected {K} ranges (one per incidence), got {len(observed)}")
    cols = ("ambient", "diffuse", "specular", "total")
    fig, axes = plt.subplots(K, 4, subplot_kw={"projection": "polar"}, figsize=(11, 1.75 * K + 0.9), squeeze=False)
    fig.subplots_adjust(left=0.07, right=0.9, top=1 - 0.75 / (1.75 * K + 0.9), bottom=0.02, wspace=0.08, hspace=0.12)
    phys = luminance(slices.physical)
    for r in range(K):
        parts = {c: luminance(getattr(slices, c)[r]) for c in cols}
        rmax = max(float(np.max(parts["total"])), float(np.max(phys[r])), 1e-12) * 1.08
        for c, name in enumerate(cols):
            ax = axes[r, c]
            ax.set_theta_zero_location("N")
            ax.set_theta_direction(-1)
            ax.set_thetamin(-90)
            ax.set_thetamax(90)
            ax.set_ylim(0, rmax)
            ax.set_yticklabels([])
            ax.set_xticks(np.radians([-60, -30, 0, 30, 60]))
            ax.tick_params(labelsize=6)
            rng = observed[r]
            if rng is not None:
                ax.fill_between(np.radians(np.linspace(rng[0], rng[1], 50)), 0, rmax, color="gold", alpha=0.25,
                                lw=0)
            ax.plot(slices.theta_o, phys[r], "--", color="0.35", lw=1.0, label="physical")
            ax.plot(slices.theta_o, parts[name], color="C0" if name != "total" else "C3", lw=1.4,
                    label=f"{slices.model} {name}")
            ti = float(slices.incidence[r])
            ax.annotate("", xy=(0, 0), xytext=(-ti, 0.95 * rmax),
                        arrowprops=dict(arrowstyle="->", color="orange", lw=1.2))
            if r == 0:
                ax.set_title(f"R_{name}", fontsize=9)
            if c == 0:
                ax.text(-0.13, 0.35, f"theta_i = {math.degrees(ti):.0f} deg", transform=ax.transAxes,
                        rotation=90, va="center", fontsize=8)
    axes[0, 3].legend(loc="upper left", fontsize=6, bbox_to_anchor=(0.92, 1.1))
    if title:
        fig.suptitle(title, fontsize=10)
    write_png(figure_png(fig, dpi, palette=True), path)
    return path
