"""matplotlib, set up once for the whole package: the Agg backend (no display), and the one way figures are written.

Every matplotlib call of phongval lives in phongval.plots; no computing module imports matplotlib (checked by
tests/test_architecture.py). matplotlib is imported on first use (it takes ~0.5 s), through `pyplot`."""

from __future__ import annotations

import contextlib
import functools
import gc
import io

from .. import clock
from ..imageio import atomic_path

__all__ = ["MAX_FIGURE_WIDTH", "PALETTE_COLOURS", "pyplot", "figure_png", "write_png", "save_figure", "finish", "timed"]

MAX_FIGURE_WIDTH = 1024  # pixels: a figure strip of four images, each about 250 px wide


def timed(draw):
    """A figure function, its wall time counted as the run's "figures" stage (phongval.clock), drawn with the cyclic
    garbage collector paused (`no_cyclic_gc`)."""
    @functools.wraps(draw)
    def run(*args, **kwargs):
        with clock.stage("figures"), no_cyclic_gc():
            return draw(*args, **kwargs)
    return run


@contextlib.contextmanager
def no_cyclic_gc():
    """The block runs with Python's cyclic garbage collector paused, and it is resumed as it was. A figure allocates
    tens of thousands of matplotlib objects, which trigger collections, and each full collection walks every object
    of the process (Mitsuba's, numba's and SciPy's among them): the same corner plot took 0.39-0.59 s with the
    collector on and 0.36-0.37 s paused. Nothing is lost: the figure's cycles are collected at the next collection
    after it."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def pyplot():
    """matplotlib.pyplot on the Agg backend (imported on first use: matplotlib takes ~0.5 s to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


PALETTE_COLOURS = 256  # a line-art figure as an 8-bit palette PNG: ~4x smaller than RGB, and faster to encode


def figure_png(fig, dpi: float, palette: bool) -> bytes:
    """The figure drawn at `dpi` as PNG bytes (Pillow), closed: RGB (figures are opaque; an alpha channel would add a
    quarter), or with palette=True, for line art (plots, not images), quantized to PALETTE_COLOURS colours by
    Pillow's fast octree without dithering: a plot's flat colours and antialiased edges survive it, where a rendered
    image's smooth gradients would band (so image figures pass palette=False)."""
    import numpy as np
    from PIL import Image  # Pillow: matplotlib's own dependency, imported with it

    fig.set_dpi(dpi)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    pyplot().close(fig)
    rgb = rgba[..., :3]
    if rgba[..., 3].min() < 255:  # a transparent patch: composited over white, as a page shows it
        a = rgba[..., 3:].astype(np.float32) / 255.0
        rgb = np.rint(rgb * a + 255.0 * (1.0 - a)).astype(np.uint8)
    img = Image.fromarray(np.ascontiguousarray(rgb))
    if palette:
        img = img.quantize(PALETTE_COLOURS, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def write_png(data: bytes, path: str) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def save_figure(fig, path: str, palette: bool = True) -> bytes:
    """Save a figure as PNG no wider than MAX_FIGURE_WIDTH (`figure_png`; palette=False for image figures); returns
    the bytes."""
    w_in = fig.get_size_inches()[0]
    data = figure_png(fig, min(100, MAX_FIGURE_WIDTH / w_in), palette)
    write_png(data, path)
    return data


def finish(fig, ax, path: str, title: str, dpi: int, palette: bool = True) -> str:
    """Title, layout, write the PNG at `dpi` (`figure_png`), close: the end of every single-axes figure of the
    BSDF-space view."""
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    write_png(figure_png(fig, dpi, palette), path)
    return path
