"""Residuals by angle: RMS residual / sigma binned by theta_i, theta_o, alpha and theta_h, per light."""

from __future__ import annotations

import numpy as np

from .figure import pyplot, save_figure, timed


@timed
def figure_angles(dep, path: str) -> bytes:
    from matplotlib.ticker import NullLocator

    plt = pyplot()
    keys = [("theta_i", "theta_i (N, L)"), ("theta_o", "theta_o (N, V)"), ("alpha", "alpha (V, R)"),
            ("theta_h", "theta_h (N, H)")]
    fig, axes = plt.subplots(1, 4, figsize=(10.24, 2.8), sharey=True)
    for ax, (key, label) in zip(axes, keys):
        for light, per in list(dep.angles.items())[:6]:
            b = per[key]
            if not b["count"]:
                continue
            e = np.array(b["edges_deg"])
            mid = 0.5 * (e[:-1] + e[1:])
            ax.plot(mid, np.array(b["rms_sigma"], dtype=float), marker="o", ms=3, label=light[:14])
        ax.axhline(1.0, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(f"{label}, degrees", fontsize=8)
        ax.set_yscale("log")
        ax.yaxis.set_minor_locator(NullLocator())  # log-axis minor ticks cost more than the plot itself
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("RMS residual / sigma", fontsize=8)
    axes[0].legend(fontsize=6)
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.18, top=0.96, wspace=0.08)
    return save_figure(fig, path)
