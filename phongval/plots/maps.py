"""The image figures of a material page: reference, Phong fit and residuals, and the exact split's maps."""

from __future__ import annotations

import numpy as np

from ..imageio import tonemap
from .figure import pyplot, save_figure, timed

Z_LIM_MIN = 3.0  # the residual / sigma panel spans at least +-3 sigma


@timed
def figure_strip(ref_mean, phong, dep, path: str) -> bytes:
    plt = pyplot()
    scale = float(np.percentile(ref_mean[dep.mask], 99.5)) if dep.mask.any() else 1.0
    scale = scale or 1.0
    fig, axes = plt.subplots(1, 4, figsize=(10.24, 2.6))
    res = np.where(dep.mask, np.nan_to_num(dep.residual).mean(axis=-1), np.nan)  # NaN off the material
    z = np.where(dep.mask, np.nan_to_num(dep.sigma_units).mean(axis=-1), np.nan)
    lim = float(np.nanpercentile(np.abs(res), 99)) if np.isfinite(res).any() else 1.0
    # residual / sigma on its own symmetric scale (the 99th percentile of |z|, at least Z_LIM_MIN): a fixed +-5
    # saturated where Phong departs by tens of sigma
    zlim = max(Z_LIM_MIN, float(np.nanpercentile(np.abs(z), 99))) if np.isfinite(z).any() else Z_LIM_MIN
    panels = [(tonemap(ref_mean, scale), "reference (Mitsuba)", None),
              (tonemap(phong, scale), "Phong fit", None),
              (res, "reference - Phong (radiance)", ("RdBu_r", -lim or -1, lim or 1)),
              (z, "residual / sigma (noise units)", ("RdBu_r", -zlim, zlim))]
    for ax, (img, title, cmap) in zip(axes, panels):
        if cmap:
            im = ax.imshow(img, cmap=cmap[0], vmin=cmap[1], vmax=cmap[2], interpolation="nearest")
            cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
            cb.ax.tick_params(labelsize=7)
        else:
            ax.imshow(np.clip(img, 0, 1), interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    # fixed margins: tight_layout would draw the figure once more to measure it (a third of the report's time)
    fig.subplots_adjust(left=0.01, right=0.96, bottom=0.02, top=0.88, wspace=0.3)
    return save_figure(fig, path, palette=False)  # images: RGB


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
