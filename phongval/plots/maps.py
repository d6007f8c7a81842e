"""The image figures of a material page: its residuals, and the exact split's maps."""

from __future__ import annotations

import numpy as np

from ..imageio import material_box
from .figure import pyplot, save_figure, timed

Z_LIM_MIN = 3.0  # the residual / sigma panel spans at least +-3 sigma


@timed
def figure_strip(ref_mean, phong, dep, path: str) -> bytes:
    """The material's residuals, on its bounding box (imageio.material_box): reference - Phong in radiance and
    residual / sigma in noise units, each on its own symmetric scale. The reference and the Phong fit themselves
    are in the page's viewer (and the index's thumbnail), not repeated here."""
    plt = pyplot()
    rows, cols = material_box(dep.mask)
    mask = dep.mask[rows, cols]
    res = np.where(mask, np.nan_to_num(dep.residual[rows, cols]).mean(axis=-1), np.nan)  # NaN off the material
    z = np.where(mask, np.nan_to_num(dep.sigma_units[rows, cols]).mean(axis=-1), np.nan)
    lim = float(np.nanpercentile(np.abs(res), 99)) if np.isfinite(res).any() else 1.0
    # residual / sigma on its own symmetric scale (the 99th percentile of |z|, at least Z_LIM_MIN): a fixed +-5
    # saturated where Phong departs by tens of sigma
    zlim = max(Z_LIM_MIN, float(np.nanpercentile(np.abs(z), 99))) if np.isfinite(z).any() else Z_LIM_MIN
    panels = [(res, "reference - Phong (radiance)", -lim or -1, lim or 1),
              (z, "residual / sigma (noise units)", -zlim, zlim)]
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.2))
    for ax, (img, title, lo, hi) in zip(axes, panels):
        im = ax.imshow(img, cmap="RdBu_r", vmin=lo, vmax=hi, interpolation="nearest")
        cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
        cb.ax.tick_params(labelsize=7)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    # fixed margins: tight_layout would draw the figure once more to measure it (a third of the report's time)
    fig.subplots_adjust(left=0.01, right=0.95, bottom=0.02, top=0.9, wspace=0.25)
    return save_figure(fig, path)  # two colour-mapped panels: line art for the palette (a 256-entry colour map)


@timed
def figure_split(split: dict, path: str) -> bytes:
    """The exact split's three maps (RGB mean), on one symmetric colour scale: material = reference - Mitsuba(fitted
    Phong), transport = Mitsuba(fitted Phong) - caster, total = reference - caster."""
    plt = pyplot()
    maps = {k: split["maps"][k].mean(axis=-1) for k in ("material", "transport", "total")}
    finite = np.concatenate([v[np.isfinite(v)] for v in maps.values()])
    lim = float(np.percentile(np.abs(finite), 99)) if finite.size else 1.0
    fig, axes = plt.subplots(1, 3, figsize=(10.24, 3.0))
    for ax, (k, v) in zip(axes, maps.items()):
        im = ax.imshow(v, cmap="RdBu_r", vmin=-(lim or 1), vmax=lim or 1, interpolation="nearest")
        ax.set_title(f"{k} (RMS {split[k]['rms']:.3g})", fontsize=9)
        ax.axis("off")
    fig.colorbar(im, ax=axes, fraction=0.02, pad=0.01)
    fig.subplots_adjust(left=0.01, right=0.92, bottom=0.02, top=0.9, wspace=0.05)
    return save_figure(fig, path, palette=False)  # images: RGB
