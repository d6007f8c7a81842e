"""The material in BSDF space on its page: the seed's lobe table, directional albedo, the (theta_h, theta_d)
residual and the intrinsic fits of the model family."""

from __future__ import annotations

import dataclasses
import logging
import os

import numpy as np

from ..bsdf.intrinsic import intrinsic_fits, lobe_residual
from ..bsdf.lobes import phong_lobe_from_params
from ..bsdf.physical import physical_bsdfs
from ..bsdf.quadrature import tabulate
from ..bsdf.views import directional_albedo, halfdiff_residual, lobe_slices, observed_ranges
from ..errors import PhongvalError
from ..fitting.fit import FitResult
from ..plots.albedo import plot_albedo
from ..plots.halfdiff import plot_halfdiff_residual
from ..plots.lobes import plot_lobe_slices

log = logging.getLogger("phongval")



LOBE_DPI = 90  # the lobe figures' resolution: the seed's table (11 in wide) is then 990 px, within MAX_FIGURE_WIDTH


LOBE_MODEL_LABELS = {"phong": "classic Phong (the seed's)", "normalized": "normalised Phong",
                     "blinn": "Blinn-Phong", "phong_schlick": "Phong with Schlick's Fresnel on K_S"}


INTRINSIC_TABLE = "Intrinsic fits in BSDF space (Ngan et al. 2005's metric)"


def intrinsic_table(record: dict) -> tuple[str, list[str], list[list[str]]]:
    """The page's table of every intrinsic fit of the BSDF-space view (the rows `lobe_sentences` quotes)."""
    def pct(x):
        return "-" if x is None else f"{100 * x:.3g}%"

    rows = [[LOBE_MODEL_LABELS.get(m, m), " ".join(f"{v:.4g}" for v in f["k_d"]), " ".join(f"{v:.4g}" for v in f["k_s"]),
             f"{f['n']:.4g}", pct(f["relative_rms"]), pct(f["nongrazing_relative_rms"]), pct(f["grazing_relative_rms"])]
            for m, f in record["intrinsic"].items()]
    here = record["scene_fit"]
    rows.append(["this scene's fit (for comparison)", "-", "-", "-", pct(here.get("relative_rms")),
                 pct(here.get("nongrazing_relative_rms")), pct(here.get("grazing_relative_rms"))])
    return (INTRINSIC_TABLE, ["model", "K_D (r g b)", "K_S (r g b)", "n", "relative RMS, hemisphere",
                              "within 70 deg", "grazing"], rows)


def scene_bsdfs(scene, variant: str | None) -> dict:
    """The scene's BSDFs as Mitsuba builds them, for the BSDF-space view; empty (with a warning) when Mitsuba cannot
    give them, since the view is an addition to the report, not a condition of it."""
    try:
        return physical_bsdfs(scene.path, variant, shape_materials=scene.shape_materials(),
                              parameters=scene.parameters)
    except PhongvalError as exc:
        log.warning("BSDF-space view left out: %s", exc)
        return {}


def lobe_view(physical, f: FitResult, v: np.ndarray, l: np.ndarray, files: str) -> tuple[dict, list]:
    """The material in BSDF space: the seed's lobe table (the fitted Phong's ambient, diffuse, specular and total
    lobes beside the physical lobe at 60, 25 and 0 degrees, the observed range marked), directional albedo of both,
    the (theta_h, theta_d) residual where the scene has pixels, and the intrinsic best fit of each model of the
    family over the whole hemisphere (Ngan et al. 2005's metric), with the scene fit measured the same way.
    Returns (the JSON record, [(caption, file name, PNG bytes)])."""
    lobe = phong_lobe_from_params(f.params.to_phong_params())
    table = tabulate(physical)
    fits = intrinsic_fits(table)
    here = lobe_residual(lobe, table)
    os.makedirs(files, exist_ok=True)
    figs = []
    observed = observed_ranges(v, l) if len(v) else None
    for cap, name, draw in (
            ("The seed's lobe table: fitted Phong (solid) and the physical BSDF (dashed)", "lobes.png",
             lambda path: plot_lobe_slices(lobe_slices(physical, lobe, ambient=0.0), path, observed=observed,
                                           dpi=LOBE_DPI)),
            ("Directional albedo (white furnace)", "albedo.png",
             lambda path: plot_albedo([directional_albedo(physical, name="physical BSDF"),
                                       directional_albedo(lobe, name="fitted Phong (no K_A)")], path, dpi=LOBE_DPI)),
            ("Residual over (theta_h, theta_d); hatched where the scene has no pixels", "halfdiff.png",
             lambda path: plot_halfdiff_residual(halfdiff_residual(physical, lobe, observed=np.stack([v, l], axis=1)
                                                                   if len(v) else None), path, dpi=LOBE_DPI))):
        path = os.path.join(files, name)
        draw(path)
        with open(path, "rb") as fh:
            figs.append((cap, name, fh.read()))
    record = {"intrinsic": {m: fit.to_dict() for m, fit in fits.items()},
              "scene_fit": dataclasses.asdict(here),
              "observed_pairs": int(len(v)), "observed_theta_o": observed}
    return record, figs


def lobe_sentences(record: dict) -> list[str]:
    """What the BSDF-space view says in words: how far the scene's fit is from the material's intrinsic best Phong
    and which model of the family would fix the departure most (away from grazing, where Ngan's metric is
    dominated by the 1/cos growth of microfacet lobes)."""
    intr = record["intrinsic"]
    best = intr["phong"]
    here = record["scene_fit"]
    out = [f"In BSDF space over the whole hemisphere (Ngan et al. 2005's metric), the material's own best classic "
           f"Phong leaves {100 * best['relative_rms']:.0f}% RMS ({100 * best['nongrazing_relative_rms']:.0f}% "
           f"within 70 degrees of the normal); this scene's fit leaves {100 * here['relative_rms']:.0f}% "
           f"({100 * here['nongrazing_relative_rms']:.0f}%). The scene's fit sees only the angles its pixels cover; "
           f"the intrinsic fit weighs the whole hemisphere, where grazing angles dominate the metric."]
    ranked = sorted(intr.items(), key=lambda kv: kv[1]["nongrazing_relative_rms"])
    m, fit = ranked[0]
    if m != "phong" and fit["nongrazing_relative_rms"] < 0.9 * best["nongrazing_relative_rms"]:
        out.append(f"Fitted to the BSDF itself (the intrinsic fits, table \"{INTRINSIC_TABLE}\"; not the scene's "
                   f"pixels, which the model family table fits), {LOBE_MODEL_LABELS[m]} would cut the residual "
                   f"within 70 degrees of the normal from {100 * best['nongrazing_relative_rms']:.0f}% to "
                   f"{100 * fit['nongrazing_relative_rms']:.0f}%.")
    return out
