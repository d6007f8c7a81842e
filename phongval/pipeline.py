"""The validation pipeline: one place where the stages are composed.

    Scene --reference--> Reference --correspondence--> Correspondence
    Scene --caster/shading--> Basis --fitting--> FitResult --analysis--> Departure --report--> files, fit.json

`validate(scene_path, out, config)` runs every stage for one scene and publishes its report folder whole;
`fit(scene_path, config)` stops after the fits. Both take a frozen `ValidateConfig` (scene, reference, caster,
fit and report options, each with its defaults defined once here) and return data: nothing here prints. The
command line (cli.py), the batch runner (batch.py) and the time study (study.py) build a config and call these.
Stage notices go to the `phongval` logger; long work reports through an optional `progress(label)` factory that
returns a `(done, total)` callback.
"""

from __future__ import annotations

import dataclasses
import glob
import hashlib
import json
import logging
import math
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .caster.adaptive import LEVELS as AUTO_LEVELS
from .caster.adaptive import adaptive_basis
from .analysis.departure import exact_split, flip_map, local_pairs, material_departure, pixel_angles
from .scene.envmap import DEFAULT_ENV_LIGHTS
from .errors import InputError, OutputError, PhongvalError, SceneError
from .fitting.family import fit_family, fresnel_f0, view_angles
from .fitting.config import FitConfig
from .fitting.fit import FitResult, fit_material, with_posterior
from .fitting.posterior import laplace_widths
from .fitting.data import material_data, material_variance
from .imageio import atomic_path, check_output, deferred_interrupt
from .analysis.lighting import lighting_error
from .bsdf.views import directional_albedo, lobe_slices, observed_ranges, halfdiff_residual
from .bsdf.intrinsic import intrinsic_fits, lobe_residual
from .bsdf.lobes import phong_lobe_from_params
from .bsdf.physical import physical_bsdfs
from .plots.albedo import plot_albedo
from .plots.halfdiff import plot_halfdiff_residual
from .plots.lobes import plot_lobe_slices
from .bsdf.quadrature import tabulate
from .reference.phong_bsdf import export_fitted_xml
from .reference.noise import noise_variance
from .caster.raycast import RayCaster
from .reference.image import INTEGRATORS, Reference, combine_references, default_integrator
from .reference.correspondence import Correspondence, check_correspondence
from .reference.cache import ReferenceCache, load_reference
from .reference.render import render_reference
from .report.verdict import anomalies
from .report.index import write_index
from .report.page import write_material_report
from .report.mtl import write_mtl
from .scene.model import SPOT_FALLOFFS, PhongParams, Scene
from .scene.files import file_digest, referenced_files
from .scene.reader import load_scene
from .caster.basis import Basis, compute_basis
from .report.spp import spp_context
from .reference.textures import TextureEvaluator, texture_evaluator
from .fitting.transport import TransportFitOptions, caster_comparison, distance_sentence, transport_fit

__all__ = ["SceneOptions", "ReferenceOptions", "CasterOptions", "FitOptions", "ReportOptions", "ValidateConfig",
           "FitRun", "ValidationResult", "Progress", "load", "reference_for", "fit", "fit_document", "validate",
           "run_key", "up_to_date", "scene_label", "provenance", "validate_many", "fit_scene", "fit_json"]

log = logging.getLogger("phongval")
AUTO_START_SPP = 64  # --spp auto's first reference
AUTO_BATCHES = 8  # batches of each doubling's new reference (its own noise estimate)
AUTO_NOISE_SHARE = 0.10  # a material is settled when the noise explains under this share of the residual variance
AUTO_WIDTH_CHANGE = 0.10  # ... or when its 68% widths moved by less than this fraction over the last doubling
AUTO_DRIFT = 1.0  # ... and, either way, its optimum moved by less than this many of its 68% widths (the drift guard)
AUTO_DRIFT_WINDOW = 2  # ... over each of this many last doublings; the width rule needs them all (one small move
# can be chance: conductor_copper_directional's n moved 2.9, 0.15, 3.4 widths over its doublings from 64 spp)
AUTO_PRECISION = 0.003  # ... or when every 68% width is under this fraction of its value (K_D = rho/pi within 0.5%
# at over 3 sd: a noise-limited material known to that precision cannot change its answer by more samples)
AUTO_WIDTH_PARAMS = ("k_d.g", "k_s.g", "n")
LOBE_DPI = 90  # the lobe figures' resolution: the seed's table (11 in wide) is then 990 px, within MAX_FIGURE_WIDTH

Progress = Callable[[str], Callable[[int, int], None] | None]
"""A factory of progress callbacks: progress(label) -> callback(done, total), or None for no progress."""


# ------------------------------------------------------------------------------------------------------ options
def _bad(options, name: str, expected: str, got) -> None:
    raise InputError(f"{type(options).__name__}.{name}: expected {expected}, got {got!r}")


def _positive(options, name: str, expected: str = "a positive integer") -> None:
    v = getattr(options, name)
    if not isinstance(v, int) or isinstance(v, bool) or v < 1:
        _bad(options, name, expected, v)


@dataclass(frozen=True)
class SceneOptions:
    """How a scene is read. resolution : (width, height) overriding the film, or None; area_samples : point-light
    patches per area emitter; spot_falloff : 'mitsuba' (its linear ramp, exact) or 'seed' ((D.L)^sd)."""
    resolution: tuple[int, int] | None = None
    area_samples: int = 16
    spot_falloff: str = "mitsuba"
    env_lights: int = DEFAULT_ENV_LIGHTS  # directional lights per envmap emitter (median cut, phongval.scene.envmap)
    parameters: tuple[tuple[str, str], ...] = ()  # the scene's $name values (-D NAME=VALUE), sorted pairs

    def __post_init__(self):
        if self.resolution is not None and (len(self.resolution) != 2 or min(self.resolution) < 1):
            _bad(self, "resolution", "(width, height), both >= 1", self.resolution)
        _positive(self, "area_samples")
        _positive(self, "env_lights")
        if self.spot_falloff not in SPOT_FALLOFFS:
            _bad(self, "spot_falloff", f"one of {', '.join(SPOT_FALLOFFS)}", self.spot_falloff)


@dataclass(frozen=True)
class ReferenceOptions:
    """The Mitsuba reference. integrator None: the scene's own when it is path or direct, else path. spp None: the
    scene's own sample_count, at least min_spp. path: an existing reference EXR to use instead of rendering.
    cache_dir None: $PHONGVAL_CACHE or ~/.cache/phongval; use_cache False: neither read nor write it."""
    integrator: str | None = None
    spp: int | str | None = "auto"
    min_spp: int = 256
    max_spp: int = 2048
    batches: int = 16
    seed: int = 0
    max_depth: int | None = None
    variant: str | None = None
    cache_dir: str | None = None
    use_cache: bool = True
    path: str | None = None

    def __post_init__(self):
        if self.integrator is not None and self.integrator not in INTEGRATORS:
            _bad(self, "integrator", f"one of {', '.join(INTEGRATORS)} or None", self.integrator)
        if self.spp is not None and self.spp != "auto":
            _positive(self, "spp", "a positive integer, 'auto' or None")
        if self.max_depth is not None:
            _positive(self, "max_depth")
        _positive(self, "min_spp")
        if not isinstance(self.max_spp, int) or self.max_spp < AUTO_START_SPP:
            _bad(self, "max_spp", f"an integer >= {AUTO_START_SPP} (where --spp auto starts)", self.max_spp)
        if not isinstance(self.batches, int) or self.batches < 2:
            _bad(self, "batches", "an integer >= 2 (the noise estimate needs two batches)", self.batches)

    def spp_for(self, scene: Scene) -> int:
        if self.spp == "auto":
            raise ValueError("spp 'auto' has no fixed value: auto_reference chooses it")
        return self.spp if self.spp is not None else max(scene.sample_count, self.min_spp)

    def cache(self) -> ReferenceCache | None:
        return ReferenceCache(self.cache_dir) if self.use_cache else None


@dataclass(frozen=True)
class CasterOptions:
    """The Phong basis. supersample : k (k x k stratified samples per pixel) or 'auto' (adaptive, refined to the
    reference's noise, at most max_supersample per side)."""
    supersample: int | str = 4
    max_supersample: int = 27

    def __post_init__(self):
        if self.supersample != "auto":
            _positive(self, "supersample", "a positive integer or 'auto'")
        if self.max_supersample not in AUTO_LEVELS:
            _bad(self, "max_supersample", f"one of {', '.join(map(str, AUTO_LEVELS))}", self.max_supersample)


@dataclass(frozen=True)
class FitOptions:
    """The fits. material None: every fittable material; posterior False: optimum and model choice only. The
    posterior's seed is the reference's (ReferenceOptions.seed), so one --seed fixes the whole run."""
    walkers: int = 32
    steps: int = 10000
    posterior: bool = True
    material: str | None = None
    weights: str = "model"  # the likelihood's pixel variances: "model" (predicted from a first fit) or "measured"

    def __post_init__(self):
        _positive(self, "walkers")
        _positive(self, "steps")
        if self.weights not in ("model", "measured"):
            _bad(self, "weights", "'model' or 'measured'", self.weights)

    def config(self, seed: int) -> FitConfig:
        return FitConfig(walkers=self.walkers, max_steps=self.steps, seed=seed, posterior=self.posterior,
                         weights=self.weights)


@dataclass(frozen=True)
class ReportOptions:
    """split : also render the fitted Phong in Mitsuba (the phongval_phong plugin) and split each material's
    departure exactly into the Phong lobe's error and the caster's transport error; transport_fit : also fit each
    material's K_D, K_S and n with Mitsuba's path tracer in the loop (phongval.fitting.transport; costly), at
    transport_spp samples per pixel per render; force : redo a folder that holds the results of the same inputs."""
    split: bool = False
    force: bool = False
    transport_fit: bool = False
    transport_spp: int = 16

    def __post_init__(self):
        _positive(self, "transport_spp")


@dataclass(frozen=True)
class ValidateConfig:
    scene: SceneOptions = field(default_factory=SceneOptions)
    reference: ReferenceOptions = field(default_factory=ReferenceOptions)
    caster: CasterOptions = field(default_factory=CasterOptions)
    fit: FitOptions = field(default_factory=FitOptions)
    report: ReportOptions = field(default_factory=ReportOptions)

    def settings(self) -> dict:
        """Every setting the results depend on (not where the cache lives, nor --force)."""
        d = dataclasses.asdict(self)
        for k in ("cache_dir", "use_cache"):
            d["reference"].pop(k)
        d["report"].pop("force")
        return d


# ------------------------------------------------------------------------------------------------------ results
@dataclass(frozen=True)
class FitRun:
    """The fits of one scene. fits : {material: FitResult}; skipped : {material: why it was not fitted}."""
    scene: Scene
    reference: Reference
    integrator: str
    fits: dict[str, FitResult]
    skipped: dict[str, str]
    basis: Basis
    basis_seconds: float
    adaptive: dict | None = None


@dataclass(frozen=True)
class ValidationResult:
    """A validated scene: `document` is its fit.json (the data every summary is formatted from); `reused` when the
    folder already held the results of the same inputs and nothing was redone. fits, departures and
    correspondence are the live objects of a fresh run (empty or None when reused)."""
    scene_path: str
    label: str
    out: str
    document: dict
    reused: bool
    fits: dict = field(default_factory=dict)
    departures: dict = field(default_factory=dict)
    correspondence: Correspondence | None = None

    @property
    def index_entries(self) -> list[dict]:
        return self.document["index_entries"]

    @property
    def correspondence_passed(self) -> bool:
        return bool(self.document["correspondence"].get("passed", True))


def provenance(command: str | None = None) -> dict:
    """What made a report: phongval's version, the git commit of its source (with "-dirty" when the checkout has
    uncommitted changes; None outside a git checkout) and the command (the CLI's argv, or the caller's words)."""
    from . import __version__

    here = os.path.dirname(os.path.abspath(__file__))
    commit = None
    try:
        head = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode == 0:
            dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--", "."], capture_output=True,
                                   text=True, timeout=10)
            commit = head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.TimeoutExpired):  # no git here: the version alone identifies the code
        commit = None
    return {"phongval": __version__, "commit": commit, "command": command}


def scene_label(path: str) -> str:
    return os.path.splitext(os.path.basename(path))[0]


# ------------------------------------------------------------------------------------------------------ stages
def load(scene_path: str, options: SceneOptions = SceneOptions()) -> Scene:
    return load_scene(scene_path, area_light_samples=options.area_samples, spot_falloff=options.spot_falloff,
                      env_lights=options.env_lights, resolution=options.resolution,
                      parameters=dict(options.parameters))


def _notify(progress: Progress | None, label: str):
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
                           cache=options.cache(), progress=_notify(progress, f"reference {scene_label(scene.path)}"))
    resumed = ref.meta.get("batches_cached", 0) if ref.meta.get("cache") != "hit" else 0
    if resumed:
        log.info("reference: resumed, %d of %d batches taken from the cache", resumed, ref.meta["batches"])
    if check_finite:
        ref.check_finite(f"reference of {scene.path}")
    return ref, integrator


TEXTURED_AUTO_SUPERSAMPLE = 4  # the fixed k a textured scene uses when asked for 'auto' (not textured yet)


def _basis(scene: Scene, ref: Reference, options: CasterOptions, texture: TextureEvaluator | None = None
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
    result.extra["family"] = fit_family(data, result, fit_config, f0, theta_o[data.pixels], source)
    result.timings["family_s"] = time.perf_counter() - t


def fit_scene(scene: Scene, ref: Reference, integrator: str, config: ValidateConfig,
              exclude: np.ndarray | None = None, progress: Progress | None = None,
              basis: tuple[Basis, dict | None] | None = None, texture: TextureEvaluator | None = None,
              centres=None, family: bool = True, previous: "FitRun | None" = None) -> FitRun:
    """Fit every fittable material (or config.fit.material). A material that cannot be fitted (not fittable, no
    usable pixels, no light) is recorded in `skipped` with its reason; the others are still fitted. basis: the
    (Basis, adaptive record) to reuse, else computed here. texture: the scene's TextureEvaluator (the one that
    made `basis`, when given); None: found here when the basis is computed here. centres: the pixel-centre
    G-buffer (for the family's view angles), cast here when not given. family: fit the model family too (--spp
    auto's doublings leave it to the last). previous: fits of these materials already made on this very `ref`
    without a posterior (--spp auto's last doubling): each gets its posterior (fitting.with_posterior) instead of
    a new fit; previous skips are kept."""
    names = [config.fit.material] if config.fit.material else [m.name for m in scene.materials]
    if config.fit.material:
        scene.material_index(config.fit.material)  # a clear error for an unknown name
    t0 = time.perf_counter()
    if basis is None:
        texture = texture if texture is not None else texture_evaluator(scene, config.reference.variant)
        basis, adaptive = _basis(scene, ref, config.caster, texture)
    else:
        basis, adaptive = basis  # made by the caller, with `texture` when the scene has textures
    t_basis = time.perf_counter() - t0
    fit_config = config.fit.config(config.reference.seed)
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
            if previous is not None:
                result = with_posterior(previous.fits[name], fit_config, _notify(progress, f"posterior {name}"))
                result = dataclasses.replace(result, extra=dict(result.extra))
            else:
                result = fit_material(data, fit_config, progress=_notify(progress, f"posterior {name}"))
            if family:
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


def _widths(f: FitResult) -> dict[str, float]:
    """The 68% widths of K_D, K_S (green) and n where the fit has them: the posterior's, else the Laplace
    approximation's at the optimum (2 sd; n's through its log10, 2 sd n ln 10), which --spp auto's intermediate
    doublings use instead of a posterior of their own."""
    post = f.posterior or {}
    if post:
        return {k: float(post[k]["ci68"][1] - post[k]["ci68"][0]) for k in AUTO_WIDTH_PARAMS if k in post}
    try:
        lap = laplace_widths(f)
    except PhongvalError:
        return {}
    if lap.get("sd") is None:
        return {}
    sd = dict(zip(lap["names"], lap["sd"]))
    out = {k: 2.0 * sd[k] for k in AUTO_WIDTH_PARAMS if k in sd}
    if "log10_n" in sd and f.optimum.get("n"):
        out["n"] = 2.0 * sd["log10_n"] * f.optimum["n"] * math.log(10.0)
    return out


def _optimum_values(f: FitResult) -> dict[str, float]:
    """The optimum's K_D, K_S (green) and n, keyed like AUTO_WIDTH_PARAMS (n absent without a specular term)."""
    o = f.optimum
    vals = {"k_d.g": o["k_d"][1], "k_s.g": o["k_s"][1], "n": o.get("n")}
    return {k: float(v) for k, v in vals.items() if v is not None}


def _drift(f: FitResult, before: FitResult) -> float:
    """The largest move of the optimum's K_D, K_S and n over the last doubling, in units of its 68% width now, or
    of AUTO_PRECISION of its value where that is larger: a move far below the precision the precision rule asks
    (a Phong-exact floor's K_D moving 2e-5 of its value, twice its 1e-5-wide interval) cannot change the answer."""
    now, then, widths = _optimum_values(f), _optimum_values(before), _widths(f)
    scale = {k: max(w, AUTO_PRECISION * abs(now.get(k, 0.0))) for k, w in widths.items()}
    moves = [abs(now[k] - then[k]) / scale[k] if scale[k] > 0 else float("inf")
             for k in widths if k in now and k in then]
    return max(moves, default=0.0)


def _settled(f: FitResult, history: Sequence[FitResult] = ()) -> str | None:
    """Why one more doubling of spp would not change this material's fit, or None when it might: the noise is
    under AUTO_NOISE_SHARE of the fit's information on each of K_D, K_S and n (fitting.noise_shares: the share of
    var_p in var_p + sigma_model^2, weighted by the pixels that fix that parameter), or every 68% width
    moved by less than AUTO_WIDTH_CHANGE since the last doubling (the widths no longer follow the noise) with
    AUTO_DRIFT_WINDOW doublings behind it; and in either case the optimum moved by less than AUTO_DRIFT of its 68%
    widths over each of the last AUTO_DRIFT_WINDOW doublings it has (the drift guard: the widths can settle while
    the optimum still moves with the noise's share of the weights). A material whose every 68% width is under
    AUTO_PRECISION of its value is settled as well: a noise-limited one (Phong exact) is then known to the
    precision its K_D = rho/pi check asks, and would otherwise take the run to the cap.
    history: this material's fits at the earlier doublings, oldest first."""
    chain = [*history, f][-(AUTO_DRIFT_WINDOW + 1):]
    drift = max((_drift(b, a) for a, b in zip(chain, chain[1:])), default=0.0)
    if drift >= AUTO_DRIFT:
        return None
    now, values = _widths(f), _optimum_values(f)
    shares = {k: v for k, v in (f.chi2.get("noise_share") or {}).items() if k in now}
    if shares and max(shares.values()) < AUTO_NOISE_SHARE:
        return ("noise " + ", ".join(f"{k.split('.')[0].upper()} {100 * v:.2g}%" for k, v in shares.items())
                + " of the fit's information")
    rel = {k: w / abs(values[k]) if values.get(k) else math.inf for k, w in now.items()}
    if rel and max(rel.values()) < AUTO_PRECISION:
        return ("68% widths " + ", ".join(f"{k.split('.')[0].upper()} {100 * r:.2g}%" for k, r in rel.items())
                + f" of the values, under {100 * AUTO_PRECISION:g}%")
    if len(chain) <= AUTO_DRIFT_WINDOW:
        return None
    then = _widths(chain[-2])
    if not now or set(now) != set(then):
        return None
    moved = max(abs(now[k] - then[k]) / then[k] if then[k] > 0 else float("inf") for k in now)
    return (f"68% widths moved {100 * moved:.1f}% over the last doubling and the optimum at most {drift:.2f}"
            f" widths over each of the last {AUTO_DRIFT_WINDOW}"
            if moved < AUTO_WIDTH_CHANGE else None)


def auto_reference(scene: Scene, config: ValidateConfig, exclude: np.ndarray | None = None,
                   progress: Progress | None = None, centres=None) -> tuple[Reference, str, FitRun, dict]:
    """`--spp auto`: render the reference in doublings and refit after each (the basis is computed once); stop
    when every fitted material is settled (`_settled`) or the next doubling would pass config.reference.max_spp.

    The first reference has AUTO_START_SPP samples; each doubling renders a new, independent reference with as
    many samples as all before it (AUTO_BATCHES batches, seeds after the earlier ones') and combines them
    (`combine_references`: spp-weighted mean, the variances of the parts' means). Every part is a reference of its
    own in the cache, so a later run continues from the parts an earlier one rendered and one that asks for fewer
    takes a prefix of them; batches grow with the doublings, so Mitsuba's per-render cost stays small. Returns the
    combined reference, its integrator, its fits and the record of every doubling for fit.json."""
    opts = config.reference
    texture = texture_evaluator(scene, opts.variant)
    basis = None if config.caster.supersample == "auto" else _basis(scene, None, config.caster, texture)
    parts, stages, history, rule = [], [], [], None
    # the doublings decide with the optimum and Laplace widths; the posterior runs once, on the final reference
    stage_config = dataclasses.replace(config, fit=dataclasses.replace(config.fit, posterior=False))
    while True:
        t0 = time.perf_counter()
        new_spp = AUTO_START_SPP if not parts else sum(int(r.meta["spp"]) for r in parts)
        part_opts = dataclasses.replace(opts, spp=new_spp, batches=AUTO_BATCHES,
                                        seed=opts.seed + AUTO_BATCHES * len(parts))
        part, integrator = reference_for(scene, part_opts, progress)
        parts.append(part)
        ref = combine_references(parts)
        t_ref = time.perf_counter() - t0
        centres = centres if centres is not None else RayCaster(scene).primary(1)
        run = fit_scene(scene, ref, integrator, stage_config, exclude, progress, basis=basis, texture=texture,
                        centres=centres, family=False)
        basis = (run.basis, run.adaptive) if config.caster.supersample != "auto" else None
        why = {n: _settled(f, [h[n] for h in history if n in h]) for n, f in run.fits.items()}
        spp = int(ref.meta["spp"])
        stages.append({"spp": spp, "render_seconds": part.meta.get("render_seconds", 0.0)
                       if part.meta.get("cache") != "hit" else 0.0, "seconds": time.perf_counter() - t0,
                       "reference_seconds": t_ref,
                       "materials": {n: {"reduced_chi2_noise_only": f.chi2["reduced_chi2_noise_only"],
                                         "noise_share": f.chi2["noise_share"], "noise_rms": f.chi2["noise_rms"],
                                         "signal_rms": f.chi2["signal_rms"],
                                         "sigma_model": f.optimum["sigma_model"],
                                         "widths_68": _widths(f), "optimum": _optimum_values(f),
                                         "settled": why[n]} for n, f in run.fits.items()}})
        log.info("spp auto: %d spp, %s", spp, "; ".join(f"{n}: {w or 'not settled'}" for n, w in why.items()))
        if all(why.values()):
            rule = "every material settled: " + "; ".join(f"{n}: {w}" for n, w in why.items())
            break
        if 2 * spp > opts.max_spp:
            rule = (f"--max-spp {opts.max_spp} reached; not settled: "
                    + ", ".join(n for n, w in why.items() if not w))
            break
        history = (history + [run.fits])[-AUTO_DRIFT_WINDOW:]
    # the last doubling's fits are the final ones: each adds its posterior and the model family, nothing is refitted
    t_final = time.perf_counter()
    run = fit_scene(scene, ref, integrator, config, exclude, progress, basis=basis or (run.basis, run.adaptive),
                    texture=texture, centres=centres, previous=run)
    stages[-1]["final_seconds"] = time.perf_counter() - t_final
    return ref, integrator, run, {"spp": spp, "max_spp": opts.max_spp, "rule": rule, "stages": stages,
                                  "noise_share": AUTO_NOISE_SHARE, "width_change": AUTO_WIDTH_CHANGE,
                                  "precision": AUTO_PRECISION,
                                  "drift": AUTO_DRIFT, "drift_window": AUTO_DRIFT_WINDOW}


def fit(scene_path: str, config: ValidateConfig = ValidateConfig(), progress: Progress | None = None) -> FitRun:
    """Load the scene, get its reference and fit its materials (no correspondence check, no report)."""
    scene = load(scene_path, config.scene)
    if config.reference.spp == "auto":
        return auto_reference(scene, config, progress=progress)[2]
    ref, integrator = reference_for(scene, config.reference, progress)
    return fit_scene(scene, ref, integrator, config, progress=progress)


def fit_json(result: FitResult) -> dict:
    """One material's entry of fit.json (the pixel index stays in memory)."""
    d = result.to_dict()
    d.pop("pixel_index", None)
    return d


def fit_document(run: FitRun, config: ValidateConfig) -> dict:
    """The fit.json of `phongval fit`."""
    return {"scene": run.scene.path, "integrator": run.integrator, "supersample": config.caster.supersample,
            "reference": {k: v for k, v in run.reference.meta.items() if k != "scene"},
            "materials": {n: fit_json(f) for n, f in run.fits.items()}, "not_fitted": run.skipped}


# ------------------------------------------------------------------------------------------------ reuse and keys
def run_key(path: str, config: ValidateConfig) -> str:
    """What a validate run's outputs depend on: the bytes of the scene and of every file it references, every
    setting, and phongval's own source."""
    if not os.path.isfile(path):
        raise SceneError(f"{path}: scene file not found")
    h = hashlib.sha256(file_digest(referenced_files(path, config.scene.parameters)).encode())
    h.update(json.dumps(config.settings(), sort_keys=True, default=str).encode())
    h.update(file_digest(sorted(glob.glob(os.path.join(os.path.dirname(os.path.abspath(__file__)), "*.py")))).encode())
    return h.hexdigest()[:32]


_REUSE_KEYS = {"files": list, "index_entries": list, "materials": dict, "correspondence": dict, "not_fitted": dict}


def up_to_date(out: str, key: str) -> dict | None:
    """The stored fit.json of `out` when its run key matches and every report file it lists exists."""
    try:
        with open(os.path.join(out, "fit.json")) as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("run_key") != key:
        return None
    # a fit.json lacking any key the reuse needs (or listing no files) is not trusted: the work is redone
    if not all(isinstance(doc.get(k), t) for k, t in _REUSE_KEYS.items()):
        return None
    files = doc["files"]
    if not files or not all(isinstance(f, str) for f in files):
        return None
    if not all(os.path.isfile(os.path.join(out, f)) for f in files):
        return None
    return doc


# ------------------------------------------------------------------------------------------ staging and publishing
class _Staged:
    """A staging folder `out/.phongval-stage-*` for a report; removed on exit, whatever happened. An OutputError
    raised while writing into it names the file's place in `out`, where it would have been published."""

    def __init__(self, out: str):
        self.out = out

    def __enter__(self) -> str:
        try:
            self.stage = tempfile.mkdtemp(prefix=".phongval-stage-", dir=self.out)
        except OSError as exc:
            raise OutputError.from_os(self.out, exc) from None
        return self.stage

    def __exit__(self, exc_type, exc, tb):
        shutil.rmtree(self.stage, ignore_errors=True)
        if isinstance(exc, OutputError) and exc.path.startswith(self.stage):
            raise OutputError(os.path.join(self.out, os.path.relpath(exc.path, self.stage)), exc.reason) from None
        if isinstance(exc, OSError):
            raise OutputError.from_os(os.path.join(self.out, os.path.relpath(exc.filename, self.stage))
                                      if isinstance(exc.filename, str) and exc.filename.startswith(self.stage)
                                      else self.out, exc) from None
        return False


def _publish(stage: str, out: str) -> None:
    """Move every file of `stage` to the same place in `out` (renames within one file system), fit.json last: a
    folder whose fit.json names these files holds all of them. SIGINT waits until the moves are done."""
    with deferred_interrupt():
        moves = []
        for d, _, fs in os.walk(stage):
            for f in fs:
                src = os.path.join(d, f)
                moves.append((os.path.relpath(src, stage) == "fit.json", src,
                              os.path.join(out, os.path.relpath(src, stage))))
        for _, src, dst in sorted(moves):
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            os.replace(src, dst)


# ------------------------------------------------------------------------------------------------------ validate
def _fitted_params(scene: Scene, fits: dict[str, FitResult]) -> list[PhongParams]:
    """Every material's Phong parameters: the fitted optimum where there is one, else the BSDF-derived start."""
    params = [m.phong for m in scene.materials]
    for name, f in fits.items():
        i = scene.material_index(name)
        o = f.optimum
        params[i] = PhongParams(k_e=scene.materials[i].phong.k_e, k_a=o["k_a"], k_d=o["k_d"], k_s=o["k_s"],
                                shininess=o["n"] if o["n"] is not None else 1.0)
    return params


def _plugin_params(fits: dict[str, FitResult]) -> dict[str, PhongParams]:
    """The fitted K_D, K_S and n of every fitted material for the phongval_phong plugin (no K_A: a path tracer does
    the interreflection K_A stands for). A material of model A (lit by the ambient alone: a constant sky, which
    Mitsuba lights the scene with as a light source) gets K_D = K_A, the Lambertian K_A I_AL is under that sky."""
    out = {}
    for name, f in fits.items():
        o = f.optimum
        out[name] = PhongParams(k_d=o["k_a"] if f.model == "A" else o["k_d"], k_s=o["k_s"] if o["n"] is not None else 0.0,
                                shininess=o["n"] if o["n"] is not None else 1.0)
    return out


def _group_members(scene: Scene, names) -> dict[str, int]:
    """{material name: its shape's number among the shape groups' shapes} for each material in `names` that is a
    shape group's own unnamed BSDF (what export_fitted_xml needs to find it in the file)."""
    out = {}
    for s in list(scene.meshes) + list(scene.quadrics):
        name = scene.materials[s.material].name
        if s.member >= 0 and name in names:
            out.setdefault(name, s.member)
    return out


def _write_fitted_xml(scene: Scene, fits: dict, path: str, relative_to: str | None = None) -> None:
    """The scene with every fitted material replaced by the plugin (export_fitted_xml), its shapes' own materials,
    load-time parameters and shape groups' BSDFs given as the scene reader found them."""
    export_fitted_xml(scene.path, _plugin_params(fits), path, relative_to=relative_to,
                      shape_materials=scene.shape_materials(), parameters=scene.parameters,
                      group_members=_group_members(scene, fits))


def _export_fitted(scene: Scene, fits: dict, stage: str, out: str) -> str | None:
    """fitted.xml in the report: the scene with every fitted material replaced by the plugin with its fitted
    parameters (paths relative to `out`, where it is published). None, with a warning, when the scene's form does
    not allow it (a material defined in an included file, say): the rest of the report does not depend on it."""
    if not fits:
        return None
    try:
        _write_fitted_xml(scene, fits, os.path.join(stage, "fitted.xml"), relative_to=out)
    except PhongvalError as exc:
        log.warning("fitted.xml not written: %s", exc)
        return str(exc)
    return None


def _render_fitted(scene_path: str, run: FitRun, config: ValidateConfig, stage: str, progress: Progress | None
                   ) -> Reference:
    """Mitsuba's render of the scene with the fitted materials as phongval_phong: the same integrator, spp,
    batches and seeds as the reference, so the exact split compares like with like."""
    render_xml = os.path.join(stage, ".phongval-fitted-render.xml")  # paths relative to the stage, where it is
    _write_fitted_xml(run.scene, run.fits, render_xml)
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


def _transport_fit(scene_path: str, run: FitRun, config: ValidateConfig, progress: Progress | None) -> dict | None:
    """fit.json's `transport_fit`: every fitted material's K_D, K_S and n fitted with Mitsuba's path tracer in the
    loop, beside the caster's fit (caster_comparison, and the sentence saying how far apart they are). None, with a
    warning, when Mitsuba cannot do it: the rest of the report does not depend on it."""
    cam = run.scene.camera
    opts = TransportFitOptions(spp=config.report.transport_spp, variant=config.reference.variant)
    try:
        tf = transport_fit(scene_path, run.reference, run.fits, run.integrator, (cam.width, cam.height), opts,
                           hide_emitters=bool(run.scene.integrator_params.get("hide_emitters", False)),
                           progress=_notify(progress, "transport-aware fit (LM iterations)"))
    except PhongvalError as exc:
        log.warning("transport-aware fit not done: %s", exc)
        return {"error": str(exc)}
    doc = tf.to_dict()
    for name, m in tf.materials.items():
        comp = caster_comparison(run.fits[name], m)
        doc["materials"][name].update(caster_comparison=comp, sentence=distance_sentence(name, comp))
    return doc


def _index_entry(label: str, f: FitResult, dep, page: str, md: str, context: dict) -> dict:
    o = f.optimum
    base = os.path.splitext(os.path.basename(page))[0]
    return {"scene": label, "material": f.material, "model": f.model, "page": os.path.basename(page),
            "md": os.path.basename(md), "thumb": f"{base}_files/thumb.png", "k_d": f"{o['k_d'][1]:.4g}",
            "k_s": f"{o['k_s'][1]:.4g}", "n": f"{o['n']:.4g}" if o["n"] is not None else "-",
            "reduced_chi2": f"{f.chi2['reduced_chi2']:.4g}",
            "chi2_noise": f"{f.chi2['reduced_chi2_noise_only']:.4g}", "flip": f"{dep.metrics['flip']:.4g}",
            "anomalies": "; ".join(anomalies(f, context)) or "-"}


LOBE_MODEL_LABELS = {"phong": "classic Phong (the seed's)", "normalized": "normalised Phong",
                     "blinn": "Blinn-Phong", "phong_schlick": "Phong with Schlick's Fresnel on K_S"}


def _physical_bsdfs(scene, variant: str | None) -> dict:
    """The scene's BSDFs as Mitsuba builds them, for the BSDF-space view; empty (with a warning) when Mitsuba cannot
    give them, since the view is an addition to the report, not a condition of it."""
    try:
        return physical_bsdfs(scene.path, variant, shape_materials=scene.shape_materials(),
                              parameters=scene.parameters)
    except PhongvalError as exc:
        log.warning("BSDF-space view left out: %s", exc)
        return {}


def _lobe_view(physical, f: FitResult, v: np.ndarray, l: np.ndarray, files: str) -> tuple[dict, list]:
    """The material in BSDF space: the seed's lobe table (the fitted Phong's ambient, diffuse, specular and total
    lobes beside the physical lobe at 60, 25 and 0 degrees, the observed range marked), directional albedo of both,
    the (theta_h, theta_d) residual where the scene has pixels, and the intrinsic best fit of each model of the
    family over the whole hemisphere (Ngan et al. 2005's metric), with the scene fit measured the same way.
    Returns (the JSON record, [(caption, file name, PNG bytes)])."""
    o = f.optimum
    scene_fit = PhongParams(k_a=o["k_a"], k_d=o["k_d"], k_s=o["k_s"] if o["n"] is not None else 0.0,
                            shininess=o["n"] if o["n"] is not None else 1.0)
    lobe = phong_lobe_from_params(scene_fit)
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
        out.append(f"{LOBE_MODEL_LABELS[m]} would cut the residual within 70 degrees of the normal from "
                   f"{100 * best['nongrazing_relative_rms']:.0f}% to {100 * fit['nongrazing_relative_rms']:.0f}%.")
    return out


LIGHTING_ERROR_SPP = 256  # the white-Lambertian direct render: cheap, and its noise is reported beside the error


def _lighting_error(scene: Scene, config: ValidateConfig, caster: RayCaster) -> dict | None:
    """For a scene lit by an environment map (where the caster's N directions stand in for an integral), the
    caster's lighting against Mitsuba's on a white Lambertian copy of the scene (phongval.analysis.lighting): how much of a
    residual is the light model rather than Phong. None for scenes of delta lights only (exact by construction)."""
    if getattr(scene, "environment", None) is None:
        return None
    log.info("lighting error of %d environment directions (white Lambertian render)", len(scene.lights))
    t = time.perf_counter()
    k = config.caster.supersample if isinstance(config.caster.supersample, int) else 4
    try:
        err = lighting_error(scene, supersample=k, spp=LIGHTING_ERROR_SPP, batches=8, seed=config.reference.seed,
                             variant=config.reference.variant, cache=config.reference.cache(), caster=caster)
    except PhongvalError as exc:
        log.warning("lighting error not measured: %s", exc)
        return None
    return {**err.to_dict(), "env_lights": config.scene.env_lights, "seconds": time.perf_counter() - t}


def _write_reports(stage: str, label: str, run: FitRun, caster: RayCaster, centres, corr: Correspondence,
                   timings: dict, fitted_ref: Reference | None, made_by: dict, config_variant: str | None,
                   light_err: dict | None = None, transport: dict | None = None, spp_auto: dict | None = None
                   ) -> tuple[dict, list[dict], dict, dict, dict]:
    """Departures, exact splits (with fitted_ref, Mitsuba's render of the fitted Phong) and report pages of every
    fitted material, the scene's index and MTL, into `stage`; the last of the returned dicts is each material's
    equal-error crossover (phongval.analysis.spp, from spp_auto's doublings or the fixed reference)."""
    scene, ref, fits, basis = run.scene, run.reference, run.fits, run.basis
    params = _fitted_params(scene, fits)
    amb = np.ones(3) if {f.ambient_kind for f in fits.values()} == {"unit"} else None
    phong = basis.radiance(params, ambient=amb)
    angles = pixel_angles(scene, caster, gbuffer=centres)
    H, W = basis.shape
    context = {"overrides": ref.meta.get("overrides", []), "correspondence": corr.to_dict(), "timings": timings,
               "provenance": made_by, "lighting_error": light_err}
    flip_error = flip_map(ref.mean, phong) if fits else None  # one FLIP map; each material averages its pixels
    departures, entries, splits, lobes, crossovers = {}, [], {}, {}, {}
    physical = _physical_bsdfs(scene, config_variant) if fits else {}
    for name, f in fits.items():
        mask = np.zeros(H * W, bool)
        mask[f.extra["pixel_index"]] = True
        mask = mask.reshape(H, W)
        m = scene.material_index(name)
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
        if name in physical:
            v, lv = local_pairs(angles, mask)
            lobes[name], ctx["extra_figures"] = _lobe_view(physical[name], f, v, lv,
                                                           os.path.join(stage, f"{name.replace(os.sep, '_')}_files"))
            ctx["lobe_sentences"] = lobe_sentences(lobes[name])
        ctx.update(spp_context(spp_auto, f, ref.meta, os.path.join(stage, f"{name.replace(os.sep, '_')}_files")))
        crossovers[name] = ctx["spp_history"]["crossover"]
        page, md = write_material_report(stage, label, f, dep, ref.mean, ctx)
        entries.append(_index_entry(label, f, dep, page, md, ctx))
    for name, why in run.skipped.items():
        entries.append({"scene": label, "material": name, "model": f"not fitted: {why}", "k_d": "-", "k_s": "-",
                        "n": "-", "reduced_chi2": "-", "chi2_noise": "-", "flip": "-", "anomalies": "-"})
    write_index(stage, entries)
    write_mtl(os.path.join(stage, "materials.mtl"), fits)
    return departures, entries, splits, lobes, crossovers


def _validation_document(run: FitRun, key: str, config: ValidateConfig, corr: Correspondence, timings: dict,
                         departures: dict, splits: dict, entries: list[dict], files: list[str], made_by: dict,
                         fitted_xml_error: str | None) -> dict:
    doc = {"scene": run.scene.path, "run_key": key, "provenance": made_by, "integrator": run.integrator,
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


@dataclass(frozen=True)
class _Measured:
    """What validate measured before writing anything: the fits and what they came from."""
    run: FitRun
    corr: Correspondence
    caster: RayCaster
    centres: object  # the pixel-centre GBuffer
    spp_auto: dict | None


def _measure(scene: Scene, config: ValidateConfig, label: str, timings: dict,
             progress: Progress | None) -> _Measured:
    """Reference (fixed, or in doublings for --spp auto), the correspondence check and the fits."""
    auto = config.reference.spp == "auto"
    if not auto:
        t = time.perf_counter()
        log.info("reference (%s)", label)
        ref, integrator = reference_for(scene, config.reference, progress)
        timings["reference_s"] = time.perf_counter() - t
    t = time.perf_counter()
    log.info("correspondence check")
    caster = RayCaster(scene)
    centres = caster.primary(1)  # the pixel-centre G-buffer, shared by the correspondence check and the angles
    corr = check_correspondence(scene, caster=caster, variant=config.reference.variant, gbuffer=centres)
    timings["correspondence_s"] = time.perf_counter() - t
    t = time.perf_counter()
    spp_auto = None
    if auto:
        log.info("reference (%s) and fits, doubling spp until they settle", label)
        ref, integrator, run, spp_auto = auto_reference(scene, config, corr.mismatch, progress, centres)
        timings["reference_s"] = sum(st["reference_seconds"] for st in spp_auto["stages"])
        timings["raycast_and_fit_s"] = time.perf_counter() - t - timings["reference_s"]
    else:
        log.info("ray cast and fits")
        run = fit_scene(scene, ref, integrator, config, exclude=corr.mismatch, progress=progress, centres=centres)
        timings["raycast_and_fit_s"] = time.perf_counter() - t
    return _Measured(run=run, corr=corr, caster=caster, centres=centres, spp_auto=spp_auto)


def _write_folder(stage: str, out: str, scene_path: str, label: str, key: str, config: ValidateConfig,
                  m: _Measured, timings: dict, made_by: dict, progress: Progress | None, t_all: float):
    """Every report file into `stage`, fit.json last; returns (fit.json's document, departures)."""
    run = m.run
    t = time.perf_counter()
    fitted_ref = None
    if config.report.split and run.fits:
        log.info("the fitted Phong rendered by Mitsuba (exact split)")
        fitted_ref = _render_fitted(scene_path, run, config, stage, progress)
        timings["split_render_s"] = time.perf_counter() - t
    transport = None
    if config.report.transport_fit and run.fits:
        log.info("transport-aware fit (Mitsuba's path tracer in the loop)")
        t_tf = time.perf_counter()
        transport = _transport_fit(scene_path, run, config, progress)
        timings["transport_fit_s"] = time.perf_counter() - t_tf
    light_err = _lighting_error(run.scene, config, m.caster)
    if light_err:
        timings["lighting_error_s"] = light_err.pop("seconds")
    departures, entries, splits, lobes, crossovers = _write_reports(
        stage, label, run, m.caster, m.centres, m.corr, timings, fitted_ref, made_by, config.reference.variant,
        light_err, transport, m.spp_auto)
    fitted_xml_error = _export_fitted(run.scene, run.fits, stage, out)
    timings["analysis_and_report_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_all
    files = sorted(os.path.relpath(os.path.join(d, f), stage) for d, _, fs in os.walk(stage) for f in fs
                   if f != "fit.json" and not f.startswith(".phongval-"))
    doc = _validation_document(run, key, config, m.corr, timings, departures, splits, entries, files, made_by,
                               fitted_xml_error)
    for n, rec in lobes.items():
        doc["materials"][n]["lobe"] = rec
    for n, rec in crossovers.items():
        doc["materials"][n]["spp_crossover"] = rec
    if m.spp_auto is not None:
        doc["spp_auto"] = m.spp_auto
    if light_err:
        doc["lighting_error"] = light_err
    if transport is not None:
        doc["transport_fit"] = transport
    with atomic_path(os.path.join(stage, "fit.json")) as tmp:
        with open(tmp, "w") as fh:
            json.dump(doc, fh, indent=1, default=float)
    return doc, departures


def validate(scene_path: str, out: str | None = None, config: ValidateConfig = ValidateConfig(),
             progress: Progress | None = None, command: str | None = None) -> ValidationResult:
    """Validate one scene into folder `out` (default reports/<scene name>): reference, correspondence check, fits,
    departure analysis, reports and fit.json. When `out` already holds the results of the same inputs (run key)
    and config.report.force is False, they are reused as they are. The folder is published whole or not at all.
    command: what to record as the command that made the report (the CLI passes its argv)."""
    label = scene_label(scene_path)
    out = out or os.path.join("reports", label)
    key = run_key(scene_path, config)
    done = None if config.report.force else up_to_date(out, key)
    if done is not None:
        return ValidationResult(scene_path=scene_path, label=label, out=out, document=done, reused=True)
    t_all = time.perf_counter()
    scene = load(scene_path, config.scene)
    check_output(os.path.join(out, "fit.json"))
    timings = {}
    m = _measure(scene, config, label, timings, progress)
    log.info("analysis and reports")
    made_by = provenance(command or f"phongval.pipeline.validate({scene_path!r}, {out!r}, {config!r})")
    # every report file is written into a staging folder inside `out` and published only when all of them are
    # complete (fit.json last), so a failure or an interrupt leaves `out` as it was: no half-written report
    with _Staged(out) as stage:
        doc, departures = _write_folder(stage, out, scene_path, label, key, config, m, timings, made_by, progress,
                                        t_all)
        _publish(stage, out)
    return ValidationResult(scene_path=scene_path, label=label, out=out, document=doc, reused=False,
                            fits=m.run.fits, departures=departures, correspondence=m.corr)


def validate_many(scene_paths: list[str], out: str = "reports", config: ValidateConfig = ValidateConfig(),
                  progress: Progress | None = None, command: str | None = None
                  ) -> tuple[list[ValidationResult], str]:
    """Validate several scenes into out/<scene name>/ each, with a top-level index of every material; returns the
    results and the index's path."""
    results, entries = [], []
    for path in scene_paths:
        label = scene_label(path)
        r = validate(path, os.path.join(out, label), config, progress, command)
        results.append(r)
        for e in r.index_entries:
            entries.append({**e, **{k: f"{label}/{e[k]}" if e.get(k) else None for k in ("page", "md", "thumb")}})
    write_index(out, entries)
    return results, os.path.join(out, "index.html")
