"""The options of a validation, frozen and typed, each with its default defined once, here."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

from ..caster.adaptive import LEVELS as AUTO_LEVELS
from ..errors import InputError
from ..fitting.config import FitConfig
from ..fitting.weights import WEIGHTS
from ..reference.cache import ReferenceCache
from ..reference.image import INTEGRATORS
from ..scene.envmap import DEFAULT_ENV_LIGHTS
from ..scene.model import SPOT_FALLOFFS, Scene

# The defaults of the reference's samples, each defined once: the command line, the batch manifest and the library
# all take these (and each dataclass field's default below is the default of its option).
FIT_SPP = 256  # `phongval fit`'s fixed reference; the floor of a scene's own sample_count (ReferenceOptions.min_spp)
QUICK_SPP, QUICK_BATCHES = 64, 8  # `phongval reference` and `study-time`: a quick reference
AUTO_START_SPP = 64  # --spp auto's first reference


Progress = Callable[[str], Callable[[int, int], None] | None]

"""A factory of progress callbacks: progress(label) -> callback(done, total), or None for no progress."""


# ------------------------------------------------------------------------------------------------------ options
def bad_option(options, name: str, expected: str, got) -> None:
    raise InputError(f"{type(options).__name__}.{name}: expected {expected}, got {got!r}")


def positive_option(options, name: str, expected: str = "a positive integer") -> None:
    v = getattr(options, name)
    if not isinstance(v, int) or isinstance(v, bool) or v < 1:
        bad_option(options, name, expected, v)


@dataclass(frozen=True)
class SceneOptions:
    """How a scene is read. resolution : (width, height) overriding the film, or None; area_samples : point-light
    patches per area emitter; spot_falloff : 'mitsuba' (its linear ramp, exact) or 'seed' ((D.L)^sd)."""
    resolution: tuple[int, int] | None = None
    area_samples: int = 16
    spot_falloff: str = "mitsuba"
    env_lights: int = DEFAULT_ENV_LIGHTS  # regions per envmap emitter (median cut, sampled: phongval.scene.envmap)
    parameters: tuple[tuple[str, str], ...] = ()  # the scene's $name values (-D NAME=VALUE), sorted pairs

    def __post_init__(self):
        if self.resolution is not None and (len(self.resolution) != 2 or min(self.resolution) < 1):
            bad_option(self, "resolution", "(width, height), both >= 1", self.resolution)
        positive_option(self, "area_samples")
        positive_option(self, "env_lights")
        if self.spot_falloff not in SPOT_FALLOFFS:
            bad_option(self, "spot_falloff", f"one of {', '.join(SPOT_FALLOFFS)}", self.spot_falloff)


@dataclass(frozen=True)
class ReferenceOptions:
    """The Mitsuba reference. integrator None: the scene's own when it is path or direct, else path. spp None: the
    scene's own sample_count, at least min_spp. path: an existing reference EXR to use instead of rendering.
    cache_dir None: $PHONGVAL_CACHE or ~/.cache/phongval; use_cache False: neither read nor write it."""
    integrator: str | None = None
    spp: int | str | None = "auto"
    min_spp: int = FIT_SPP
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
            bad_option(self, "integrator", f"one of {', '.join(INTEGRATORS)} or None", self.integrator)
        if self.spp is not None and self.spp != "auto":
            positive_option(self, "spp", "a positive integer, 'auto' or None")
        if self.max_depth is not None:
            positive_option(self, "max_depth")
        positive_option(self, "min_spp")
        if not isinstance(self.max_spp, int) or self.max_spp < AUTO_START_SPP:
            bad_option(self, "max_spp", f"an integer >= {AUTO_START_SPP} (where --spp auto starts)", self.max_spp)
        if not isinstance(self.batches, int) or self.batches < 2:
            bad_option(self, "batches", "an integer >= 2 (the noise estimate needs two batches)", self.batches)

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
            positive_option(self, "supersample", "a positive integer or 'auto'")
        if self.max_supersample not in AUTO_LEVELS:
            bad_option(self, "max_supersample", f"one of {', '.join(map(str, AUTO_LEVELS))}", self.max_supersample)


@dataclass(frozen=True)
class FitOptions:
    """The fits. material None: every fittable material; posterior False: optimum and model choice only. The
    posterior's seed is the reference's (ReferenceOptions.seed), so one --seed fixes the whole run."""
    walkers: int = 32
    steps: int = 10000
    posterior: bool = True
    material: str | None = None
    weights: str = "unlimited"  # the likelihood's pixel variances (phongval.fitting.weights.WEIGHTS)

    def __post_init__(self):
        positive_option(self, "walkers")
        positive_option(self, "steps")
        if self.weights not in WEIGHTS:
            bad_option(self, "weights", f"one of {', '.join(WEIGHTS)}", self.weights)

    def config(self, seed: int) -> FitConfig:
        return FitConfig(walkers=self.walkers, max_steps=self.steps, seed=seed, posterior=self.posterior,
                         weights=self.weights)


@dataclass(frozen=True)
class ReportOptions:
    """split : also render the fitted Phong in Mitsuba (the phongval_phong plugin) and split each material's
    departure exactly into the Phong lobe's error and the caster's transport error; transport_fit : also fit each
    material's K_D, K_S and n with Mitsuba's path tracer in the loop (phongval.fitting.transport; costly), at
    transport_spp samples per pixel per render; force : redo a folder that holds the results of the same inputs;
    full : every analysis and figure for every material, where by default a material Phong reproduces within the
    noise gets the short page (phongval.pipeline.needs)."""
    split: bool = False
    force: bool = False
    transport_fit: bool = False
    transport_spp: int = 16
    full: bool = False

    def __post_init__(self):
        positive_option(self, "transport_spp")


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
