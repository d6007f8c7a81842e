"""Directional albedo against the angle of incidence (white furnace)."""

from __future__ import annotations

import numpy as np

from ..bsdf.lobes import luminance
from .figure import finish, pyplot, timed


@timed
def plot_albedo(curves, path: str, title: str = "", dpi: int = 100) -> str:
    """Write albedo against theta (luminance, and the white-furnace bound 1) for a sequence of AlbedoCurves."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for i, c in enumerate(curves):
        ax.plot(np.degrees(c.theta), luminance(c.albedo), color=f"C{i}", label=c.name or f"curve {i}")
    ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("theta (deg)")
    ax.set_ylabel("directional albedo (luminance)")
    ax.set_xlim(0, 90)
    ax.legend(fontsize=7)
    return finish(fig, ax, path, title, dpi)
