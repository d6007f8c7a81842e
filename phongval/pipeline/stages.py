"""The pipeline's stages: the scene, its reference, the caster's basis and the fits of every material."""

from __future__ import annotations

import dataclasses
import logging
import os
import time

import numpy as np

from .. import clock
from ..caster.adaptive import adaptive_basis
from ..caster.basis import Basis, compute_basis
from ..caster.raycast import RayCaster
from ..errors import PhongvalError
from ..fitting.data import material_data
from ..fitting.family import fit_family, fresnel_f0, view_angles
from ..fitting.fit import FitResult, fit_material, with_posterior
from ..reference.cache import load_reference
from ..reference.image import Reference, default_integrator
from ..reference.noise import noise_variance
from ..reference.render import render_reference
from ..reference.textures import TextureEvaluator, texture_evaluator
from ..scene.model import Scene
from ..scene.reader import load_scene
from .fit_json import FIT_JSON_SCHEMA
from .needs import needs
from .options import CasterOptions, Progress, ReferenceOptions, SceneOptions, ValidateConfig
from .results import FitRun

log = logging.getLogger("phongval")


GENERIC_SCENE_NAMES = ("scene", "main")  # public scenes often live as <name>/scene.xml


def scene_label(path: str) -> str:
    """The scene's name in reports: the file's stem, or its folder's name for a generic one (scene.xml)."""
    stem = os.path.splitext(os.path.basename(path))[0]
    folder = os.path.basename(os.path.dirname(os.path.abspath(path)))
    return folder if stem.lower() in GENERIC_SCENE_NAMES and folder else stem


# ------------------------------------------------------------------------------------------------------ stages
def load(scene_path: str, options: SceneOptions = SceneOptions()) -> Scene:
    return load_scene(scene_path, area_light_samples=options.area_samples, spot_falloff=options.spot_falloff,
                      env_lights=options.env_lights, resolution=options.resolution,
                      parameters=dict(options.parameters))


def notify(progress: Progress | None, label: str):
    return progress(label) if progress is not None else None


def reference_for(scene: Scene, options: ReferenceOptions, progress: Progress | None = None,
                  check_finite: bool = True) -> tuple[Reference, str]:
    """The reference a fit uses and its integrator: options.path when given, else rendered (or taken from the
    cache). With check_finite, a non-finite reference is an error naming where it came from."""
    if options.path:
        ref = load_reference(options.path, expect_shape=(scene.camera.height, scene.camera.width))
        ref.check_finite(options.path)
        return ref, ref.meta.get("integrator") or options.integrator or "path"
    integrator = options.integrator or default_integrator(scene.integrator)
    ref = render_reference(scene, integrator, spp=options.spp_for(scene), batches=options.batches,
                           seed=options.seed, max_depth=options.max_depth, variant=options.variant,
                           cache=options.cache(), progress=notify(progress, f"reference {scene_label(scene.path)}"))
    resumed = ref.meta.get("batches_cached", 0) if ref.meta.get("cache") != "hit" else 0
    if resumed:
        log.info("reference: resumed, %d of %d batches taken from the cache", resumed, ref.meta["batches"])
    if check_finite:
        ref.check_finite(f"reference of {scene.path}")
    return ref, integrator


TEXTURED_AUTO_SUPERSAMPLE = 4  # the fixed k a textured scene uses when asked for 'auto' (not textured yet)


def caster_basis(scene: Scene, ref: Reference, options: CasterOptions, texture: TextureEvaluator | None = None
           ) -> tuple[Basis, dict | None]:
    """The Phong basis; with `texture`, each sample's diffuse term times its texture value (K_D(x) = k_d T(x))."""
    if texture is not None:
        k = options.supersample
        if k == "auto":
            log.warning("textured materials: adaptive supersampling does not evaluate textures yet; using k = %d",
                        TEXTURED_AUTO_SUPERSAMPLE)
            k = TEXTURED_AUTO_SUPERSAMPLE
        return compute_basis(scene, supersample=k, texture=texture), None
    if options.supersample == "auto":
        sigma = np.sqrt(noise_variance(ref.mean, ref.variance))  # refine to the noise the fit sees
        basis, adaptive = adaptive_basis(scene, sigma, max_supersample=options.max_supersample)
        return basis, adaptive.to_dict()
    return compute_basis(scene, supersample=options.supersample), None


def _family(scene: Scene, name: str, data, result: FitResult, fit_config, theta_o: np.ndarray) -> None:
    """The model family of one material (phongval.fitting.family) into result.extra["family"], its time into timings."""
    t = time.perf_counter()
    f0, source = fresnel_f0(scene.materials[scene.material_index(name)])
    with clock.stage("family"):
        result.extra["family"] = fit_family(data, result, fit_config, f0, theta_o[data.pixels], source)
    result.timings["family_s"] = time.perf_counter() - t


CHECKPOINT_STEP = 4  # a checkpoint fit of --spp auto uses every k-th pixel, k up to this ...
CHECKPOINT_PIXELS = 4000  # ... keeping at least this many (the noise shares it reads are per-pixel averages)


def checkpoint_step(n_pixels: int) -> int:
    """Every how many pixels a checkpoint fit of a material with n_pixels pixels keeps (1: all)."""
    return max(1, min(CHECKPOINT_STEP, n_pixels // CHECKPOINT_PIXELS))


def fit_scene(scene: Scene, ref: Reference, integrator: str, config: ValidateConfig,
              exclude: np.ndarray | None = None, progress: Progress | None = None,
              basis: tuple[Basis, dict | None] | None = None, texture: TextureEvaluator | None = None,
              centres=None, family: bool = True, previous: "FitRun | None" = None,
              checkpoint: bool = False) -> FitRun:
    """Fit every fittable material (or config.fit.material). A material that cannot be fitted (not fittable, no
    usable pixels, no light) is recorded in `skipped` with its reason; the others are still fitted. basis: the
    (Basis, adaptive record) to reuse, else computed here. texture: the scene's TextureEvaluator (the one that
    made `basis`, when given); None: found here when the basis is computed here. centres: the pixel-centre
    G-buffer (for the family's view angles), cast here when not given. family: fit the model family too (--spp
    auto's doublings leave it to the last). previous: fits of these materials already made on this very `ref`
    without a posterior (--spp auto's last doubling): each made on all its pixels gets its posterior
    (fitting.with_posterior) instead of a new fit; previous skips are kept. checkpoint: a fit --spp auto only reads the settle rule from, on every
    `checkpoint_step`-th pixel (the noise shares and the predicted doublings are per-pixel averages, which a
    subsample estimates as well at a fraction of the statistics' cost; result.extra["pixel_step"] says which)."""
    names = [config.fit.material] if config.fit.material else [m.name for m in scene.materials]
    if config.fit.material:
        scene.material_index(config.fit.material)  # a clear error for an unknown name
    t0 = time.perf_counter()
    if basis is None:
        texture = texture if texture is not None else texture_evaluator(scene, config.reference.variant)
        with clock.stage("cast"):
            basis, adaptive = caster_basis(scene, ref, config.caster, texture)
    else:
        basis, adaptive = basis  # made by the caller, with `texture` when the scene has textures
    t_basis = time.perf_counter() - t0
    fit_config = config.fit.config(config.reference.seed)
    with clock.stage("cast"):
        theta_o = view_angles(scene, centres if centres is not None else RayCaster(scene).primary(1)) if family else None
    fits, skipped = {}, {}
    for name in names:
        mat = scene.materials[scene.material_index(name)]
        if not mat.fittable:
            skipped[name] = mat.reason
            continue
        if previous is not None and name not in previous.fits:
            skipped[name] = previous.skipped.get(name, "not fitted at the last doubling")
            continue
        try:
            data = material_data(scene, basis, ref, name, integrator, exclude=exclude)
            step = checkpoint_step(data.n_pixels) if checkpoint else 1
            data = data.every(step)
            if previous is not None and "pixel_step" not in previous.fits[name].extra:
                result = with_posterior(previous.fits[name], fit_config, notify(progress, f"posterior {name}"))
                result = dataclasses.replace(result, extra=dict(result.extra))
            else:  # (a checkpoint on part of the pixels is refitted on all of them)
                result = fit_material(data, fit_config, progress=notify(progress, f"posterior {name}"))
            need = needs(result, mat.bsdf == "diffuse", config.report.full)
            result.extra["report"] = need.to_dict()
            if step > 1:
                result.extra["pixel_step"] = step
            if family and need.lobes:
                _family(scene, name, data, result, fit_config, theta_o)
        except PhongvalError as exc:
            skipped[name] = str(exc)
            continue
        _annotate(result, config, t_basis, adaptive, data, texture, name)
        fits[name] = result
    return FitRun(scene=scene, reference=ref, integrator=integrator, fits=fits, skipped=skipped, basis=basis,
                  basis_seconds=t_basis, adaptive=adaptive)


def _annotate(result: FitResult, config: ValidateConfig, t_basis: float, adaptive: dict | None, data,
              texture: TextureEvaluator | None, name: str) -> None:
    """A material's fit records what it came from: the basis time, adaptive supersampling, its pixels, textures."""
    result.timings["basis_s"] = t_basis
    if adaptive is not None:
        result.extra["adaptive_supersampling"] = adaptive
    result.extra["pixel_index"] = data.pixels
    if texture is not None and name in texture.textures:  # fit.json names the texture K_D scales
        k = TEXTURED_AUTO_SUPERSAMPLE if config.caster.supersample == "auto" else config.caster.supersample
        result.extra["k_d_texture"] = {**texture.textures[name].to_dict(), "supersample": k,
                                       "evaluation": texture.stats.to_dict()}  # counts over the scene's basis


def fit_json(result: FitResult) -> dict:
    """One material's entry of fit.json (the pixel index stays in memory)."""
    d = result.to_dict()
    d.pop("pixel_index", None)
    corr = d.get("correlations")
    if isinstance(corr, dict) and corr.get("samples_thinned") is not None:
        # JSON as it stands (a caller that dumps it gets the draws inline, which read_samples reads); the report
        # writers move them to the binary samples file (fit_json.move_samples)
        d["correlations"] = {**corr, "samples_thinned": np.asarray(corr["samples_thinned"]).tolist()}
    return d


def fit_document(run: FitRun, config: ValidateConfig) -> dict:
    """The fit.json of `phongval fit`."""
    return {"schema": FIT_JSON_SCHEMA, "scene": run.scene.path, "integrator": run.integrator,
            "supersample": config.caster.supersample,
            "reference": {k: v for k, v in run.reference.meta.items() if k != "scene"},
            "materials": {n: fit_json(f) for n, f in run.fits.items()}, "not_fitted": run.skipped}
