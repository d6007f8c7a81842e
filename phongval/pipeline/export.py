"""The fitted materials back into Mitsuba: fitted.xml, Mitsuba's render of it (the exact split), and the
transport-aware fit."""

from __future__ import annotations

import dataclasses
import logging
import os

from ..errors import PhongvalError
from ..fitting.fit import FitResult
from ..fitting.params import FittedPhong
from ..fitting.transport import TransportFitOptions, caster_comparison, distance_sentence, transport_fit
from ..reference.image import Reference, combine_references
from ..reference.phong_bsdf import export_fitted_xml
from ..scene.model import PhongParams, Scene
from .options import Progress, ValidateConfig
from .results import FitRun
from .stages import load, notify, reference_for

log = logging.getLogger("phongval")


# ------------------------------------------------------------------------------------------------------ validate
def fitted_params(scene: Scene, fits: dict[str, FitResult]) -> list[PhongParams]:
    """Every material's Phong parameters: the fitted optimum where there is one, else the BSDF-derived start."""
    params = [m.phong for m in scene.materials]
    for name, f in fits.items():
        i = scene.material_index(name)
        params[i] = f.params.to_phong_params(k_e=scene.materials[i].phong.k_e)
    return params


def taken(fits: dict[str, FitResult]) -> dict[str, FitResult]:
    """The fits a user should take for each material: where the verdict's culprit is the light transport
    (phongval.analysis.culprit), the material's own Phong parameters (its `take`: rho/pi for a Lambertian, or the
    intrinsic fit), K_A = K_D as the units table sets for a diffuse material, instead of the scene fit that absorbed
    the caster's missing transport; every other fit as it is. What fitted.xml and materials.mtl export."""
    out = {}
    for name, f in fits.items():
        take = (f.extra.get("verdict") or {}).get("take")
        if not take:
            out[name] = f
            continue
        has_s = take.get("n") is not None and max(take["k_s"]) > 0
        params = FittedPhong(model="A+D+S" if has_s else "A+D", k_a=take["k_d"], k_d=take["k_d"],
                             k_s=take["k_s"] if has_s else 0.0, n=take["n"] if has_s else None,
                             sigma_model=f.params.sigma_model)
        out[name] = dataclasses.replace(f, params=params)
    return out


def plugin_params(fits: dict[str, FitResult]) -> dict[str, PhongParams]:
    """The fitted K_D, K_S and n of every fitted material for the phongval_phong plugin
    (FittedPhong.to_plugin_params)."""
    return {name: f.params.to_plugin_params() for name, f in fits.items()}


def _group_members(scene: Scene, names) -> dict[str, int]:
    """{material name: its shape's number among the shape groups' shapes} for each material in `names` that is a
    shape group's own unnamed BSDF (what export_fitted_xml needs to find it in the file)."""
    out = {}
    for s in list(scene.meshes) + list(scene.quadrics):
        name = scene.materials[s.material].name
        if s.member >= 0 and name in names:
            out.setdefault(name, s.member)
    return out


def write_fitted_xml(scene: Scene, fits: dict, path: str, relative_to: str | None = None) -> None:
    """The scene with every fitted material replaced by the plugin (export_fitted_xml), its shapes' own materials,
    load-time parameters and shape groups' BSDFs given as the scene reader found them."""
    export_fitted_xml(scene.path, plugin_params(fits), path, relative_to=relative_to,
                      shape_materials=scene.shape_materials(), parameters=scene.parameters,
                      group_members=_group_members(scene, fits))


def export_fitted(scene: Scene, fits: dict, stage: str, out: str) -> str | None:
    """fitted.xml in the report: the scene with every fitted material replaced by the plugin with the parameters to
    take for it (`taken`: its own where the scene fit absorbed transport, else the fitted ones; paths relative to `out`, where it is published). None, with a warning, when the scene's form does
    not allow it (a material defined in an included file, say): the rest of the report does not depend on it."""
    if not fits:
        return None
    try:
        write_fitted_xml(scene, taken(fits), os.path.join(stage, "fitted.xml"), relative_to=out)
    except PhongvalError as exc:
        log.warning("fitted.xml not written: %s", exc)
        return str(exc)
    return None


def render_fitted(scene_path: str, run: FitRun, config: ValidateConfig, stage: str, progress: Progress | None
                   ) -> Reference:
    """Mitsuba's render of the scene with the fitted materials as phongval_phong: the same integrator, spp,
    batches and seeds as the reference, so the exact split compares like with like."""
    render_xml = os.path.join(stage, ".phongval-fitted-render.xml")  # paths relative to the stage, where it is
    write_fitted_xml(run.scene, run.fits, render_xml)
    try:
        fitted = load(render_xml, config.scene)
        base = dataclasses.replace(config.reference, integrator=run.integrator, path=None)
        meta = run.reference.meta
        parts = meta.get("parts") or [{"spp": meta.get("spp"), "batches": meta.get("batches"),
                                       "seed": meta.get("seed")}]
        refs = [reference_for(fitted, dataclasses.replace(base, spp=p["spp"], batches=p["batches"],
                                                          seed=p["seed"]), progress)[0] for p in parts]
        ref = refs[0] if len(refs) == 1 else combine_references(refs)
    finally:
        os.remove(render_xml)
    return ref


def run_transport_fit(scene_path: str, run: FitRun, config: ValidateConfig, progress: Progress | None) -> dict | None:
    """fit.json's `transport_fit`: every fitted material's K_D, K_S and n fitted with Mitsuba's path tracer in the
    loop, beside the caster's fit (caster_comparison, and the sentence saying how far apart they are). None, with a
    warning, when Mitsuba cannot do it: the rest of the report does not depend on it."""
    cam = run.scene.camera
    opts = TransportFitOptions(spp=config.report.transport_spp, variant=config.reference.variant)
    try:
        tf = transport_fit(scene_path, run.reference, run.fits, run.integrator, (cam.width, cam.height), opts,
                           hide_emitters=bool(run.scene.integrator_params.get("hide_emitters", False)),
                           progress=notify(progress, "transport-aware fit (LM iterations)"))
    except PhongvalError as exc:
        log.warning("transport-aware fit not done: %s", exc)
        return {"error": str(exc)}
    doc = tf.to_dict()
    for name, m in tf.materials.items():
        comp = caster_comparison(run.fits[name], m)
        doc["materials"][name].update(caster_comparison=comp, sentence=distance_sentence(name, comp))
    return doc
