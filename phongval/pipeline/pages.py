"""The report folder's contents: every material's departure and pages, the index, the MTL and fit.json's document."""

from __future__ import annotations

import logging
import os
import time

import numpy as np

from .. import clock
from ..analysis.culprit import culprit_of
from ..analysis.departure import exact_split, flip_map, local_pairs, material_departure, pixel_angles
from ..analysis.lighting import lighting_error
from ..caster.raycast import RayCaster
from ..errors import PhongvalError
from ..fitting.data import material_variance
from ..fitting.fit import FitResult
from ..fitting.summary import within_noise
from ..imageio import atomic_path
from ..reference.correspondence import Correspondence
from ..reference.image import Reference
from ..report.index import write_index
from ..report.mtl import write_mtl
from ..report.page import SCENE_IMAGE, scene_png, write_material_report
from ..report.spp import spp_context
from ..report.tables import sigma_model_upper_limit
from ..report.verdict import anomalies
from ..scene.model import Scene
from .bsdf_view import intrinsic_table, lobe_sentences, lobe_view, scene_bsdfs
from .export import fitted_params, taken
from .fit_json import FIT_JSON_SCHEMA
from .options import ValidateConfig
from .results import FitRun
from .stages import fit_json

log = logging.getLogger("phongval")


def index_entry(label: str, f: FitResult, dep, page: str, md: str, context: dict) -> dict:
    p = f.params
    base = os.path.splitext(os.path.basename(page))[0]
    post = f.posterior or {}

    def shown(name: str, value) -> str:
        # not converged: the posterior median, since the optimum may lie outside the chain's own intervals
        if not f.diagnostics.get("converged", True) and (post.get(name) or {}).get("median") is not None:
            return f"{post[name]['median']:.4g} (median)"
        return f"{value:.4g}" if value is not None else "-"

    return {"scene": label, "material": f.material, "model": f.model, "page": os.path.basename(page),
            "md": os.path.basename(md), "thumb": f"{base}_files/thumb.png", "k_d": shown("k_d.g", p.value("k_d.g")),
            "k_s": shown("k_s.g", p.value("k_s.g")), "n": shown("n", p.n),
            "reduced_chi2": f"{f.chi2['reduced_chi2']:.4g}",
            "chi2_noise": f"{f.chi2['reduced_chi2_noise_only']:.4g}", "flip": f"{dep.metrics['flip']:.4g}",
            "anomalies": "; ".join(anomalies(f, context)) or "-",
            "verdict": context["culprit"].culprit if context.get("culprit") else "-", **_departure_cells(f)}


def _departure_cells(f: FitResult) -> dict:
    """The index's ranking (phongval.report.index.RANK_KEY): sigma_model / signal, the optimum and its posterior 68%
    interval (the posterior median where the chain did not converge: its optimum may lie outside its own interval)."""
    signal = float(f.chi2.get("signal_rms") or 0.0)
    post = (f.posterior or {}).get("sigma_model") or {}
    value = f.params.sigma_model if f.diagnostics.get("converged", True) else post.get("median", f.params.sigma_model)
    if not signal > 0 or value is None:
        return {"departure": "-", "departure_value": None}
    limit = sigma_model_upper_limit(f) if f.diagnostics.get("converged", True) else None
    if limit is not None:  # at its prior floor: an upper limit only (95%)
        return {"departure": f"< {limit / signal:.3g}", "departure_value": value / signal}
    lo, hi = post.get("ci68") or (None, None)
    shown = f"{value / signal:.3g}" + (f" [{lo / signal:.3g}, {hi / signal:.3g}]" if lo is not None else "")
    return {"departure": shown, "departure_value": value / signal}


LIGHTING_ERROR_SPP = 256  # the white-Lambertian direct render: cheap, and its noise is reported beside the error


def scene_lighting_error(scene: Scene, config: ValidateConfig, caster: RayCaster) -> dict | None:
    """For a scene lit by an environment map (where the caster's N directions stand in for an integral), the
    caster's lighting against Mitsuba's on a white Lambertian copy of the scene (phongval.analysis.lighting): how much of a
    residual is the light model rather than Phong. None for scenes of delta lights only (exact by construction)."""
    if getattr(scene, "environment", None) is None:
        return None
    log.info("lighting error of %d sampled environment regions (white Lambertian render)", len(scene.lights))
    t = time.perf_counter()
    k = config.caster.supersample if isinstance(config.caster.supersample, int) else 4
    try:
        err = lighting_error(scene, supersample=k, spp=LIGHTING_ERROR_SPP, batches=8, seed=config.reference.seed,
                             variant=config.reference.variant, cache=config.reference.cache(), caster=caster)
    except PhongvalError as exc:
        log.warning("lighting error not measured: %s", exc)
        return None
    return {**err.to_dict(), "env_lights": config.scene.env_lights, "seconds": time.perf_counter() - t}


def write_reports(stage: str, label: str, run: FitRun, caster: RayCaster, centres, corr: Correspondence,
                   timings: dict, fitted_ref: Reference | None, made_by: dict, config_variant: str | None,
                   light_err: dict | None = None, transport: dict | None = None, spp_auto: dict | None = None,
                   up: str | None = None) -> tuple[dict, list[dict], dict, dict, dict]:
    """Departures, exact splits (with fitted_ref, Mitsuba's render of the fitted Phong) and report pages of every
    fitted material, the scene's index and MTL, into `stage`; the last of the returned dicts is each material's
    equal-error crossover (phongval.analysis.spp, from spp_auto's doublings or the fixed reference)."""
    scene, ref, fits, basis = run.scene, run.reference, run.fits, run.basis
    params = fitted_params(scene, fits)
    amb = np.ones(3) if {f.ambient_kind for f in fits.values()} == {"unit"} else None
    phong = basis.radiance(params, ambient=amb)
    with clock.stage("analysis"):
        angles = pixel_angles(scene, caster, gbuffer=centres)
    H, W = basis.shape
    context = {"overrides": ref.meta.get("overrides", []), "correspondence": corr.to_dict(), "timings": timings,
               "provenance": made_by, "lighting_error": light_err}
    with clock.stage("analysis"):
        flip_error = flip_map(ref.mean, phong) if fits else None  # one FLIP map; each material averages its pixels
    departures, entries, splits, lobes, crossovers = {}, [], {}, {}, {}
    kind = {name: (f.extra.get("report") or {}).get("page", "full") for name, f in fits.items()}
    with clock.stage("lobe view"):
        physical = scene_bsdfs(scene, config_variant) if "full" in kind.values() else {}
    for name, f in fits.items():
        mask = np.zeros(H * W, bool)
        mask[f.extra["pixel_index"]] = True
        mask = mask.reshape(H, W)
        m = scene.material_index(name)
        with clock.stage("analysis"):
            var = material_variance(basis, ref, m, scene.materials[m].phong.k_d, f.extra["pixel_index"])
            dep = material_departure(scene, name, phong, ref, mask, angles, flip_error, variance=var)
        departures[name] = dep
        ctx = dict(context)
        if transport and name in transport.get("materials", {}):
            ctx["transport_fit"] = {**transport["materials"][name], "renders": transport["renders"],
                                    "seconds": transport["seconds"]}
        if fitted_ref is not None:
            ctx["split"] = exact_split(ref, fitted_ref, phong, mask, angles, [li.name for li in scene.lights])
            splits[name] = {k: v for k, v in ctx["split"].items() if k != "maps"}
        ctx["short_page"] = None if kind[name] != "short" else f.extra["report"]["reason"]
        ctx["left_out"] = None if kind[name] == "full" else f.extra["report"]["reason"]
        if name in physical and kind[name] == "full":
            with clock.stage("lobe view"):
                v, lv = local_pairs(angles, mask)
                lobes[name], ctx["extra_figures"] = lobe_view(physical[name], f, v, lv,
                                                               os.path.join(stage, f"{name.replace(os.sep, '_')}_files"))
            ctx["lobe_sentences"] = lobe_sentences(lobes[name])
            ctx["extra_tables"] = [intrinsic_table(lobes[name])]
        mat = scene.materials[m]
        ctx["bsdf"] = mat.bsdf
        # (3,): rho/pi, or the texture's scale 1/pi where K_D scales a texture
        ctx["exact_k_d"] = np.broadcast_to(np.asarray(1 / np.pi if "k_d_texture" in f.extra else mat.phong.k_d,
                                                      float), (3,))
        ctx["culprit"] = culprit_of(f, dep, within_noise=within_noise(f), lambertian=mat.bsdf == "diffuse",
                                    exact_k_d=ctx["exact_k_d"],
                                    textured="k_d_texture" in f.extra, lobe=lobes.get(name),
                                    split=splits.get(name), lighting_error=light_err)
        f.extra["verdict"] = ctx["culprit"].to_dict()  # fit.json's materials.<name>.verdict
        ctx.update(spp_context(spp_auto, f, ref.meta, os.path.join(stage, f"{name.replace(os.sep, '_')}_files"),
                               figure=kind[name] != "short"))
        crossovers[name] = ctx["spp_history"]["crossover"]
        page, md = write_material_report(stage, label, f, dep, ref.mean, ctx)
        entries.append(index_entry(label, f, dep, page, md, ctx))
    for name, why in run.skipped.items():
        entries.append({"scene": label, "material": name, "model": f"not fitted: {why}", "k_d": "-", "k_s": "-",
                        "n": "-", "reduced_chi2": "-", "chi2_noise": "-", "flip": "-", "anomalies": "-",
                        "verdict": "-", "departure": "-", "departure_value": None})
    with atomic_path(os.path.join(stage, SCENE_IMAGE)) as tmp:  # the scene's index shows the whole frame
        with open(tmp, "wb") as fh:
            fh.write(scene_png(ref.mean))
    write_index(stage, entries, title=f"phongval report: {label}", scene_image=SCENE_IMAGE, up=up)
    write_mtl(os.path.join(stage, "materials.mtl"), taken(fits), fits)
    return departures, entries, splits, lobes, crossovers


def validation_document(run: FitRun, key: str, config: ValidateConfig, corr: Correspondence, timings: dict,
                         departures: dict, splits: dict, entries: list[dict], files: list[str], made_by: dict,
                         fitted_xml_error: str | None) -> dict:
    doc = {"schema": FIT_JSON_SCHEMA, "scene": run.scene.path, "run_key": key, "provenance": made_by,
           "integrator": run.integrator,
           "supersample": config.caster.supersample,
           "reference": {k: v for k, v in run.reference.meta.items() if k != "scene"},
           "correspondence": corr.to_dict(), "timings": timings,
           "materials": {n: {**fit_json(f), "departure": departures[n].to_dict()} for n, f in run.fits.items()},
           "not_fitted": run.skipped, "index_entries": entries, "files": files,
           "fitted_xml": "fitted.xml" if "fitted.xml" in files else None}
    if fitted_xml_error:
        doc["fitted_xml_error"] = fitted_xml_error
    for n, sp in splits.items():
        doc["materials"][n]["split"] = sp
    return doc
