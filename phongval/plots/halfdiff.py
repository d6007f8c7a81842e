"""The residual over Rusinkiewicz's (theta_h, theta_d), unobserved cells hatched."""

from __future__ import annotations

import numpy as np

from ..bsdf.views import HalfDiffResidual
from .figure import finish, pyplot, timed


@timed
def plot_halfdiff_residual(res: HalfDiffResidual, path: str, title: str = "", dpi: int = 100) -> str:
    """Write the relative residual map over (theta_d, theta_h) as a PNG, unobserved cells hatched when counts are
    known."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(4.6, 3.8))
    rel = np.ma.masked_invalid(res.relative)
    m = ax.pcolormesh(np.degrees(res.theta_d_edges), np.degrees(res.theta_h_edges), rel, cmap="magma",
                      vmin=0.0, vmax=max(1.0, float(np.nanpercentile(res.relative, 95))) if rel.count() else 1.0)
    fig.colorbar(m, ax=ax, label="RMS residual / RMS physical (luminance)")
    if res.counts is not None:
        ax.contourf(np.degrees(0.5 * (res.theta_d_edges[1:] + res.theta_d_edges[:-1])),
                    np.degrees(0.5 * (res.theta_h_edges[1:] + res.theta_h_edges[:-1])),
                    (res.counts == 0).astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
    ax.set_xlabel("theta_d (deg)")
    ax.set_ylabel("theta_h (deg)")
    return finish(fig, ax, path, title, dpi)
