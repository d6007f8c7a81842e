"""The phongval command line. It parses arguments and calls the library; bad input becomes one line on stderr and
exit status 2, never a traceback."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
import warnings

import numpy as np

from .envmap import DEFAULT_ENV_LIGHTS
from .reference import INTEGRATORS, default_integrator

__all__ = ["main", "load_params"]

DEFAULT_SCENE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "reference_scenes",
                             "plastic_and_clay_room.xml")


def _progress(label: str):
    """A progress callback printing `label: NN%` on stderr, only once the work has taken over 0.5 s."""
    start = time.perf_counter()
    state = {"shown": False}

    tty = sys.stderr.isatty()
    state["quarter"] = -1

    def cb(done, total):
        if time.perf_counter() - start < 0.5 and not state["shown"]:
            return
        frac = done / max(total, 1)
        if not tty:  # a log file: one line per quarter, not a stream of carriage returns
            q = int(frac * 4)
            if q == state["quarter"]:
                return
            state["quarter"] = q
        state["shown"] = True
        end = "\n" if (done >= total or not tty) else "\r"
        print(f"{label}: {100 * frac:5.1f}%  ({time.perf_counter() - start:.1f} s)", end=end, file=sys.stderr,
              flush=True)

    return cb


_FIT_JSON_MARKS = ("reference", "integrator", "supersample", "not_fitted")  # top-level keys only a fit.json has
_FIT_OPTIMUM_KEYS = ("k_a", "k_d", "k_s", "n")  # what every fit.json optimum holds (n is null when left out)


def load_params(path: str, scene) -> dict:
    """Phong parameters from JSON: {"materials": {NAME: {k_e, k_a, k_d, k_s, n}}} (or the inner mapping alone).
    Values missing for a material keep its BSDF-derived starting values; unknown material names are an error."""
    from .errors import InputError
    from .scene import PhongParams

    if not os.path.isfile(path):
        raise InputError(f"{path}: parameter file not found")
    try:
        with open(path) as f:
            data = json.load(f)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object of materials")
    mats = data.get("materials", data)
    if not isinstance(mats, dict):
        raise InputError(f"{path}: 'materials' must be an object mapping material names to parameters")
    names = {m.name: m for m in scene.materials}
    # a fit.json (written by `phongval fit` or `validate`) is recognised by its top-level keys; each of its
    # materials must then hold an optimum with every fitted key, or the file is not what it claims to be
    is_fit = mats is not data and any(k in data for k in _FIT_JSON_MARKS)
    out = {}
    for name, vals in mats.items():
        if name not in names:
            raise InputError(f"{path}: material {name!r} is not in the scene (it has {', '.join(names)})")
        if not isinstance(vals, dict):
            raise InputError(f"{path}: materials.{name} must be an object of k_e, k_a, k_d, k_s, n")
        if is_fit or "optimum" in vals:  # a fit.json: take each material's optimum
            opt = vals.get("optimum")
            if not isinstance(opt, dict):
                raise InputError(f"{path}: materials.{name}: missing key 'optimum'; expected a fit.json written by "
                                 f"phongval fit (or a parameter file of k_e, k_a, k_d, k_s, n)")
            lacking = [k for k in _FIT_OPTIMUM_KEYS if k not in opt]
            if lacking:
                raise InputError(f"{path}: materials.{name}.optimum: missing key {lacking[0]!r}; expected "
                                 f"{', '.join(_FIT_OPTIMUM_KEYS)}")
            vals = {k: v for k, v in opt.items() if k in _FIT_OPTIMUM_KEYS and v is not None}
        out[name] = PhongParams.from_dict(vals, where=f"{path}: materials.{name}", base=names[name].phong)
    return out


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as phongval's one line (argparse prints the usage and the error on two or more)."""

    def error(self, message):
        from .errors import InputError

        raise InputError(f"{message} (see {self.prog} --help)")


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


def _supersample(text: str):
    """--supersample: a positive k (k x k stratified samples per pixel) or `auto` (adaptive, to the reference
    noise)."""
    if text == "auto":
        return "auto"
    try:
        return _positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'auto', got {text!r}") from None


def _add_scene_options(p: argparse.ArgumentParser):
    p.add_argument("--resolution", type=_resolution, metavar="WxH", help="override the film size")
    p.add_argument("--area-samples", type=_positive_int, default=16, metavar="N",
                   help="point-light patches per area emitter (default 16)")
    p.add_argument("--spot-falloff", choices=("mitsuba", "seed"), default="mitsuba",
                   help="spot falloff model: Mitsuba's linear ramp (exact) or the seed's (D.L)^sd (default mitsuba)")
    p.add_argument("--env-lights", type=_positive_int, default=DEFAULT_ENV_LIGHTS, metavar="N",
                   help=f"directional lights standing for an envmap emitter (median cut; default {DEFAULT_ENV_LIGHTS})")


def cmd_render(args) -> int:
    from .imageio import check_output, write_image
    from .scene import load_scene
    from .shading import render

    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".exr", ".png"):
        from .errors import InputError
        raise InputError(f"--out {args.out}: expected a file ending in .exr (linear) or .png (sRGB)")
    if os.path.isdir(args.out):
        from .errors import InputError
        raise InputError(f"--out {args.out}: is a folder; expected an image file name")
    scene = load_scene(args.scene, area_light_samples=args.area_samples, spot_falloff=args.spot_falloff,
                       resolution=args.resolution, env_lights=args.env_lights)
    params = load_params(args.params, scene) if args.params else None
    check_output(args.out)  # before the long work; creates a missing output folder
    t0 = time.perf_counter()
    img = render(scene, args.mode, params=params, supersample=args.supersample, shadows=not args.no_shadows,
                 progress=_progress(f"render {os.path.basename(args.scene)}"))
    dt = time.perf_counter() - t0
    write_image(args.out, img, metadata={"phongval:scene": scene.path, "phongval:mode": args.mode,
                                         "phongval:supersample": args.supersample})
    cam = scene.camera
    print(f"{args.out}: {cam.width}x{cam.height} {args.mode}, k={args.supersample}, "
          f"{len(scene.lights)} lights, {dt:.2f} s")
    return 0


def _cache(args):
    from .reference import ReferenceCache

    return None if args.no_cache else ReferenceCache(args.cache_dir)


def _add_reference_options(p: argparse.ArgumentParser, spp: int = 64, batches: int = 8, scene_spp: bool = False):
    p.add_argument("--integrator", choices=INTEGRATORS, default=None,
                   help="Mitsuba integrator (default: the scene's own when it is path or direct, else path)")
    if scene_spp:
        p.add_argument("--spp", type=_positive_int, default=None, metavar="N",
                       help=f"samples per pixel (default: the scene's own sample_count, at least {spp})")
        p.set_defaults(min_spp=spp)
    else:
        p.add_argument("--spp", type=_positive_int, default=spp, metavar="N",
                       help=f"samples per pixel (default {spp})")
    p.add_argument("--batches", type=_positive_int, default=batches, metavar="B",
                   help=f"independent batches for the noise estimate (default {batches})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-depth", type=int, default=None, metavar="D", help="path tracer depth (default: the scene's)")
    p.add_argument("--variant", default=None, help="Mitsuba variant (default llvm_ad_rgb, else scalar_rgb)")
    p.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="reference cache (default $PHONGVAL_CACHE or ~/.cache/phongval)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the reference cache")


def cmd_reference(args) -> int:
    from .imageio import check_output
    from .reference import render_reference, save_reference
    from .scene import load_scene

    if not args.out.lower().endswith(".exr"):
        from .errors import InputError
        raise InputError(f"--out {args.out}: expected a file ending in .exr (mean and variance channels)")
    scene = load_scene(args.scene, area_light_samples=args.area_samples, spot_falloff=args.spot_falloff,
                       resolution=args.resolution, env_lights=args.env_lights)
    integrator = args.integrator or default_integrator(scene.integrator)
    check_output(args.out)
    ref = render_reference(scene, integrator, spp=args.spp, batches=args.batches, seed=args.seed,
                           max_depth=args.max_depth, variant=args.variant, cache=_cache(args),
                           progress=_progress(f"reference {os.path.basename(args.scene)}"))
    _report_resumed(ref)
    save_reference(args.out, ref)
    m = ref.meta
    how = "cache hit" if m.get("cache") == "hit" else f"rendered in {m['render_seconds']:.2f} s"
    print(f"{args.out}: {m['resolution'][0]}x{m['resolution'][1]} {integrator}, {m['spp']} spp in "
          f"{m['batches']} batches, {m['variant']}, {how}")
    for line in m.get("overrides", []):
        print(f"  override: {line}")
    bad = ref.nonfinite
    if bad.any():
        ys, xs = np.nonzero(bad)
        print(f"phongval: warning: {args.out}: {int(bad.sum())} pixels are NaN or Inf (first at x={xs[0]}, "
              f"y={ys[0]}); this reference will not be used for fitting", file=sys.stderr)
    return 0


def cmd_regress(args) -> int:
    from . import regress

    if args.update_golden:
        for p in regress.write_golden():
            print(f"wrote {p}")
        return 0
    failures = 0
    cache = _cache(args)
    print(f"(a) caster against Mitsuba direct references ({args.spp} spp, {args.batches} batches, k={args.supersample}):")
    for name in regress.PHONG_EXACT_SCENES:
        path = os.path.join(regress.SCENES_DIR, name)
        zt, info = regress.regress_scene(path, spp=args.spp, batches=args.batches, supersample=args.supersample,
                                         variant=args.variant, cache=cache, out_dir=args.out)
        from .reference import check_correspondence
        from .scene import load_scene

        corr = check_correspondence(load_scene(path), variant=args.variant)
        ok = info["ok"] and corr.passed
        failures += not ok
        print(f"  {'PASS' if ok else 'FAIL'} {name}: {100 * info['pass_fraction']:.2f}% of pixels within "
              f"|t| <= {info['threshold']:.1f} (t, {info['dof']} dof, Bonferroni, alpha {regress.ALPHA}), max |t| "
              f"{info['max_abs_t']:.1f}; correspondence: {corr.mask_mismatches} mask and {corr.shape_mismatches} "
              f"shape mismatches, position {corr.max_position_error:.1e} of the scene size")
        for p in info.get("written", []):
            print(f"    wrote {p}")
    print(f"(b) caster against its golden arrays (relative tolerance {regress.GOLDEN_RTOL:g}):")
    for name in regress.GOLDEN_SCENES:
        g = regress.golden_check(name)
        failures += not g["ok"]
        worst = max(g["max_rel_diff"].values())
        print(f"  {'PASS' if g['ok'] else 'FAIL'} {name}: largest relative difference {worst:.1e}")
    print(f"{failures} failed" if failures else "all passed")
    return 1 if failures else 0


def _reference_for(scene, args):
    """The reference a fit uses: --reference, else rendered (or taken from the cache)."""
    from .reference import load_reference, render_reference

    if getattr(args, "reference", None):
        ref = load_reference(args.reference, expect_shape=(scene.camera.height, scene.camera.width))
        ref.check_finite(args.reference)
        integrator = ref.meta.get("integrator") or args.integrator or "path"
        return ref, integrator
    integrator = args.integrator or default_integrator(scene.integrator)
    spp = args.spp if args.spp is not None else max(scene.sample_count, getattr(args, "min_spp", 1))
    ref = render_reference(scene, integrator, spp=spp, batches=args.batches, seed=args.seed,
                           max_depth=args.max_depth, variant=args.variant, cache=_cache(args),
                           progress=_progress(f"reference {os.path.basename(args.scene)}"))
    _report_resumed(ref)
    ref.check_finite(f"reference of {args.scene}")
    return ref, integrator


def _report_resumed(ref) -> None:
    """One stderr line when a render resumed from batches an interrupted run had cached."""
    n = ref.meta.get("batches_cached", 0) if ref.meta.get("cache") != "hit" else 0
    if n:
        print(f"phongval: reference: resumed, {n} of {ref.meta['batches']} batches taken from the cache",
              file=sys.stderr, flush=True)


def run_fits(scene, args, ref, integrator, exclude=None):
    """Fit every fittable material (or --material); returns (fits {name: FitResult}, skipped {name: reason}, the
    basis)."""
    from .errors import PhongvalError
    from .fitting import FitConfig, fit_material, material_data
    from .shading import compute_basis

    names = [args.material] if args.material else [m.name for m in scene.materials]
    if args.material:
        scene.material_index(args.material)  # a clear error for an unknown name
    t0 = time.perf_counter()
    adaptive = None
    if args.supersample == "auto":
        from .adaptive import adaptive_basis
        from .fitting import noise_variance

        sigma = np.sqrt(noise_variance(ref.mean, ref.variance))  # refine to the noise the fit sees
        basis, adaptive = adaptive_basis(scene, sigma, max_supersample=args.max_supersample)
    else:
        basis = compute_basis(scene, supersample=args.supersample)
    t_basis = time.perf_counter() - t0
    config = FitConfig(walkers=args.walkers, max_steps=args.steps, seed=args.seed, posterior=not args.no_posterior)
    fits, skipped = {}, {}
    for name in names:
        mat = scene.materials[scene.material_index(name)]
        if not mat.fittable:
            skipped[name] = mat.reason
            continue
        try:
            data = material_data(scene, basis, ref, name, integrator, exclude=exclude)
        except PhongvalError as exc:
            skipped[name] = str(exc)
            continue
        fits[name] = fit_material(data, config, progress=_progress(f"posterior {name}"))
        fits[name].timings["basis_s"] = t_basis
        if adaptive is not None:
            fits[name].extra["adaptive_supersampling"] = adaptive.to_dict()
        fits[name].extra["pixel_index"] = data.pixels
    return fits, skipped, basis


def _fmt(v, w=9):
    return "-".rjust(w) if v is None else f"{v:{w}.4g}"


def print_fit_table(fits: dict, skipped: dict):
    print(f"{'material':18s} {'model':7s} {'K_A (g)':>9s} {'K_D (g)':>9s} {'K_S (g)':>9s} {'n':>9s} "
          f"{'+-n 68%':>17s} {'red.chi2':>9s} {'sig_model':>9s} {'ESS':>6s}")
    for name, f in fits.items():
        o = f.optimum
        post = f.posterior
        n68 = post.get("n", {}).get("ci68") if post else None
        n68s = f"[{n68[0]:.4g}, {n68[1]:.4g}]" if n68 else "-"
        ess = f.diagnostics.get("ess")
        mark = (("" if f.diagnostics.get("converged", True) else "*") + ("!" if f.diagnostics.get("at_bound") else "")
                + ("?" if f.diagnostics.get("not_identifiable") else ""))
        print(f"{name[:18]:18s} {f.model:7s} {_fmt(o['k_a'][1])} {_fmt(o['k_d'][1])} {_fmt(o['k_s'][1])} "
              f"{_fmt(o['n'])} {n68s:>17s} {_fmt(f.chi2['reduced_chi2'])} {_fmt(o['sigma_model'])} "
              f"{(f'{ess:6.0f}' if ess else '     -')}{mark}")
    if any(not f.diagnostics.get("converged", True) for f in fits.values()):
        print("* posterior not converged: the step cap came before 50 autocorrelation times (see the report)")
    if any(f.diagnostics.get("at_bound") for f in fits.values()):
        print("! a parameter sits at the edge of its prior range (n in [0.1, 1e6]): a diagnosis, not a measurement")
    for name, f in fits.items():
        if f.diagnostics.get("not_identifiable"):
            print(f"? {name}: {f.diagnostics['not_identifiable']}")
    for name, why in skipped.items():
        print(f"{name[:18]:18s} not fitted: {why}")


def _fit_json(fit) -> dict:
    d = fit.to_dict()
    d.pop("pixel_index", None)
    return d


def _stage(label: str):
    print(f"phongval: {label}", file=sys.stderr, flush=True)


def cmd_validate(args) -> int:
    from .report import write_index

    scenes = args.scene or [DEFAULT_SCENE]
    if len(scenes) == 1:
        validate_scene(scenes[0], args.out or os.path.join("reports", _label(scenes[0])), args)
        return 0
    top = args.out or "reports"
    entries = []
    for path in scenes:
        label = _label(path)
        for e in validate_scene(path, os.path.join(top, label), args):
            entries.append({**e, "page": f"{label}/{e['page']}" if e.get("page") else None,
                            "md": f"{label}/{e['md']}" if e.get("md") else None})
    write_index(top, entries)
    print(f"index of {len(scenes)} scenes: {os.path.join(top, 'index.html')}")
    return 0


def _label(path: str) -> str:
    return os.path.splitext(os.path.basename(path))[0]


_RUN_SETTINGS = ("integrator", "spp", "batches", "seed", "max_depth", "variant", "resolution", "area_samples",
                 "env_lights", "spot_falloff", "supersample", "max_supersample", "walkers", "steps", "material", "no_posterior", "split")


def _run_key(path: str, args) -> str:
    """What a validate run's outputs depend on: the bytes of the scene and of every file it references, every
    setting, and phongval's own source."""
    import glob
    import hashlib

    from .scene import _referenced_files, file_digest

    if not os.path.isfile(path):
        from .errors import SceneError
        raise SceneError(f"{path}: scene file not found")
    h = hashlib.sha256(file_digest(_referenced_files(path)).encode())
    h.update(json.dumps({k: getattr(args, k, None) for k in _RUN_SETTINGS}, sort_keys=True, default=str).encode())
    h.update(file_digest(sorted(glob.glob(os.path.join(os.path.dirname(os.path.abspath(__file__)), "*.py")))).encode())
    return h.hexdigest()[:32]


def _up_to_date(out: str, key: str):
    """The stored fit.json of `out` when its run key matches and every report file it lists exists."""
    try:
        with open(os.path.join(out, "fit.json")) as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("run_key") != key:
        return None
    # a fit.json lacking any key the reuse needs (or listing no files) is not trusted: the work is redone
    files = doc.get("files")
    if (not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files)
            or not isinstance(doc.get("summary"), str) or not isinstance(doc.get("index_entries"), list)
            or not isinstance(doc.get("materials"), dict)):
        return None
    if not all(os.path.isfile(os.path.join(out, f)) for f in files):
        return None
    return doc


class _staged:
    """A staging folder `out/.phongval-stage-*` for a report; removed on exit, whatever happened. An OutputError
    raised while writing into it names the file's place in `out`, where it would have been published."""

    def __init__(self, out: str):
        self.out = out

    def __enter__(self) -> str:
        import tempfile

        from .errors import OutputError

        try:
            self.stage = tempfile.mkdtemp(prefix=".phongval-stage-", dir=self.out)
        except OSError as exc:
            raise OutputError.from_os(self.out, exc) from None
        return self.stage

    def __exit__(self, exc_type, exc, tb):
        import shutil

        from .errors import OutputError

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
    from .imageio import deferred_interrupt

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


def validate_scene(path: str, out: str, args) -> list[dict]:
    """Validate one scene into folder `out`; returns the index entries of its materials. When `out` already holds
    the results of the same inputs (run key) and --force is not given, they are reused as they are."""
    key = _run_key(path, args)
    done = None if getattr(args, "force", False) else _up_to_date(out, key)
    if done is not None:
        print(done["summary"], end="")
        print(f"up to date: {out} holds the results of these inputs (scene files, settings, phongval's source "
              f"unchanged); --force redoes the work")
        return done["index_entries"]
    from .analysis import flip_map, material_departure, pixel_angles, split_departure
    from .imageio import atomic_path, check_output
    from .raycast import RayCaster
    from .reference import check_correspondence
    from .report import write_index, write_material_report, write_mtl
    from .scene import PhongParams, load_scene

    t_all = time.perf_counter()
    scene = load_scene(path, area_light_samples=args.area_samples, spot_falloff=args.spot_falloff,
                       resolution=args.resolution, env_lights=getattr(args, "env_lights", DEFAULT_ENV_LIGHTS))
    label = _label(path)
    args = argparse.Namespace(**{**vars(args), "scene": path})
    check_output(os.path.join(out, "fit.json"))
    timings = {}
    t = time.perf_counter()
    _stage(f"reference ({label})")
    ref, integrator = _reference_for(scene, args)
    timings["reference_s"] = time.perf_counter() - t
    if args.split:
        other = "direct" if integrator == "path" else "path"
        ns = argparse.Namespace(**{**vars(args), "integrator": other, "reference": None})
        ref_other, _ = _reference_for(scene, ns)
        direct_ref, path_ref = (ref, ref_other) if integrator == "direct" else (ref_other, ref)
        timings["reference_s"] = time.perf_counter() - t
    t = time.perf_counter()
    _stage("correspondence check")
    caster = RayCaster(scene)
    centres = caster.primary(1)  # the pixel-centre G-buffer, shared by the correspondence check and the angles
    corr = check_correspondence(scene, caster=caster, variant=args.variant, gbuffer=centres)
    timings["correspondence_s"] = time.perf_counter() - t
    _stage("ray cast and fits")
    t = time.perf_counter()
    fits, skipped, basis = run_fits(scene, args, ref, integrator, exclude=corr.mismatch)
    timings["raycast_and_fit_s"] = time.perf_counter() - t
    t = time.perf_counter()
    _stage("analysis and reports")
    # every report file is written into a staging folder inside `out` and published only when all of them are
    # complete (fit.json last), so a failure or an interrupt leaves `out` as it was: no half-written report
    with _staged(out) as stage:
        params = [m.phong for m in scene.materials]
        for name, f in fits.items():
            o = f.optimum
            params[scene.material_index(name)] = PhongParams(k_e=scene.materials[scene.material_index(name)].phong.k_e,
                                                             k_a=o["k_a"], k_d=o["k_d"], k_s=o["k_s"],
                                                             shininess=o["n"] if o["n"] is not None else 1.0)
        kinds = {f.ambient_kind for f in fits.values()}
        amb = np.ones(3) if kinds == {"unit"} else None
        phong = basis.radiance(params, ambient=amb)
        phong_direct = basis.radiance([dataclasses.replace(p, k_a=np.zeros(3)) for p in params], ambient=amb)
        angles = pixel_angles(scene, caster, gbuffer=centres)
        H, W = basis.shape
        entries = []
        context = {"overrides": ref.meta.get("overrides", []), "correspondence": corr.to_dict()}
        departures = {}
        flip_error = flip_map(ref.mean, phong) if fits else None  # one FLIP map; each material averages its pixels
        for name, f in fits.items():
            mask = np.zeros(H * W, bool)
            mask[f.extra["pixel_index"]] = True
            mask = mask.reshape(H, W)
            dep = material_departure(scene, name, phong, ref, mask, angles, flip_error)
            departures[name] = dep
            ctx = dict(context, timings=timings)
            if args.split:
                ctx["split"] = split_departure(direct_ref.mean, path_ref.mean, phong_direct, phong - phong_direct, mask)
            page, md = write_material_report(stage, label, f, dep, ref.mean, ctx)
            o = f.optimum
            entries.append({"scene": label, "material": name, "model": f.model, "page": os.path.basename(page),
                            "md": os.path.basename(md), "k_d": f"{o['k_d'][1]:.4g}", "k_s": f"{o['k_s'][1]:.4g}",
                            "n": f"{o['n']:.4g}" if o["n"] is not None else "-",
                            "reduced_chi2": f"{f.chi2['reduced_chi2']:.4g}", "flip": f"{dep.metrics['flip']:.4g}"})
        for name, why in skipped.items():
            entries.append({"scene": label, "material": name, "model": f"not fitted: {why}", "k_d": "-", "k_s": "-",
                            "n": "-", "reduced_chi2": "-", "flip": "-"})
        write_index(stage, entries)
        write_mtl(os.path.join(stage, "materials.mtl"), fits)
        timings["analysis_and_report_s"] = time.perf_counter() - t
        timings["total_s"] = time.perf_counter() - t_all
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            print_fit_table(fits, skipped)
            for name, dep in departures.items():
                m = dep.metrics
                print(f"  {name}: RMSE {m['rmse']:.4g}, rel. MSE {m['rel_mse']:.3g}, SMAPE {m['smape']:.3g}, "
                      f"FLIP {m['flip']:.3g}, CIEDE2000 {m['ciede2000']:.3g}")
            mm = corr.mismatched_pixels
            print(f"correspondence: {corr.mask_mismatches} mask mismatches, position {corr.max_position_error:.1e} "
                  f"of the scene size, normals {corr.max_normal_error:.1e} ({'pass' if corr.passed else 'FAIL'}"
                  + (f": {mm} pixels disagree and are left out of the fit)" if mm else ")"))
            print(f"report: {os.path.join(out, 'index.html')} (timings: "
                  + ", ".join(f"{k} {v:.2f}" for k, v in timings.items()) + ")")
        files = sorted(os.path.relpath(os.path.join(d, f), stage) for d, _, fs in os.walk(stage) for f in fs
                       if f != "fit.json" and not f.startswith(".phongval-"))
        doc = {"scene": scene.path, "run_key": key, "integrator": integrator, "supersample": args.supersample,
               "reference": {k: v for k, v in ref.meta.items() if k != "scene"}, "correspondence": corr.to_dict(),
               "timings": timings, "materials": {n: {**_fit_json(f), "departure": departures[n].to_dict()}
                                                 for n, f in fits.items()}, "not_fitted": skipped,
               "summary": buf.getvalue(), "index_entries": entries, "files": files}
        with atomic_path(os.path.join(stage, "fit.json")) as tmp:
            with open(tmp, "w") as fh:
                json.dump(doc, fh, indent=1, default=float)
        _publish(stage, out)
    print(buf.getvalue(), end="")
    return entries


def cmd_study_time(args) -> int:
    from .imageio import atomic_path, check_output
    from .scene import load_scene
    from .study import plot_study, study_time

    scene = load_scene(args.scene, area_light_samples=args.area_samples, spot_falloff=args.spot_falloff,
                       resolution=args.resolution, env_lights=args.env_lights)
    out = args.out or os.path.join("reports", _label(args.scene), "study")
    check_output(os.path.join(out, "study.json"))
    integrator = args.integrator or default_integrator(scene.integrator)
    st = study_time(scene, integrator, converged_spp=args.converged_spp, variant=args.variant, cache=_cache(args),
                    progress=_progress(f"study {_label(args.scene)}"))
    with atomic_path(os.path.join(out, "study.json")) as tmp:
        with open(tmp, "w") as fh:
            json.dump(st, fh, indent=1, default=float)
    plot_study(st, os.path.join(out, "study.png"))
    lines = [f"# Error against run time: {_label(args.scene)} ({integrator})", "", "![study](study.png)", "",
             "| Mitsuba spp | seconds | MSE |", "|---|---|---|"]
    lines += [f"| {r['spp']} | {r['seconds']:.3f} | {r['mse']:.4g} |" for r in st["reference"]]
    lines += ["", f"Fitted slope of log MSE against log spp: {st['reference_fit']['slope']:.3f}", "",
              "| caster k | seconds | MSE |", "|---|---|---|"]
    lines += [f"| {r['supersample']} | {r['seconds']:.4f} | {r['mse']:.4g} |" for r in st["caster"]]
    c = st["crossover"]
    lines += ["", f"Equal-error crossover: Mitsuba needs {c['spp']:.0f} spp ({c['seconds']:.3f} s) to reach the Phong "
              f"fit's MSE {c['phong_mse']:.4g}, which the caster renders in {c['phong_seconds']:.4f} s (k = "
              f"{c['phong_supersample']}).", "", f"Fit budget, material {st['fit_material']}:", "",
              "| global evaluations | fit seconds | -log L gap |", "|---|---|---|"]
    lines += [f"| {r['global_evals']} | {r['seconds']:.3f} | {r['neg_loglike_gap']:.3g} |" for r in st["optimizer"]]
    lines += ["", "| posterior steps | seconds | ESS | 68% width |", "|---|---|---|---|"]
    lines += [f"| {r['steps']} | {r['seconds']:.2f} | {r['ess']:.0f} | {r['ci68_width']:.4g} |" for r in st["posterior"]]
    with atomic_path(os.path.join(out, "study.md")) as tmp:
        with open(tmp, "w") as fh:
            fh.write("\n".join(lines) + "\n")
    print("\n".join(lines[4:]))
    print(f"wrote {out}/study.json, study.png, study.md")
    return 0


def cmd_fit(args) -> int:
    from .imageio import atomic_path, check_output
    from .scene import load_scene

    if not args.out.lower().endswith(".json"):
        from .errors import InputError
        raise InputError(f"--out {args.out}: expected a file ending in .json")
    scene = load_scene(args.scene, area_light_samples=args.area_samples, spot_falloff=args.spot_falloff,
                       resolution=args.resolution, env_lights=args.env_lights)
    check_output(args.out)
    ref, integrator = _reference_for(scene, args)
    fits, skipped, _ = run_fits(scene, args, ref, integrator)
    doc = {"scene": scene.path, "integrator": integrator, "supersample": args.supersample,
           "reference": {k: v for k, v in ref.meta.items() if k != "scene"},
           "materials": {n: _fit_json(f) for n, f in fits.items()}, "not_fitted": skipped}
    with atomic_path(args.out) as tmp:
        with open(tmp, "w") as fh:
            json.dump(doc, fh, indent=1, default=float)
    print_fit_table(fits, skipped)
    print(f"wrote {args.out}")
    return 0


def cmd_batch(args) -> int:
    from .batch import run_batch

    res = run_batch(args.manifest, out=args.out, store=args.store, scheduler=args.scheduler, workers=args.workers,
                    serial=args.serial, force=args.force)
    print(res["summary"])
    print(f"index: {res['index']}\ntable: {res['csv']}, {res['parquet']}")
    return 0 if res["stats"]["failed"] == 0 else 1


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="phongval", description="How far is Phong from physically based light "
                                 "transport? Mitsuba 3 references against the seed's Phong model.")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a scene with phongval's Phong ray caster")
    r.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="Mitsuba 3 XML scene")
    r.add_argument("--mode", choices=("lit", "unlit", "wireframe"), default="lit")
    r.add_argument("--params", metavar="PARAMS.json", help="Phong parameters per material (see README)")
    r.add_argument("--supersample", type=_positive_int, default=1, metavar="K",
                   help="stratified K x K samples per pixel (default 1: the pixel centre)")
    r.add_argument("--no-shadows", action="store_true", help="do not cast shadow rays")
    r.add_argument("--out", required=True, metavar="OUT.exr|OUT.png")
    _add_scene_options(r)
    r.set_defaults(func=cmd_render)

    f = sub.add_parser("reference", help="render a Mitsuba reference (mean and noise), cached")
    f.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="Mitsuba 3 XML scene")
    f.add_argument("--out", required=True, metavar="REF.exr")
    _add_reference_options(f)
    _add_scene_options(f)
    f.set_defaults(func=cmd_reference)

    t = sub.add_parser("fit", help="fit Phong parameters per material to a Mitsuba reference, with uncertainty")
    t.add_argument("scene", nargs="?", default=DEFAULT_SCENE, help="Mitsuba 3 XML scene")
    t.add_argument("--reference", metavar="REF.exr", help="a reference from `phongval reference` (else rendered)")
    t.add_argument("--material", metavar="ID", help="fit only this material")
    t.add_argument("--walkers", type=_positive_int, default=32, metavar="W")
    t.add_argument("--steps", type=_positive_int, default=5000, metavar="S",
                   help="cap on posterior steps (default 5000); reaching it is reported as not converged")
    t.add_argument("--supersample", type=_supersample, default=4, metavar="K|auto",
                   help="caster samples per pixel side for the basis (default 4), or auto (see validate)")
    t.add_argument("--max-supersample", type=int, choices=(3, 9, 27, 81), default=27, metavar="K",
                   help="cap of --supersample auto (default 27)")
    t.add_argument("--no-posterior", action="store_true", help="optimum and model choice only")
    t.add_argument("--out", required=True, metavar="fit.json")
    _add_reference_options(t, spp=256, batches=16)
    _add_scene_options(t)
    t.set_defaults(func=cmd_fit)

    v = sub.add_parser("validate", help="reference, correspondence, fits, departure analysis and reports")
    v.add_argument("scene", nargs="*", help="Mitsuba 3 XML scenes (default: the bundled default scene)")
    v.add_argument("--out", default=None, metavar="DIR",
                   help="report folder (default reports/<scene name>; with several scenes reports/, one folder each)")
    v.add_argument("--split", action="store_true", help="render both integrators and split the departure")
    v.add_argument("--material", metavar="ID")
    v.add_argument("--walkers", type=_positive_int, default=32, metavar="W")
    v.add_argument("--steps", type=_positive_int, default=5000, metavar="S",
                   help="cap on posterior steps (default 5000); reaching it is reported as not converged")
    v.add_argument("--supersample", type=_supersample, default=4, metavar="K|auto",
                   help="k x k samples per pixel for the Phong basis (default 4), or auto: one sample where the "
                        "integrand is smooth, refined (3x3, 9x9, ...) until the estimated aliasing error is below "
                        "the reference's sigma")
    v.add_argument("--max-supersample", type=int, choices=(3, 9, 27, 81), default=27, metavar="K",
                   help="cap of --supersample auto (default 27)")
    v.add_argument("--no-posterior", action="store_true")
    v.add_argument("--force", action="store_true",
                   help="redo the work even when the report folder holds the results of the same inputs")
    _add_reference_options(v, spp=256, batches=16, scene_spp=True)
    _add_scene_options(v)
    v.set_defaults(func=cmd_validate, reference=None)

    st = sub.add_parser("study-time", help="error against run time: Mitsuba spp, caster k, crossover, fit budget")
    st.add_argument("scene", nargs="?", default=DEFAULT_SCENE)
    st.add_argument("--out", default=None, metavar="DIR", help="default reports/<scene>/study")
    st.add_argument("--converged-spp", type=_positive_int, default=4096, metavar="N")
    _add_reference_options(st)
    _add_scene_options(st)
    st.set_defaults(func=cmd_study_time)

    g = sub.add_parser("regress", help="regression check of the ray caster (Mitsuba Z-tests and golden arrays)")
    g.add_argument("--spp", type=_positive_int, default=256, metavar="N")
    g.add_argument("--batches", type=_positive_int, default=16, metavar="B")
    g.add_argument("--supersample", type=_positive_int, default=8, metavar="K")
    g.add_argument("--variant", default=None)
    g.add_argument("--out", default="regress-failures", metavar="DIR", help="where difference images go on failure")
    g.add_argument("--cache-dir", default=None, metavar="DIR")
    g.add_argument("--no-cache", action="store_true")
    g.add_argument("--update-golden", action="store_true", help="rewrite the golden arrays from the current caster")
    g.set_defaults(func=cmd_regress)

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
    b.set_defaults(func=cmd_batch)
    return ap


def main(argv: list[str] | None = None) -> int:
    from .errors import PhongvalError

    ap = build_parser()
    warnings.simplefilter("default")
    warnings.formatwarning = lambda msg, cat, *a, **k: f"phongval: warning: {msg}\n"
    try:
        args = ap.parse_args(argv)
        return args.func(args)
    except PhongvalError as exc:
        print(f"phongval: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file-system failure outside phongval's own checks: still one line, no traceback
        where = exc.filename or "phongval"
        text = exc.strerror or str(exc)
        print(f"phongval: error: {where}: {text[:1].lower() + text[1:]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("phongval: interrupted; no output was written (finished reference batches stay cached, so the next "
              "run resumes)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
