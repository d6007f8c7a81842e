"""The phongval command line. It parses arguments, calls the library (phongval.pipeline for validate and fit) and
prints what it returns; bad input becomes one line on stderr and exit status 2, never a traceback."""

from __future__ import annotations

import contextlib
import gc
import json
import logging
import math
import os
import shlex
import sys
import time
import warnings

import numpy as np
from tqdm import tqdm

from .. import regress
from ..analysis.study import study_markdown, study_time
from ..batch.drivers import run_batch
from ..batch.survey import CATEGORIES, SurveyOptions, survey
from ..caster.render import render
from ..errors import InputError, PhongvalError
from ..fitting.params import FittedPhong
from ..imageio import atomic_path, check_output, write_image
from ..pipeline.fit_json import check_schema, move_samples, samples_file_for, write_samples
from ..pipeline.options import ReferenceOptions
from ..pipeline.results import ValidationResult
from ..pipeline.stages import fit_document, load, reference_for, scene_label
from ..pipeline.validate import fit, validate, validate_many
from ..plots.study import plot_study
from ..reference.cache import save_reference
from ..reference.correspondence import check_correspondence
from ..reference.image import default_integrator
from ..scene.model import PhongParams
from ..scene.reader import load_scene
from .args import DEFAULT_SCENE, FAIL_ON, build_parser, reference_options, scene_options, validate_config

__all__ = ["main", "build_parser", "load_params", "validate_config", "fit_table", "validation_summary"]

log = logging.getLogger("phongval")



class _Progress:
    """A tqdm bar on stderr for one long piece of work, shown once it has taken 0.5 s and only at a terminal (a
    log file gets the stage lines, not a stream of carriage returns). Called as callback(done, total)."""

    def __init__(self, label: str):
        self.label = label
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            self.bar = tqdm(total=max(total, 1), desc=self.label, delay=0.5, disable=None, file=sys.stderr,
                            leave=False, dynamic_ncols=True)
        self.bar.n = done
        self.bar.refresh()
        if done >= total:
            self.bar.close()


def _progress(label: str) -> _Progress:
    return _Progress(label)


_FIT_JSON_MARKS = ("reference", "integrator", "supersample", "not_fitted")  # top-level keys only a fit.json has


def load_params(path: str, scene) -> dict:
    """Phong parameters from JSON: {"materials": {NAME: {k_e, k_a, k_d, k_s, n}}} (or the inner mapping alone).
    Values missing for a material keep its BSDF-derived starting values; unknown material names are an error."""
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
    if is_fit:
        check_schema(data, path)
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
            fitted = FittedPhong.from_dict(opt, vals.get("model"), where=f"{path}: materials.{name}.optimum")
            out[name] = fitted.to_phong_params(k_e=names[name].phong.k_e)
            continue
        out[name] = PhongParams.from_dict(vals, where=f"{path}: materials.{name}", base=names[name].phong)
    return out


def cmd_render(args) -> int:
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".exr", ".png"):
        raise InputError(f"--out {args.out}: expected a file ending in .exr (linear) or .png (sRGB)")
    if os.path.isdir(args.out):
        raise InputError(f"--out {args.out}: is a folder; expected an image file name")
    scene = load(args.scene, scene_options(args))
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


def cmd_reference(args) -> int:
    if not args.out.lower().endswith(".exr"):
        raise InputError(f"--out {args.out}: expected a file ending in .exr (mean and variance channels)")
    scene = load(args.scene, scene_options(args))
    opts = reference_options(args)
    check_output(args.out)
    ref, integrator = reference_for(scene, opts, progress=_progress, check_finite=False)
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
        log.warning("%s: %d pixels are NaN or Inf (first at x=%d, y=%d); this reference will not be used for "
                    "fitting", args.out, int(bad.sum()), xs[0], ys[0])
    return 0


def cmd_regress(args) -> int:
    if args.update_golden:
        for p in regress.write_golden():
            print(f"wrote {p}")
        return 0
    failures = 0
    cache = ReferenceOptions(cache_dir=args.cache_dir, use_cache=not args.no_cache).cache()
    print(f"(a) caster against Mitsuba direct references ({args.spp} spp, {args.batches} batches, k={args.supersample}):")
    for name in regress.PHONG_EXACT_SCENES:
        path = os.path.join(regress.SCENES_DIR, name)
        zt, info = regress.regress_scene(path, spp=args.spp, batches=args.batches, supersample=args.supersample,
                                         variant=args.variant, cache=cache, out_dir=args.out)
        corr = check_correspondence(load_scene(path), variant=args.variant)
        ok = info["ok"] and corr.passed
        failures += not ok
        print(f"  {'PASS' if ok else 'FAIL'} {name}: {info['failed_pixels']} of {info['pixels']} pixels outside "
              f"|t| <= {info['threshold']:.1f} (t, {info['dof']} dof, Bonferroni, alpha {regress.ALPHA}; every pixel "
              f"must pass), max |t| {info['max_abs_t']:.1f}; correspondence: {corr.mask_mismatches} mask and "
              f"{corr.shape_mismatches} "
              f"shape mismatches, position {corr.max_position_error:.1e} of the scene size, normals "
              f"{corr.max_normal_error:.1e} (1 - n.n'), {corr.normal_flips} flipped on two-sided materials")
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


def _fmt(v, w=9):
    return "-".rjust(w) if v is None else f"{v:{w}.4g}"


def fit_table(materials: dict, not_fitted: dict) -> list[str]:
    """The fit table's lines, from fit.json's `materials` (name -> entry) and `not_fitted` (name -> reason)."""
    lines = [f"{'material':18s} {'model':7s} {'K_A (g)':>9s} {'K_D (g)':>9s} {'K_S (g)':>9s} {'n':>9s} "
             f"{'+-n 68%':>17s} {'red.chi2':>9s} {'sig_model':>9s} {'ESS':>6s}"]
    for name, f in materials.items():
        o, post, diag = f["optimum"], f["posterior"], f["diagnostics"]
        n68 = post.get("n", {}).get("ci68") if post else None
        n68s = f"[{n68[0]:.4g}, {n68[1]:.4g}]" if n68 else "-"
        ess = diag.get("ess")
        mark = (("" if diag.get("converged", True) else "*") + ("!" if diag.get("at_bound") else "")
                + ("?" if diag.get("not_identifiable") else ""))
        lines.append(f"{name[:18]:18s} {f['model']:7s} {_fmt(o['k_a'][1])} {_fmt(o['k_d'][1])} {_fmt(o['k_s'][1])} "
                     f"{_fmt(o['n'])} {n68s:>17s} {_fmt(f['chi2']['reduced_chi2'])} {_fmt(o['sigma_model'])} "
                     f"{(f'{ess:6.0f}' if ess else '     -')}{mark}")
    diags = [f["diagnostics"] for f in materials.values()]
    if any(not d.get("converged", True) for d in diags):
        lines.append("* posterior not converged: the step cap came before 50 autocorrelation times (see the report)")
    if any(d.get("at_bound") for d in diags):
        lines.append("! a parameter sits at the edge of its prior range (n in [0.1, 1e6]): a diagnosis, not a "
                     "measurement")
    for name, f in materials.items():
        if f["diagnostics"].get("not_identifiable"):
            lines.append(f"? {name}: {f['diagnostics']['not_identifiable']}")
    for name, why in not_fitted.items():
        lines.append(f"{name[:18]:18s} not fitted: {why}")
    return lines


def validation_summary(result: ValidationResult) -> list[str]:
    """What validate prints for one scene, formatted from its fit.json."""
    doc = result.document
    lines = fit_table(doc["materials"], doc["not_fitted"])
    for name, f in doc["materials"].items():
        m = f["departure"]["metrics"]
        lines.append(f"  {name}: RMSE {m['rmse']:.4g}, rel. MSE {m['rel_mse']:.3g}, SMAPE {m['smape']:.3g}, "
                     f"FLIP {m['flip']:.3g}, CIEDE2000 {m['ciede2000']:.3g}")
    auto = doc.get("spp_auto")
    if auto:
        steps = ", ".join(f"{st['spp']}" for st in auto["stages"])
        lines.append(f"spp auto: {auto['spp']} spp ({steps}); stopped: {auto['rule']}")
    c = doc["correspondence"]
    lines.append(f"correspondence: {c['mask_mismatches']} mask mismatches, position {c['max_position_error']:.1e} "
                 f"of the scene size, normals {c['max_normal_error']:.1e}"
                 + (f", {c['normal_flips']} flipped normals on two-sided materials" if c.get("normal_flips") else "")
                 + f" ({'pass' if c['passed'] else 'FAIL'}" + _left_out_words(c) + ")"
                 + (f"; {c['perturbed_normals']} pixels of bump- or normal-mapped materials, whose normals Mitsuba "
                    f"perturbs, not compared" if c.get("perturbed_normals") else ""))
    t = doc["timings"]
    lines.append(f"report: {os.path.join(result.out, 'index.html')} (timings: "
                 + ", ".join(f"{k} {v:.2f}" for k, v in t.items() if isinstance(v, (int, float))) + ")")
    if t.get("stages"):
        lines.append("phongval's own work, s: " + ", ".join(f"{k} {v:.2f}" for k, v in t["stages"].items()))
    if result.reused:
        lines.append(f"up to date: {result.out} holds the results of these inputs (scene files, settings, "
                     f"phongval's source unchanged); --force redoes the work")
    return lines


def cmd_validate(args) -> int:
    if args.fail_above is not None and not (math.isfinite(args.fail_above) and args.fail_above >= 0):
        raise InputError(f"--fail-above {args.fail_above}: expected a fraction >= 0 (sigma_model / signal)")
    config = validate_config(args)
    scenes = args.scene or [DEFAULT_SCENE]
    if len(scenes) == 1:
        results = [validate(scenes[0], args.out, config, progress=_progress, command=args.command_line)]
        index = None
    else:
        results, index = validate_many(scenes, args.out or "reports", config, progress=_progress,
                                                command=args.command_line)
    for r in results:
        print("\n".join(validation_summary(r)))
    if index:
        print(f"index of {len(scenes)} scenes: {index}")
    failed = [r.label for r in results if not r.correspondence_passed]
    if failed:
        log.error("correspondence check failed for %s: Mitsuba and the caster disagree on the scene (see the "
                  "report's correspondence section)", ", ".join(failed))
        return 1
    bad = []
    for r in results:
        if args.fail_on:
            bad += [f"{r.label}/{n} ({c})" for n, c in r.culprits().items() if c in FAIL_ON[args.fail_on]]
        if args.fail_above is not None:
            bad += [f"{r.label}/{n} (sigma_model / signal {v:.3g} > {args.fail_above:g})"
                    for n, v in r.departures_above(args.fail_above).items()]
    if bad:
        log.error("Phong departs (%s): %s", " and ".join(x for x in (
            args.fail_on and f"--fail-on {args.fail_on}",
            args.fail_above is not None and f"--fail-above {args.fail_above:g}") if x), "; ".join(sorted(set(bad))))
        return 3
    return 0


def cmd_study_time(args) -> int:
    scene = load(args.scene, scene_options(args))
    out = args.out or os.path.join("reports", scene_label(args.scene), "study")
    check_output(os.path.join(out, "study.json"))
    opts = reference_options(args)
    integrator = opts.integrator or default_integrator(scene.integrator)
    st = study_time(scene, integrator, converged_spp=args.converged_spp, variant=opts.variant, cache=opts.cache(),
                    progress=_progress(f"study {scene_label(args.scene)}"))
    with atomic_path(os.path.join(out, "study.json")) as tmp:
        with open(tmp, "w") as fh:
            json.dump(st, fh, indent=1, default=float)
    plot_study(st, os.path.join(out, "study.png"))
    lines = study_markdown(st, scene_label(args.scene))
    with atomic_path(os.path.join(out, "study.md")) as tmp:
        with open(tmp, "w") as fh:
            fh.write("\n".join(lines) + "\n")
    print("\n".join(lines[4:]))
    print(f"wrote {out}/study.json, study.png, study.md")
    return 0


def cmd_fit(args) -> int:
    if not args.out.lower().endswith(".json"):
        raise InputError(f"--out {args.out}: expected a file ending in .json")
    config = validate_config(args)
    check_output(args.out)
    run = fit(args.scene, config, progress=_progress)
    doc = fit_document(run, config)
    samples_path = samples_file_for(args.out)
    samples = move_samples(doc["materials"], samples_path)
    if samples:
        write_samples(samples_path, samples)
    with atomic_path(args.out) as tmp:
        with open(tmp, "w") as fh:
            json.dump(doc, fh, indent=1, default=float)
    print("\n".join(fit_table(doc["materials"], doc["not_fitted"])))
    print(f"wrote {args.out}" + (f" and {samples_path}" if samples else ""))
    return 0


def cmd_batch(args) -> int:
    res = run_batch(args.manifest, out=args.out, store=args.store, scheduler=args.scheduler, workers=args.workers,
                    serial=args.serial, force=args.force)
    print(res["summary"])
    print(f"index: {res['index']}\ntable: {res['csv']}, {res['parquet']}")
    return 0 if res["stats"]["failed"] == 0 else 1


def cmd_survey(args) -> int:
    if not os.path.isdir(args.folder):
        raise InputError(f"{args.folder}: not a folder; expected a folder of Mitsuba 3 scenes")
    options = SurveyOptions(resolution=args.resolution, spp=args.spp, timeout=args.timeout, variant=args.variant,
                            jobs=args.jobs, out=args.out)
    bar = tqdm(desc="scenes", unit="scene", file=sys.stderr, disable=not sys.stderr.isatty())

    def report(o):
        bar.update(1)
        tqdm.write(f"{o.category:14s} {os.path.relpath(o.scene, args.folder)}" + (f": {o.detail}" if o.detail else ""))

    result = survey(args.folder, options, report)
    bar.close()
    for path, why in result.skipped.items():
        print(f"skipped        {os.path.relpath(path, args.folder)}: {why}")
    counts = result.counts()
    print(f"totals: {len(result.outcomes)} scenes, " + ", ".join(f"{counts[c]} {c}" for c in CATEGORIES)
          + f"; {len(result.skipped)} files skipped")
    return 1 if counts["crash"] else 0


# subcommand -> the name of its function, looked up when it runs (so a test or a caller may replace one)
_RUN = {"render": "cmd_render", "reference": "cmd_reference", "fit": "cmd_fit", "validate": "cmd_validate",
        "study-time": "cmd_study_time", "regress": "cmd_regress", "batch": "cmd_batch", "survey": "cmd_survey"}


class _LogFormat(logging.Formatter):
    """phongval's stderr lines: `phongval: text` for stages, `phongval: warning: text` and `phongval: error: text`."""

    def format(self, record: logging.LogRecord) -> str:
        level = "" if record.levelno < logging.WARNING else f"{record.levelname.lower()}: "
        msg = record.getMessage()
        if record.name == "py.warnings":  # a warnings.warn routed here by logging.captureWarnings
            msg = msg.split(": ", 1)[-1].split("\n", 1)[0]
        return f"phongval: {level}{msg}"


def _configure_logging() -> logging.Handler:
    """One stderr handler for the `phongval` logger and for Python warnings, for the length of one main()."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LogFormat())
    for name in ("phongval", "py.warnings"):
        lg = logging.getLogger(name)
        lg.addHandler(handler)
        lg.setLevel(logging.INFO)
        lg.propagate = False
    logging.captureWarnings(True)
    return handler


def _restore_logging(handler: logging.Handler) -> None:
    logging.captureWarnings(False)
    for name in ("phongval", "py.warnings"):
        logging.getLogger(name).removeHandler(handler)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    handler = _configure_logging()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")  # each distinct warning once per place, as Python shows them
            args = ap.parse_args(argv)
            args.command_line = "phongval " + shlex.join(argv)  # recorded in reports as what made them
            return globals()[_RUN[args.command]](args)
    except PhongvalError as exc:
        log.error("%s", exc)
        return 2
    except OSError as exc:  # a file-system failure outside phongval's own checks: still one line, no traceback
        where = exc.filename or "phongval"
        text = exc.strerror or str(exc)
        log.error("%s: %s", where, text[:1].lower() + text[1:])
        return 2
    except KeyboardInterrupt:
        print("phongval: interrupted; no output was written (finished reference batches stay cached, so the next run "
              "resumes)", file=sys.stderr)
        return 130
    finally:
        handler.flush()
        _restore_logging(handler)


def _left_out_words(c: dict) -> str:
    """The correspondence line's account of the pixels left out: edge ties, and the share that disagrees against
    the share that still passes."""
    mm, ties = c.get("mismatched_pixels", 0), c.get("edge_ties", 0)
    if not mm:
        return ""
    parts = [f"{ties} on edges two shapes share"] if ties else []
    if mm - ties:
        parts.append(f"{mm - ties} where the renderers disagree, {100 * c.get('disagree_share', 0):.2g}% of the hit "
                     f"pixels (at most {100 * c.get('disagree_share_max', 0):.2g}% passes)")
    return f": {mm} pixels left out of the fit, " + " and ".join(parts)


def run() -> None:
    """The console script and `python -m phongval`: `main`, then the process ends at once with its status, its
    output and logs flushed. Every file phongval writes is closed (and published) before main returns, so what is
    skipped is only the interpreter's teardown of the modules Mitsuba, numba, SciPy and matplotlib load: 0.4-0.5 s
    after a validate here (0.03 s for Mitsuba alone), paid on every run. An in-process caller of `main` (the tests,
    a notebook) keeps its interpreter.

    Before main, every object the imports made (phongval's modules, Mitsuba's, numba's, SciPy's: they live as long
    as the process) is moved out of the cyclic garbage collector's reach (gc.freeze), so its full collections walk
    only what the run allocates: 0.4 s less of the bundled default scene's 12.3 s."""
    gc.freeze()
    try:
        code = main()
    except SystemExit as exc:  # argparse's --help, --version and usage errors
        code = exc.code
    if isinstance(code, str):  # sys.exit("message") semantics: the message to stderr, status 1
        print(code, file=sys.stderr)
        code = 1
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a closed pipe (phongval ... | head) must not change the status
            stream.flush()
    os._exit(0 if code is None else int(code))


if __name__ == "__main__":
    run()
