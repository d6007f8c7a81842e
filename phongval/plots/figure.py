"""matplotlib, set up once for the whole package: the Agg backend (no display), and the one way figures are written.

Every matplotlib call of phongval lives in phongval.plots; no computing module imports matplotlib (checked by
tests/test_architecture.py). matplotlib is imported on first use (it takes ~0.5 s), through `pyplot`."""

from __future__ import annotations

import functools
import io

from .. import clock
from ..imageio import atomic_path

__all__ = ["MAX_FIGURE_WIDTH", "pyplot", "save_figure", "finish", "timed"]

MAX_FIGURE_WIDTH = 1024  # pixels: a figure strip of four images, each about 250 px wide


def timed(draw):
    """A figure function, its wall time counted as the run's "figures" stage (phongval.clock)."""
    @functools.wraps(draw)
    def run(*args, **kwargs):
        with clock.stage("figures"):
            return draw(*args, **kwargs)
    return run


def pyplot():
    """matplotlib.pyplot on the Agg backend (imported on first use: matplotlib takes ~0.5 s to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str) -> bytes:
    """Save a figure as PNG no wider than MAX_FIGURE_WIDTH; returns the bytes."""
    w_in = fig.get_size_inches()[0]
    dpi = min(100, MAX_FIGURE_WIDTH / w_in)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    pyplot().close(fig)
    data = buf.getvalue()
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return data


def finish(fig, ax, path: str, title: str, dpi: int) -> str:
    """Title, layout, write the PNG at `dpi`, close: the end of every single-axes figure of the BSDF-space view."""
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
