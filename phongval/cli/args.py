"""The command line's arguments: the parser of every subcommand (each option's default taken from the pipeline's
option dataclasses), and the typed options built from parsed arguments. cli.py runs the subcommands."""

from __future__ import annotations

import argparse
import re

from ..analysis.study import CONVERGED_SPP
from ..batch.survey import SurveyOptions
from ..caster.shading import RENDER_MODES
from ..data import DEFAULT_SCENE
from ..errors import InputError
from ..fitting.weights import WEIGHTS
from ..pipeline.options import (
    AUTO_START_SPP,
    QUICK_BATCHES,
    QUICK_SPP,
    CasterOptions,
    FitOptions,
    ReferenceOptions,
    ReportOptions,
    SceneOptions,
    ValidateConfig,
)
from ..reference.image import INTEGRATORS
from ..regress import REGRESS_BATCHES, REGRESS_SPP, REGRESS_SUPERSAMPLE
from ..scene.model import SPOT_FALLOFFS

__all__ = ["build_parser", "scene_options", "reference_options", "validate_config", "DEFAULT_SCENE"]



class _Parser(argparse.ArgumentParser):
    """argparse with its errors as phongval's one line (argparse prints the usage and the error on two or more)."""

    def error(self, message):
        raise InputError(f"{message} (see {self.prog} --help)")


# --fail-on: which culprits (phongval.analysis.culprit) fail a validation
FAIL_ON = {"departs": ("material", "transport", "both", "undetermined"),
           "material": ("material", "both", "undetermined"), "transport": ("transport", "both")}


def _resolution(text: str):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"expected positive WIDTHxHEIGHT, got {text!r}")
    return w, h


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _batches(text: str) -> int:
    v = _positive_int(text)
    if v < 2:
        raise argparse.ArgumentTypeError(f"expected at least 2 batches (the noise estimate needs them), got {v}")
    return v


def _int_or_auto(text: str):
    """A positive integer or `auto`: --spp of validate (auto: doublings until the fits settle) and --supersample
    (auto: adaptive, to the reference noise)."""
    if text == "auto":
        return "auto"
    try:
        return _positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'auto', got {text!r}") from None


def _define(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not re.fullmatch(r"\w+", name):
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE (a $NAME of the scene), got {text!r}")
    return name, value


def _add_scene_options(p: argparse.ArgumentParser):
    p.add_argument("-D", dest="define", type=_define, action="append", default=[], metavar="NAME=VALUE",
                   help="set the scene's $NAME, as Mitsuba's own -D (over its <default>; repeatable)")
    p.add_argument("--resolution", type=_resolution, metavar="WxH", help="override the film size")
    p.add_argument("--area-samples", type=_positive_int, default=SceneOptions.area_samples, metavar="N",
                   help=f"point-light patches per area emitter (default {SceneOptions.area_samples})")
    p.add_argument("--spot-falloff", choices=SPOT_FALLOFFS, default=SceneOptions.spot_falloff,
                   help="spot falloff model: Mitsuba's linear ramp (exact) or the seed's (D.L)^sd (default "
                        f"{SceneOptions.spot_falloff})")
    p.add_argument("--env-lights", type=_positive_int, default=SceneOptions.env_lights, metavar="N",
                   help=f"regions per envmap emitter (median cut; each lights a caster sample from one of its "
                        f"luminance-sampled directions; default {SceneOptions.env_lights})")


def _add_reference_options(p: argparse.ArgumentParser, spp: int = QUICK_SPP, batches: int = QUICK_BATCHES,
                           scene_spp: bool = False):
    p.add_argument("--integrator", choices=INTEGRATORS, default=None,
                   help="Mitsuba integrator (default: the scene's own when it is path or direct, else path)")
    if scene_spp:
        p.add_argument("--spp", type=_int_or_auto, default=ReferenceOptions.spp, metavar="N|auto",
                       help=f"samples per pixel, or auto (the default): from {AUTO_START_SPP} spp, double the "
                            f"batches until another doubling would not change any material's fit")
        p.add_argument("--max-spp", type=_positive_int, default=ReferenceOptions.max_spp, metavar="N",
                       help=f"cap of --spp auto (default {ReferenceOptions.max_spp})")
        p.set_defaults(min_spp=spp)
    else:
        p.add_argument("--spp", type=_positive_int, default=spp, metavar="N",
                       help=f"samples per pixel (default {spp})")
    p.add_argument("--batches", type=_batches, default=batches, metavar="B",
                   help=f"independent batches for the noise estimate (default {batches})")
    p.add_argument("--seed", type=int, default=ReferenceOptions.seed, help="seed of the reference and the posterior")
    p.add_argument("--max-depth", type=int, default=None, metavar="D", help="path tracer depth (default: the scene's)")
    p.add_argument("--variant", default=None, help="Mitsuba variant (default llvm_ad_rgb, else scalar_rgb)")
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="reference cache (default $PHONGVAL_CACHE or ~/.cache/phongval)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the reference cache")


def scene_options(args) -> SceneOptions:
    return SceneOptions(resolution=args.resolution, area_samples=args.area_samples, spot_falloff=args.spot_falloff,
                        env_lights=args.env_lights, parameters=tuple(sorted(dict(args.define).items())))


def reference_options(args) -> ReferenceOptions:
    extra = {"max_spp": args.max_spp} if getattr(args, "max_spp", None) is not None else {}
    return ReferenceOptions(integrator=args.integrator, spp=args.spp, min_spp=getattr(args, "min_spp", 1), **extra,
                            batches=args.batches, seed=args.seed, max_depth=args.max_depth, variant=args.variant,
                            cache_dir=args.cache_dir, use_cache=not args.no_cache,
                            path=getattr(args, "reference", None))


def validate_config(args) -> ValidateConfig:
    """The pipeline's options from `fit` or `validate` arguments."""
    return ValidateConfig(
        scene=scene_options(args), reference=reference_options(args),
        caster=CasterOptions(supersample=args.supersample, max_supersample=args.max_supersample),
        fit=FitOptions(walkers=args.walkers, steps=args.steps, posterior=not args.no_posterior,
                       material=args.material, weights=args.weights),
        report=ReportOptions(split=getattr(args, "split", False), force=getattr(args, "force", False),
                             transport_fit=getattr(args, "transport_fit", False),
                             transport_spp=getattr(args, "transport_spp", ReportOptions.transport_spp),
                             full=getattr(args, "full", False)))


def _add_fit_options(p: argparse.ArgumentParser) -> None:
    """Options of the fits and of the basis they use (fit and validate)."""
    p.add_argument("--material", metavar="ID", help="fit only this material")
    p.add_argument("--walkers", type=_positive_int, default=FitOptions.walkers, metavar="W")
    p.add_argument("--steps", type=_positive_int, default=FitOptions.steps, metavar="S",
                   help=f"cap on posterior steps (default {FitOptions.steps}); reaching it is reported as not converged")
    p.add_argument("--supersample", type=_int_or_auto, default=CasterOptions.supersample, metavar="K|auto",
                   help=f"k x k samples per pixel for the Phong basis (default {CasterOptions.supersample}), or "
                        "auto: one sample where the integrand is smooth, refined (3x3, 9x9, ...) until the estimated "
                        "aliasing error is below the reference's sigma")
    p.add_argument("--max-supersample", type=int, choices=(3, 9, 27, 81), default=CasterOptions.max_supersample,
                   metavar="K", help=f"cap of --supersample auto (default {CasterOptions.max_supersample})")
    p.add_argument("--no-posterior", action="store_true", help="optimum and model choice only")
    p.add_argument("--weights", choices=WEIGHTS, default=FitOptions.weights,
                   help=f"what the fit weights each pixel by (default {FitOptions.weights}: the variance at unlimited "
                        "samples, which does not move with spp; measured: each pixel's own measured variance; model: "
                        "the measured ones regressed on a first fit)")


def _add_render(sub) -> None:
    r = sub.add_parser("render", help="render a scene with phongval's Phong ray caster")
    r.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="Mitsuba 3 XML scene")
    r.add_argument("--mode", choices=RENDER_MODES, default="lit")
    r.add_argument("--params", metavar="PARAMS.json", help="Phong parameters per material (see README)")
    r.add_argument("--supersample", type=_positive_int, default=1, metavar="K",
                   help="stratified K x K samples per pixel (default 1: the pixel centre)")
    r.add_argument("--no-shadows", action="store_true", help="do not cast shadow rays")
    r.add_argument("--out", required=True, metavar="OUT.exr|OUT.png")
    _add_scene_options(r)


def _add_reference(sub) -> None:
    f = sub.add_parser("reference", help="render a Mitsuba reference (mean and noise), cached")
    f.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="Mitsuba 3 XML scene")
    f.add_argument("--out", required=True, metavar="REF.exr")
    _add_reference_options(f)
    _add_scene_options(f)


def _add_fit(sub) -> None:
    t = sub.add_parser("fit", help="fit Phong parameters per material to a Mitsuba reference, with uncertainty")
    t.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="Mitsuba 3 XML scene")
    t.add_argument("--reference", metavar="REF.exr", help="a reference from `phongval reference` (else rendered)")
    t.add_argument("--out", required=True, metavar="fit.json")
    _add_fit_options(t)
    _add_reference_options(t, spp=ReferenceOptions.min_spp, batches=ReferenceOptions.batches)
    _add_scene_options(t)


def _add_validate(sub) -> None:
    v = sub.add_parser("validate", help="reference, correspondence, fits, departure analysis and reports")
    v.add_argument("scene", nargs="*", help="Mitsuba 3 XML scenes (default: the bundled default scene)")
    v.add_argument("--out", default=None, metavar="DIR",
                   help="report folder (default reports/<scene name>; with several scenes reports/, one folder each)")
    v.add_argument("--split", action="store_true",
                   help="also render the fitted Phong in Mitsuba (same integrator, spp and seeds) and split each "
                        "material's departure exactly: the Phong lobe's error and the caster's transport error")
    v.add_argument("--transport-fit", action="store_true",
                   help="also fit each material's K_D, K_S and n with Mitsuba's path tracer in the loop (fixed-seed "
                        "renders of the phongval_phong plugin), beside the caster's fit; costly")
    v.add_argument("--transport-spp", type=_positive_int, default=ReportOptions.transport_spp, metavar="N",
                   help="samples per pixel of each render of --transport-fit (default %(default)s)")
    v.add_argument("--force", action="store_true",
                   help="redo the work even when the report folder holds the results of the same inputs")
    v.add_argument("--fail-on", choices=FAIL_ON, default=None,
                   help="exit with status 3 when a material departs: 'departs' for any culprit but none, 'material' "
                        "when the material departs (material, both or undetermined), 'transport' when the caster's "
                        "light transport does (transport or both); for validations in your own CI")
    v.add_argument("--fail-above", type=float, default=None, metavar="FRACTION",
                   help="exit with status 3 when a material's sigma_model / signal (the index's ranking) exceeds "
                        "FRACTION")
    v.add_argument("--full", action="store_true",
                   help="every analysis and figure for every material (by default a material Phong reproduces "
                        "within the noise gets the short page, without the model family, the BSDF-space view, the "
                        "residuals by angle, the corner plot and error against run time)")
    _add_fit_options(v)
    _add_reference_options(v, spp=ReferenceOptions.min_spp, batches=ReferenceOptions.batches, scene_spp=True)
    _add_scene_options(v)
    v.set_defaults(reference=None)


def _add_study(sub) -> None:
    st = sub.add_parser("study-time", help="error against run time: Mitsuba spp, caster k, crossover, fit budget")
    st.add_argument("scene", nargs="?", default=DEFAULT_SCENE)
    st.add_argument("--out", default=None, metavar="DIR", help="default reports/<scene>/study")
    st.add_argument("--converged-spp", type=_positive_int, default=CONVERGED_SPP, metavar="N")
    _add_reference_options(st)
    _add_scene_options(st)


def _add_regress(sub) -> None:
    g = sub.add_parser("regress", help="regression check of the ray caster (Mitsuba Z-tests and golden arrays)")
    g.add_argument("--spp", type=_positive_int, default=REGRESS_SPP, metavar="N")
    g.add_argument("--batches", type=_batches, default=REGRESS_BATCHES, metavar="B")
    g.add_argument("--supersample", type=_positive_int, default=REGRESS_SUPERSAMPLE, metavar="K")
    g.add_argument("--variant", default=None)
    g.add_argument("--out", default="regress-failures", metavar="DIR", help="where difference images go on failure")
    g.add_argument("--cache-dir", default=None, metavar="DIR")
    g.add_argument("--no-cache", action="store_true")
    g.add_argument("--update-golden", action="store_true", help="rewrite the golden arrays from the current caster")


def _add_batch(sub) -> None:
    b = sub.add_parser("batch", help="validate many (scene, variant, integrator, spp) jobs of a manifest, on Dask")
    b.add_argument("manifest", metavar="MANIFEST.toml", help="scenes, sweeps and settings (see README)")
    b.add_argument("--out", default=None, metavar="DIR", help="batch folder (default reports/batch/<manifest name>)")
    b.add_argument("--store", default=None, metavar="DIR",
                   help="reference store shared by the workers (default $PHONGVAL_CACHE or ~/.cache/phongval); "
                        "a shared filesystem path on a real cluster")
    where = b.add_mutually_exclusive_group()
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on an existing Dask cluster (e.g. tcp://host:8786)")
    where.add_argument("--workers", type=_positive_int, default=2, metavar="N",
                       help="worker processes of the embedded LocalCluster (default 2)")
    where.add_argument("--serial", action="store_true", help="run the same tasks in this process, one by one")
    b.add_argument("--force", action="store_true", help="redo every job, even those done by an earlier run")


def _add_survey(sub) -> None:
    s = sub.add_parser("survey", help="validate every Mitsuba scene under a folder, each in its own process, and "
                                      "say which validate, which are refused and why, and which crash")
    s.add_argument("folder", metavar="FOLDER", help="searched recursively for scenes (an *.xml no other file "
                                                    "<include>s, rooted at <scene>, reaching a <sensor>)")
    s.add_argument("--resolution", type=_resolution, default=SurveyOptions.resolution, metavar="WxH",
                   help="film size of each validation (default {}x{})".format(*SurveyOptions.resolution))
    s.add_argument("--spp", type=_positive_int, default=SurveyOptions.spp, metavar="N",
                   help="samples per pixel of each reference (default %(default)s)")
    s.add_argument("--timeout", type=float, default=SurveyOptions.timeout, metavar="S",
                   help="seconds before a scene is stopped and counted as a timeout (default %(default)s)")
    s.add_argument("--variant", default=None, help="Mitsuba variant of each validation")
    s.add_argument("--jobs", type=_positive_int, default=SurveyOptions.jobs, metavar="N",
                   help="scenes validated at once (default %(default)s)")
    s.add_argument("--out", default=None, metavar="DIR", help="keep the reports here (default: removed afterwards)")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="phongval", description="How far is Phong from physically based light "
                                 "transport? Mitsuba 3 references against the seed's Phong model.")
    sub = ap.add_subparsers(dest="command", required=True)
    for add in (_add_render, _add_reference, _add_fit, _add_validate, _add_study, _add_regress, _add_batch, _add_survey):
        add(sub)
    return ap
