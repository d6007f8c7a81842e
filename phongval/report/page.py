"""Reports: per material an HTML page and a Markdown page that show the same PNG figures (each stored once, in
<material>_files/; the HTML's interactive viewer carries its images inside the page), an index page, and the fitted
materials as Wavefront MTL.

MTL convention: MTL's Kd is an albedo, so phongval writes Kd = pi K_D (a diffuse BSDF's rho), and likewise
Ka = pi K_A and Ks = pi K_S, with Ns = n. A renderer that computes (Kd/pi)(N.L) E reproduces phongval's radiance;
one that uses Kd (N.L) E directly (legacy OpenGL) must divide the three colours by pi.
"""

from __future__ import annotations

import html
import math
import os
from urllib.parse import quote

import numpy as np

from ..imageio import atomic_path, material_box, tonemap
from ..plots.angles import figure_angles
from ..plots.corner import figure_corner
from ..plots.maps import figure_split, figure_strip
from .tables import report_sections
from .verdict import anomalies, verdict
from .viewer import VIEWER_SCRIPT, VIEWER_STYLE, comparison_html, png_bytes

THUMB_WIDTH = 160  # pixels, reference | Phong side by side
THUMB_HEIGHT = 80  # pixels at most: a tall, thin material (a side wall) stays a row's height
WARNINGS_TITLE = "Check before trusting the numbers"  # the box above the verdict


SPP_CAPTION = "Error against run time: posterior widths and the reference's noise against spp and seconds"


def _srgb_png(image: np.ndarray, scale: float, width: int, height: int | None = None) -> bytes:
    """An sRGB PNG of linear `image`, exposed so that `scale` maps to white, subsampled to at most width (and
    height) pixels."""
    step = max(1, int(np.ceil(image.shape[1] / width)), int(np.ceil(image.shape[0] / height)) if height else 1)
    small = np.nan_to_num(image[::step, ::step])
    return png_bytes((np.clip(tonemap(small, scale or 1.0), 0, 1) * 255).astype(np.uint8))


def thumbnail_png(reference: np.ndarray, phong: np.ndarray, mask: np.ndarray, width: int = THUMB_WIDTH,
                  height: int = THUMB_HEIGHT) -> bytes:
    """A small sRGB PNG (at most width x height): the reference and the Phong fit side by side, cropped to the
    material's bounding box."""
    box = material_box(mask, margin=0.0)
    reference, phong, mask = reference[box], phong[box], mask[box]
    scale = float(np.percentile(reference[mask], 99.5)) if mask.any() else 1.0
    return _srgb_png(np.concatenate([reference, phong], axis=1), scale, width, height)


SCENE_IMAGE = "scene.png"  # the reference's whole frame, on the scene's index
SCENE_IMAGE_WIDTH = 480  # pixels at most


def scene_png(reference: np.ndarray, width: int = SCENE_IMAGE_WIDTH) -> bytes:
    """The reference's whole frame as an sRGB PNG (exposure at its 99.5th percentile), at most `width` wide."""
    finite = reference[np.isfinite(reference).all(axis=-1)]
    return _srgb_png(reference, float(np.percentile(finite, 99.5)) if finite.size else 1.0, width)


def write_material_report(folder: str, scene_label: str, fit, dep, reference_mean: np.ndarray, context: dict
                          ) -> tuple[str, str]:
    """Write <material>.html and <material>.md, both showing the PNGs of <material>_files/."""
    os.makedirs(folder, exist_ok=True)
    base = fit.material.replace(os.sep, "_")
    files = os.path.join(folder, f"{base}_files")
    os.makedirs(files, exist_ok=True)
    short = context.get("short_page")  # why the page is the short one (phongval.pipeline.needs), or None
    figs = [("Residuals on the material", "strip.png",
             figure_strip(reference_mean, dep.phong, dep, os.path.join(files, "strip.png")))]
    if not short:
        figs.append(("Residuals by angle, per light", "angles.png",
                     figure_angles(dep, os.path.join(files, "angles.png"))))
    figs += list(context.get("extra_figures", []))  # written by the caller into <material>_files/ (BSDF space)
    if context.get("split"):
        figs.append(("Departure split: material, transport, total", "split.png",
                     figure_split(context["split"], os.path.join(files, "split.png"))))
    known = None
    if context.get("bsdf") == "diffuse" and context.get("exact_k_d") is not None:  # a Lambertian: K_D = rho/pi
        known = {f"k_d.{c}": float(v) for c, v in zip("rgb", np.broadcast_to(context["exact_k_d"], (3,)))}
    corner = None if short else figure_corner(fit, os.path.join(files, "corner.png"), known)
    if corner:
        figs.append(("Posterior (corner plot)", "corner.png", corner))  # the caption browser tests look for
    if context.get("spp_figure"):  # written by the caller into <material>_files/ (phongval.analysis.spp)
        figs.append((SPP_CAPTION, "spp.png", context["spp_figure"]))
    sections = report_sections(fit, dep, context)
    title = f"{scene_label}: {fit.material}"
    left = context.get("left_out")  # why analyses are left out (phongval.pipeline.needs), or None
    warnings = anomalies(fit, context)
    words = verdict(fit, dep, context) + ([f"{'This is the short page: ' if short else ''}{left}."] if left else [])
    scale = float(np.percentile(reference_mean[dep.mask], 99.5)) if dep.mask.any() else 1.0
    ev = -math.log2(scale) if scale > 0 and math.isfinite(scale) else 0.0
    # HTML: the verdict, the large interactive comparison, the figures, then the numbers
    h = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
         "<style>body{font-family:sans-serif;max-width:1100px;margin:1em auto}table{border-collapse:collapse;"
         "margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}img{max-width:100%}"
         ".verdict{font-size:17px;line-height:1.4}.pv-warnings{border:2px solid #c60;background:#fff4e5;padding:.3em "
         ".8em;margin:.5em 0}.pv-warnings ul{margin:.2em 0}" + VIEWER_STYLE + "</style>",
         f"</head><body><h1>{html.escape(title)}</h1><p><a href='index.html'>index</a></p>"]
    if warnings:  # first, above the verdict: what to check before trusting any number below
        h.append(f"<div class='pv-warnings' role='alert'><b>{WARNINGS_TITLE}</b><ul>"
                 + "".join(f"<li>{html.escape(w)}</li>" for w in warnings) + "</ul></div>")
    h += [f"<p class='verdict'>{html.escape(w)}</p>" for w in words]
    h.append("<h2>Reference, Phong and residual</h2>")
    h.append(comparison_html(f"viewer-{base}", reference_mean, dep.phong, dep.mask, exposure=ev))
    for cap, fname, _ in figs:  # each figure stored once, in <material>_files/, which the Markdown page shows too
        h.append(f"<h2>{html.escape(cap)}</h2><img alt='{html.escape(cap)}' "
                 f"src='{html.escape(quote(f'{base}_files/{fname}'))}'>")
    for name, header, rows in sections:
        h.append(f"<h2>{html.escape(name)}</h2><table><tr>" + "".join(f"<th>{html.escape(x)}</th>" for x in header)
                 + "</tr>" + "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in r) + "</tr>"
                                     for r in rows) + "</table>")
    # records how many images decoded, for a browser check (tests/test_browser.py) or a reader's devtools
    h.append("<script>window.addEventListener('load',function(){var i=Array.prototype.slice.call(document.images);"
             "document.body.setAttribute('data-images-loaded',i.filter(function(x){return x.complete&&"
             "x.naturalWidth>0}).length+'/'+i.length)})</script>")
    h.append(VIEWER_SCRIPT)
    h.append("</body></html>")
    html_path = os.path.join(folder, f"{base}.html")
    md_path = os.path.join(folder, f"{base}.md")
    with atomic_path(html_path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(h))
    m = [f"# {title}", "", "[index](index.md)", "",
         f"![reference (left) and Phong fit (right)]({base}_files/thumb.png)", ""]
    if warnings:
        m += [f"> **{WARNINGS_TITLE}**", ">"] + [f"> - {w}" for w in warnings] + [""]
    m += [w + "\n" for w in words]
    for cap, fname, _ in figs:
        m += [f"## {cap}", "", f"![{cap}]({base}_files/{fname})", ""]
    for name, header, rows in sections:
        m += [f"## {name}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        m += ["| " + " | ".join(str(x).replace("|", "\\|") for x in r) + " |" for r in rows] + [""]
    with atomic_path(md_path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(m))
    with atomic_path(os.path.join(files, "thumb.png")) as tmp:
        with open(tmp, "wb") as f:
            f.write(thumbnail_png(reference_mean, dep.phong, dep.mask))
    return html_path, md_path
