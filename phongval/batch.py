"""Batch validation of many (scene, material variant, integrator, spp) jobs, on Dask.

A manifest (TOML) lists scenes and parameter sweeps; every combination is a job. The work is split into two kinds of
task, which are all a worker ever runs:

- a reference task renders one Mitsuba reference (scene variant, integrator, spp, batches, seed, ...) into the
  shared store, a ReferenceCache (content-addressed, written atomically). Jobs that need the same reference share
  one task, so no reference is rendered twice;
- a fit task runs `validate` on one job (the reference comes from the store): correspondence, basis, fits,
  departure metrics and the job's report pages, in the job's own folder. Its `fit.json` is written last and
  atomically, and then the job's `result.json`, the job's commit record.

A worker killed mid-task publishes nothing partial: its task is rescheduled by Dask and finds in the store either
nothing or a complete entry. A rerun skips every job whose result.json holds the same job key (the run key of
validate: the bytes of the scene variant and its files, every setting, phongval's source). A job that fails (a
scene that does not load, ...) is recorded with its one-line error; the batch goes on.

The results are one index (index.html, index.md) and one table (results.csv, results.parquet) with a row per (job,
material), sorted by job (manifest order) and material, so its content does not depend on the number of workers.
"""

from __future__ import annotations

import base64
import contextlib
import csv
import dataclasses
import html
import itertools
import json
import logging
import math
import os
import time
import tomllib
import traceback
import uuid
import warnings
import xml.etree.ElementTree as ET

from . import pipeline
from ._mitsuba import choose_variant
from .errors import InputError, PhongvalError
from .imageio import atomic_path, check_output, write_text
from .pipeline import CasterOptions, FitOptions, ReferenceOptions, ReportOptions, SceneOptions, ValidateConfig
from .reference.image import INTEGRATORS, default_integrator
from .reference.cache import default_cache_dir
from .scene.files import file_digest, referenced_files
from .plots.sweeps import write_sweep_plots

log = logging.getLogger("phongval")

__all__ = ["Job", "load_manifest", "run_batch", "reference_task", "fit_task", "COLUMNS", "TIMING_COLUMNS",
           "read_results_csv"]

# settings a manifest may give in [defaults] and override per [[scene]]: name -> (type check, what is expected)
_SETTINGS = {
    "integrators": "a list of \"path\" and/or \"direct\"",
    "spp": "a positive integer or a list of them",
    "batches": "an integer >= 2",
    "seed": "an integer",
    "max_depth": "a positive integer",
    "resolution": "\"WIDTHxHEIGHT\"",
    "area_samples": "a positive integer",
    "spot_falloff": "\"mitsuba\" or \"seed\"",
    "supersample": "a positive integer",
    "walkers": "a positive integer",
    "steps": "a positive integer",
    "posterior": "true or false",
}
_DEFAULTS = {"spp": [256], "batches": 16, "seed": 0, "max_depth": None, "resolution": None, "area_samples": 16,
             "spot_falloff": "mitsuba", "supersample": 4, "walkers": 32, "steps": 10000, "posterior": True,
             "integrators": None}
_TOP_KEYS = {"defaults", "scene", "variant"}
_SCENE_KEYS = {"path", "sweep"} | set(_SETTINGS)
_SWEEP_KEYS = {"bsdf", "param", "values", "linspace", "logspace"}


@dataclasses.dataclass(frozen=True)
class Job:
    """One validation job. `scene` is the XML to validate (the original, or a variant written into the batch's
    work folder), `source` the manifest's scene file, `params` the swept values ((bsdf.param, value), ...)."""
    index: int
    slug: str
    source: str
    scene: str
    params: tuple
    integrator: str
    spp: int
    settings: tuple  # sorted (name, value) pairs of every other setting

    @property
    def options(self) -> dict:
        return dict(self.settings)

    def config(self, store: str, variant: str | None, force: bool = False) -> ValidateConfig:
        """The pipeline options of this job: the manifest's settings, validate's defaults for everything else."""
        o = self.options
        return ValidateConfig(
            scene=SceneOptions(resolution=tuple(o["resolution"]) if o["resolution"] else None,
                               area_samples=o["area_samples"], spot_falloff=o["spot_falloff"]),
            reference=ReferenceOptions(integrator=self.integrator, spp=self.spp, batches=o["batches"],
                                       seed=o["seed"], max_depth=o["max_depth"], variant=variant, cache_dir=store),
            caster=CasterOptions(supersample=o["supersample"]),
            fit=FitOptions(walkers=o["walkers"], steps=o["steps"], posterior=o["posterior"]),
            report=ReportOptions(force=force))

    def reference_id(self) -> str:
        """What the job's reference depends on, beyond the scene variant's bytes (dedup key of reference tasks)."""
        o = self.options
        return json.dumps([self.integrator, self.spp, o["batches"], o["seed"], o["max_depth"], o["resolution"],
                           o["area_samples"], o["spot_falloff"]])


# ------------------------------------------------------------------------------------------------ manifest
def _fail(manifest: str, field: str, expected: str, got=None):
    tail = "" if got is None else f", got {got!r}"
    raise InputError(f"{manifest}: {field}: expected {expected}{tail}")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)) and math.isfinite(v)


def _check_setting(m: str, where: str, key: str, v):
    ok = True
    if key == "integrators":
        ok = isinstance(v, list) and len(v) > 0 and all(x in INTEGRATORS for x in v) and len(set(v)) == len(v)
    elif key == "spp":
        vals = v if isinstance(v, list) else [v]
        ok = len(vals) > 0 and all(_is_int(x) and x >= 1 for x in vals) and len(set(vals)) == len(vals)
    elif key == "batches":
        ok = _is_int(v) and v >= 2
    elif key == "seed":
        ok = _is_int(v)
    elif key in ("max_depth", "area_samples", "supersample", "walkers", "steps"):
        ok = _is_int(v) and v >= 1
    elif key == "resolution":
        ok = isinstance(v, str) and len(v.lower().split("x")) == 2 and all(
            p.isdigit() and int(p) >= 1 for p in v.lower().split("x"))
    elif key == "spot_falloff":
        ok = v in ("mitsuba", "seed")
    elif key == "posterior":
        ok = isinstance(v, bool)
    if not ok:
        _fail(m, f"{where}.{key}", _SETTINGS[key], v)


def _sweep_values(m: str, where: str, sw: dict) -> list:
    given = [k for k in ("values", "linspace", "logspace") if k in sw]
    if len(given) != 1:
        _fail(m, where, "exactly one of values, linspace or logspace", None if not given else given)
    k = given[0]
    v = sw[k]
    if k == "values":
        if not (isinstance(v, list) and v and all(_is_num(x) or isinstance(x, str) for x in v)):
            _fail(m, f"{where}.values", "a non-empty list of numbers or strings", v)
        if len({json.dumps(x) for x in v}) != len(v):
            _fail(m, f"{where}.values", "distinct values", v)
        return [float(x) if _is_num(x) else x for x in v]
    if not (isinstance(v, list) and len(v) == 3 and _is_num(v[0]) and _is_num(v[1]) and _is_int(v[2]) and v[2] >= 2
            and v[0] != v[1]):
        _fail(m, f"{where}.{k}", "[start, stop, count] with start != stop and an integer count >= 2", v)
    a, b, n = float(v[0]), float(v[1]), int(v[2])
    if k == "logspace":
        if a <= 0 or b <= 0:
            _fail(m, f"{where}.logspace", "positive start and stop (values spaced evenly in log)", v)
        return [float(a * (b / a) ** (i / (n - 1))) for i in range(n)]
    return [float(a + (b - a) * i / (n - 1)) for i in range(n)]


def _bsdf_param(root, bsdf: str, param: str):
    """(the BSDF element with id `bsdf`, its descendant named `param` or None); the BSDF is None when absent."""
    for el in root.iter("bsdf"):
        if el.get("id") == bsdf:
            for child in el.iter():
                if child is not el and child.get("name") == param and child.tag != "bsdf":
                    return el, child
            return el, None
    return None, None


def _fmt_value(v) -> str:
    return format(v, ".6g") if isinstance(v, float) else str(v)


def _write_variant(source: str, root_text: bytes, params: tuple, path: str) -> None:
    """The scene `source` with each swept parameter set, written atomically to `path`. Relative file names
    (meshes, textures) are made absolute so the variant loads from the batch folder."""
    root = ET.fromstring(root_text)
    base = os.path.dirname(os.path.abspath(source))
    for el in root.iter():
        if el.get("name") == "filename" and el.get("value") and not os.path.isabs(el.get("value")):
            el.set("value", os.path.join(base, el.get("value")))
    for name, value in params:
        bsdf, param = name.split(".", 1)
        el, child = _bsdf_param(root, bsdf, param)
        text = repr(value) if isinstance(value, float) else str(value)
        if child is None:
            ET.SubElement(el, "float" if isinstance(value, float) else "string", {"name": param, "value": text})
        else:
            child.set("value", text)
    data = (f"<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<!-- phongval batch variant of {os.path.basename(source)}"
            f": {', '.join(f'{k} = {_fmt_value(v)}' for k, v in params)} -->\n").encode() + ET.tostring(root) + b"\n"
    try:
        with open(path, "rb") as fh:
            if fh.read() == data:
                return  # already there: keep the file (and its mtime) as it is
    except OSError:
        pass
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)


def _scene_integrator(path: str) -> str:
    """The scene's own integrator when it is path or direct, else path (validate's default), read from the XML."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return "path"
    el = root.find("integrator")
    return default_integrator(el.get("type") if el is not None else None)


@dataclasses.dataclass(frozen=True)
class Manifest:
    path: str
    jobs: tuple
    variants: dict  # variant scene path -> (source, source bytes, params)
    variant: str | None  # the Mitsuba variant asked for (None: phongval's default)
    param_columns: tuple  # every swept "bsdf.param", in manifest order


def _read_toml(path: str) -> dict:
    if not os.path.isfile(path):
        raise InputError(f"{path}: manifest file not found")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not valid TOML (not UTF-8 text)") from None


def _top_level(m: str, doc: dict) -> tuple[str | None, dict, list]:
    """(variant, default settings, [[scene]] tables) of a manifest, checked."""
    for k in doc:
        if k not in _TOP_KEYS:
            _fail(m, k, f"only the tables/keys {', '.join(sorted(_TOP_KEYS))}", None)
    variant = doc.get("variant")
    if variant is not None and not isinstance(variant, str):
        _fail(m, "variant", "a Mitsuba variant name (a string)", variant)
    defaults = dict(_DEFAULTS)
    d = doc.get("defaults", {})
    if not isinstance(d, dict):
        _fail(m, "defaults", "a table of settings", d)
    for k, v in d.items():
        if k not in _SETTINGS:
            _fail(m, f"defaults.{k}", f"one of the settings {', '.join(_SETTINGS)}", None)
        _check_setting(m, "defaults", k, v)
        defaults[k] = v
    scenes = doc.get("scene")
    if not isinstance(scenes, list) or not scenes or not all(isinstance(s, dict) for s in scenes):
        _fail(m, "scene", "at least one [[scene]] table", None)
    return variant, defaults, scenes


def _scene_table(m: str, where: str, s: dict, defaults: dict, base: str) -> tuple[str, dict]:
    """(the scene file, its settings) of one [[scene]] table, checked."""
    for k in s:
        if k not in _SCENE_KEYS:
            _fail(m, f"{where}.{k}", f"one of {', '.join(sorted(_SCENE_KEYS))}", None)
    if not isinstance(s.get("path"), str) or not s["path"]:
        _fail(m, f"{where}.path", "the path of a Mitsuba XML scene (relative to the manifest)", s.get("path"))
    src = os.path.normpath(os.path.join(base, s["path"]))
    if not os.path.isfile(src):
        _fail(m, f"{where}.path", "an existing scene file", s["path"])
    opts = dict(defaults)
    for k in _SETTINGS:
        if k in s:
            _check_setting(m, where, k, s[k])
            opts[k] = s[k]
    return src, opts


def _sweep_axes(m: str, where: str, s: dict, src: str) -> tuple[list, bytes | None]:
    """([(bsdf.param, values), ...], the scene's bytes when swept) of one [[scene]] table's sweeps, checked."""
    sweeps = s.get("sweep", [])
    if isinstance(sweeps, dict):
        sweeps = [sweeps]
    if not isinstance(sweeps, list) or not all(isinstance(x, dict) for x in sweeps):
        _fail(m, f"{where}.sweep", "[[scene.sweep]] tables", None)
    if not sweeps:
        return [], None
    with open(src, "rb") as fh:
        src_bytes = fh.read()
    try:
        root = ET.fromstring(src_bytes)
    except ET.ParseError as exc:
        _fail(m, f"{where}.path", f"a scene that parses as XML for its sweeps ({s['path']}: {exc})", None)
    axes = []
    for j, sw in enumerate(sweeps):
        sw_where = f"{where}.sweep[{j}]"
        for k in sw:
            if k not in _SWEEP_KEYS:
                _fail(m, f"{sw_where}.{k}", f"one of {', '.join(sorted(_SWEEP_KEYS))}", None)
        for k in ("bsdf", "param"):
            if not isinstance(sw.get(k), str) or not sw[k]:
                _fail(m, f"{sw_where}.{k}", "a name (string)" + (": the id of a BSDF in the scene" if k == "bsdf"
                                                                   else ": a parameter of that BSDF"), sw.get(k))
        el, _ = _bsdf_param(root, sw["bsdf"], sw["param"])
        if el is None:
            ids = [b.get("id") for b in root.iter("bsdf") if b.get("id")]
            _fail(m, f"{sw_where}.bsdf", f"the id of a BSDF in {s['path']} ({', '.join(ids) or 'it has none'})",
                  sw["bsdf"])
        name = f"{sw['bsdf']}.{sw['param']}"
        if any(a[0] == name for a in axes):
            _fail(m, f"{sw_where}.param", f"each parameter swept once per scene ({name} is repeated)", None)
        axes.append((name, _sweep_values(m, sw_where, sw)))
    return axes, src_bytes


def _scene_jobs(m: str, where: str, src: str, opts: dict, axes: list, src_bytes: bytes | None, work: str,
                jobs: list, variants: dict, slugs: set) -> None:
    """Append the jobs of one scene (every sweep combination x integrator x spp) and its variant scenes."""
    label = os.path.splitext(os.path.basename(src))[0]
    integrators = opts["integrators"] or [_scene_integrator(src)]
    spps = opts["spp"] if isinstance(opts["spp"], list) else [opts["spp"]]
    settings = tuple(sorted((k, tuple(int(x) for x in v.lower().split("x")) if k == "resolution" and v else v)
                            for k, v in opts.items() if k not in ("integrators", "spp")))
    for combo in itertools.product(*[[(name, v) for v in vals] for name, vals in axes]):
        params = tuple(combo)
        if params:
            vslug = label + "".join(f"__{k}={_fmt_value(v)}" for k, v in params)
            scene_path = os.path.join(work, "scenes", f"{vslug}.xml")
            variants[scene_path] = (src, src_bytes, params)
        else:
            vslug, scene_path = label, src
        for integ in integrators:
            for spp in spps:
                slug = "".join(c if c.isalnum() or c in "._=-" else "_" for c in f"{vslug}__{integ}_{spp}spp")
                if slug in slugs:
                    _fail(m, f"{where}", f"jobs of their own, but job {slug} comes twice (the same scene "
                          f"listed twice, or two scenes with the same file name)", None)
                slugs.add(slug)
                jobs.append(Job(index=len(jobs), slug=slug, source=src, scene=scene_path, params=params,
                                integrator=integ, spp=int(spp), settings=settings))


def load_manifest(path: str, work: str) -> Manifest:
    """Parse and check `path`; every error is one line naming the manifest, the field and what was expected.
    Variant scenes are planned under `work`/scenes (written later, by write_variants)."""
    variant, defaults, scenes = _top_level(path, _read_toml(path))
    base = os.path.dirname(os.path.abspath(path))
    jobs, variants, slugs, param_columns = [], {}, set(), []
    for i, s in enumerate(scenes):
        where = f"scene[{i}]"
        src, opts = _scene_table(path, where, s, defaults, base)
        axes, src_bytes = _sweep_axes(path, where, s, src)
        param_columns += [name for name, _ in axes if name not in param_columns]
        _scene_jobs(path, where, src, opts, axes, src_bytes, work, jobs, variants, slugs)
    return Manifest(path=path, jobs=tuple(jobs), variants=variants, variant=variant,
                    param_columns=tuple(param_columns))


def write_variants(manifest: Manifest) -> None:
    for path, (src, data, params) in manifest.variants.items():
        _write_variant(src, data, params, path)


# --------------------------------------------------------------------------------------------------- tasks
def _log_failure(log: "_JobLog", exc: BaseException) -> None:
    """A phongval error is the user's to fix and its one line says it all; anything else is a bug in phongval
    (or a library), so the job's log keeps its traceback."""
    if not isinstance(exc, PhongvalError):
        log.lines.append("".join(traceback.format_exception(exc)).rstrip("\n"))


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if isinstance(exc, PhongvalError) else f"{type(exc).__name__}: {text}"


class _JobLog(logging.Handler):
    """Collects, for the length of one task, the `phongval` logger's records and Python's warnings as the lines the
    command line would print, so that a job's log travels with its result instead of interleaving on stderr."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        level = "" if record.levelno < logging.WARNING else f"{record.levelname.lower()}: "
        self.lines.append(f"phongval: {level}{record.getMessage()}")

    def text(self) -> str:
        return "".join(line + "\n" for line in self.lines)


@contextlib.contextmanager
def _job_log():
    handler = _JobLog()
    logger = logging.getLogger("phongval")
    logger.addHandler(handler)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            yield handler
            for w in caught:
                handler.lines.append(f"phongval: warning: {w.message}")
    finally:
        logger.removeHandler(handler)


def reference_task(job: Job, store: str, variant: str | None) -> dict:
    """Render job's reference into the store (or find it there). Returns a small record, never the image."""
    t0 = time.perf_counter()
    config = job.config(store, variant)
    with _job_log() as log:
        try:
            scene = pipeline.load(job.scene, config.scene)
            ref, _ = pipeline.reference_for(scene, config.reference)
        except Exception as exc:  # noqa: BLE001 - a failing job is recorded, never fatal to the batch
            _log_failure(log, exc)
            return {"error": _one_line(exc), "seconds": time.perf_counter() - t0, "log": log.text(),
                    "pid": os.getpid()}
    m = ref.meta
    return {"key": m["key"], "rendered": m.get("cache") != "hit", "render_seconds": m.get("render_seconds"),
            "seconds": time.perf_counter() - t0, "log": log.text(), "pid": os.getpid()}


def _job_dir(out: str, job: Job) -> str:
    return os.path.join(out, "jobs", job.slug)


def job_key(job: Job, store: str, variant: str | None) -> str:
    return pipeline.run_key(job.scene, job.config(store, variant))


def fit_task(job: Job, ref: dict, out: str, store: str, variant: str | None, force: bool = False) -> dict:
    """Validate one job into out/jobs/<slug>/ (reference from the store) and publish its result.json."""
    t0 = time.perf_counter()
    folder = _job_dir(out, job)
    result = {"job": job.slug, "index": job.index, "reference": {k: ref.get(k) for k in ("key", "rendered",
                                                                                             "render_seconds",
                                                                                             "seconds", "error")}}
    log = ref.get("log", "")
    if ref.get("error"):
        result.update(status="error", error=ref["error"], key=None)
    else:
        with _job_log() as buf:
            try:
                pipeline.validate(job.scene, folder, job.config(store, variant, force))
                # as stored: a rerun reads the same fit.json back, so the table is the same whether a job ran now
                # or was resumed (the in-memory document holds numpy scalars, whose reprs differ)
                with open(os.path.join(folder, "fit.json")) as fh:
                    doc = json.load(fh)
                # the run key validate computed and stored: the job key a rerun compares
                result.update(status="ok", error=None, key=doc["run_key"], fit=_summary(doc))
            except Exception as exc:  # noqa: BLE001 - a failing job is recorded, never fatal to the batch
                _log_failure(buf, exc)
                result.update(status="error", error=_one_line(exc), key=None)
        log += buf.text()
    result["seconds"] = time.perf_counter() - t0
    result["log"] = log
    result["pid"] = os.getpid()
    os.makedirs(folder, exist_ok=True)
    with atomic_path(os.path.join(folder, "result.json")) as tmp:
        with open(tmp, "w") as fh:
            json.dump(result, fh, indent=1, default=float)
    return result


def _summary(doc: dict) -> dict:
    """What the table needs from a validate fit.json."""
    mats = {}
    for name, f in doc["materials"].items():
        o, post, c = f["optimum"], f.get("posterior") or {}, f["chi2"]
        n_post = post.get("n") or {}
        mats[name] = {"model": f["model"], "k_a": o["k_a"], "k_d": o["k_d"], "k_s": o["k_s"], "n": o["n"],
                      "sigma_model": o["sigma_model"], "n_median": n_post.get("median"),
                      "n_ci68": n_post.get("ci68"), "reduced_chi2": c["reduced_chi2"],
                      "reduced_chi2_noise_only": c["reduced_chi2_noise_only"], "pixels": f["pixels"],
                      "converged": f["diagnostics"].get("converged"), "ess": f["diagnostics"].get("ess"),
                      "metrics": f["departure"]["metrics"], "page": f"{name.replace(os.sep, '_')}.html",
                      "md": f"{name.replace(os.sep, '_')}.md"}
    return {"integrator": doc["integrator"], "materials": mats, "not_fitted": doc.get("not_fitted", {}),
            "correspondence_passed": doc["correspondence"]["passed"], "timings": doc["timings"],
            "reference_key": doc["reference"].get("key"), "render_seconds": doc["reference"].get("render_seconds")}


# --------------------------------------------------------------------------------------------------- table
COLUMNS = [("job", "string"), ("scene", "string"), ("variant", "string"), ("integrator", "string"),
           ("spp", "int64"), ("batches", "int64"), ("seed", "int64"), ("resolution", "string"),
           ("material", "string"), ("status", "string"), ("error", "string"), ("model", "string")] + \
          [(f"{k}_{c}", "double") for k in ("k_a", "k_d", "k_s") for c in "rgb"] + \
          [("n", "double"), ("n_median", "double"), ("n_lo68", "double"), ("n_hi68", "double"),
           ("sigma_model", "double"), ("reduced_chi2", "double"), ("reduced_chi2_noise_only", "double"),
           ("rmse", "double"), ("rel_mse", "double"), ("smape", "double"), ("flip", "double"),
           ("ciede2000", "double"), ("pixels", "int64"), ("posterior_converged", "bool"), ("ess", "double"),
           ("correspondence_passed", "bool"), ("reference_key", "string"),
           ("render_s", "double"), ("reference_task_s", "double"), ("fit_task_s", "double")]
# the only columns that differ between runs of the same batch (wall times)
TIMING_COLUMNS = ("render_s", "reference_task_s", "fit_task_s")


def _rows(manifest: Manifest, results: dict) -> list[dict]:
    rows = []
    for job in manifest.jobs:
        r = results[job.slug]
        o = job.options
        base = {"job": job.slug, "scene": os.path.basename(job.source),
                "variant": ", ".join(f"{k}={_fmt_value(v)}" for k, v in job.params),
                "integrator": job.integrator, "spp": job.spp, "batches": o["batches"], "seed": o["seed"],
                "resolution": "x".join(map(str, o["resolution"])) if o["resolution"] else "",
                **{f"param:{k}": v for k, v in job.params},
                "reference_task_s": r["reference"].get("seconds"), "fit_task_s": r.get("seconds")}
        if r["status"] != "ok":
            rows.append({**base, "material": "", "status": "error", "error": r["error"]})
            continue
        fit = r["fit"]
        base.update(integrator=fit["integrator"], correspondence_passed=fit["correspondence_passed"],
                    reference_key=fit["reference_key"], render_s=fit["render_seconds"])
        for name in sorted(set(fit["materials"]) | set(fit["not_fitted"])):
            if name in fit["not_fitted"]:
                rows.append({**base, "material": name, "status": "not fitted", "error": fit["not_fitted"][name]})
                continue
            f = fit["materials"][name]
            row = {**base, "material": name, "status": "ok", "error": "", "model": f["model"],
                   "n": f["n"], "n_median": f["n_median"], "n_lo68": (f["n_ci68"] or [None, None])[0],
                   "n_hi68": (f["n_ci68"] or [None, None])[1], "sigma_model": f["sigma_model"],
                   "reduced_chi2": f["reduced_chi2"], "reduced_chi2_noise_only": f["reduced_chi2_noise_only"],
                   "pixels": f["pixels"], "posterior_converged": f["converged"], "ess": f["ess"],
                   **{k: f["metrics"][k] for k in ("rmse", "rel_mse", "smape", "flip", "ciede2000")}}
            for k in ("k_a", "k_d", "k_s"):
                for c, ch in enumerate("rgb"):
                    row[f"{k}_{ch}"] = f[k][c]
            rows.append(row)
    return rows


def _columns(manifest: Manifest, rows: list[dict]) -> list[tuple[str, str]]:
    cols = list(COLUMNS)
    at = [c for c, _ in cols].index("integrator")
    for name in reversed(manifest.param_columns):
        vals = [r[f"param:{name}"] for r in rows if f"param:{name}" in r]
        cols.insert(at, (f"param:{name}", "double" if all(isinstance(v, float) for v in vals) else "string"))
    return cols


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(float(v))  # shortest round-trip form (of a numpy scalar too): the CSV holds the exact doubles
    return str(v)


def write_tables(out: str, manifest: Manifest, rows: list[dict]) -> tuple[str, str]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = _columns(manifest, rows)
    names = [c for c, _ in cols]
    csv_path = os.path.join(out, "results.csv")
    with atomic_path(csv_path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for r in rows:
                w.writerow([_csv_value(r.get(c)) for c in names])
    types = {"string": pa.string(), "int64": pa.int64(), "double": pa.float64(), "bool": pa.bool_()}
    schema = pa.schema([(c, types[t]) for c, t in cols])
    data = {c: [(str(r[c]) if t == "string" and r.get(c) is not None else r.get(c)) for r in rows] for c, t in cols}
    table = pa.table(data, schema=schema)
    pq_path = os.path.join(out, "results.parquet")
    with atomic_path(pq_path) as tmp:
        pq.write_table(table, tmp)
    return csv_path, pq_path


def read_results_csv(path: str) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _g(v, fmt=".4g") -> str:
    return "-" if v is None or v == "" else format(v, fmt) if isinstance(v, float) else str(v)


def write_batch_index(out: str, manifest: Manifest, rows: list[dict], summary: str,
                      plots: list[tuple[str, str, bytes]] = ()) -> tuple[str, str]:
    """index.html and index.md: the summary, the sweep plots (sweeps.write_sweep_plots: (param, file, png)), a row
    per job and material."""
    head = ["job", "variant", "integrator", "spp", "material", "status", "model", "K_D (g)", "K_S (g)", "n [68%]",
            "red. chi2", "RMSE", "FLIP"]

    def cells(r):
        n68 = f" [{_g(r.get('n_lo68'))}, {_g(r.get('n_hi68'))}]" if r.get("n_lo68") is not None else ""
        status = r["status"] if r["status"] == "ok" else f"{r['status']}: {r['error']}"
        return [r["job"], r["variant"] or "-", r["integrator"], str(r["spp"]), r["material"] or "-", status,
                r.get("model") or "-", _g(r.get("k_d_g")), _g(r.get("k_s_g")), _g(r.get("n")) + n68,
                _g(r.get("reduced_chi2")), _g(r.get("rmse")), _g(r.get("flip"))]

    note = ("K values are the green channel (results.csv and results.parquet hold r, g and b, with full precision); "
            "n is the optimum with its 68% posterior interval.")
    h = ["<!doctype html><html><head><meta charset='utf-8'><title>phongval batch</title><style>body{font-family:"
         "sans-serif;max-width:1300px;margin:1em auto}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}"
         "table{border-collapse:collapse}</style></head><body>",
         f"<h1>phongval batch: {html.escape(os.path.basename(manifest.path))}</h1>",
         f"<p>{html.escape(summary)}</p>"]
    md = [f"# phongval batch: {os.path.basename(manifest.path)}", "", summary, ""]
    for param, name, png in plots:
        h.append(f"<h2>Sweep of {html.escape(param)}</h2><img alt='{html.escape(param)}' style='max-width:100%' "
                 f"src='data:image/png;base64,{base64.b64encode(png).decode()}'>")
        md += [f"## Sweep of {param}", "", f"![{param}]({name})", ""]
    h.append(f"<p>Table: <a href='results.csv'>results.csv</a>, <a href='results.parquet'>results.parquet</a>. "
             f"{html.escape(note)}</p><table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in head) + "</tr>")
    md += [f"Table: [results.csv](results.csv), [results.parquet](results.parquet). {note}", "",
           "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        c = cells(r)
        hc = [html.escape(x) for x in c]
        mc = [x.replace("|", "\\|") for x in c]
        page = r.get("page")
        if page:
            hc[4] = f"<a href='{html.escape(page)}'>{hc[4]}</a>"
            mc[4] = f"[{mc[4]}]({r['md']})"
        h.append("<tr>" + "".join(f"<td>{x}</td>" for x in hc) + "</tr>")
        md.append("| " + " | ".join(mc) + " |")
    h.append("</table></body></html>")
    paths = (os.path.join(out, "index.html"), os.path.join(out, "index.md"))
    for p, text in zip(paths, ("\n".join(h), "\n".join(md) + "\n")):
        write_text(p, text)
    return paths


# --------------------------------------------------------------------------------------------------- driver
def _say(text: str) -> None:
    log.info("batch: %s", text)


def _load_done(out: str, job: Job, key: str) -> dict | None:
    try:
        with open(os.path.join(_job_dir(out, job), "result.json")) as fh:
            r = json.load(fh)
    except (OSError, ValueError):
        return None
    return r if r.get("status") == "ok" and r.get("key") == key else None


def _resumable(manifest: Manifest, out: str, keys: dict, force: bool) -> dict:
    """{slug: result} of the jobs an earlier run finished with the same job key (none with force)."""
    results = {}
    if not force:
        for job in manifest.jobs:
            done = _load_done(out, job, keys[job.slug])
            if done is not None:
                results[job.slug] = done
    return results


def _reference_id(job: Job) -> tuple[str, str]:
    return file_bytes_digest(job.scene), job.reference_id()


class _Reporter:
    """One stderr line per finished task: `[done/total] kind job: what (seconds)`."""

    def __init__(self, total: int):
        self.total, self.done = total, 0

    def __call__(self, kind: str, job: Job, rec: dict) -> None:
        self.done += 1
        if kind == "reference":
            what = ("failed: " + rec["error"]) if rec.get("error") else (
                f"rendered in {rec['render_seconds']:.2f} s" if rec["rendered"] else "found in the store")
        else:
            what = "ok" if rec.get("status") == "ok" else f"failed: {rec.get('error')}"
        _say(f"[{self.done}/{self.total}] {kind} {job.slug}: {what} ({rec.get('seconds') or 0:.1f} s)")


def _run_serial(todo, refs, out, store, variant, force, report, ref_records) -> dict:
    for rid, job in refs.items():
        ref_records[rid] = reference_task(job, store, variant)
        report("reference", job, ref_records[rid])
    results = {}
    for job in todo:
        results[job.slug] = fit_task(job, ref_records[_reference_id(job)], out, store, variant, force)
        report("fit", job, results[job.slug])
    return results


def _run_cluster(manifest, todo, refs, out, store, variant, force, report, ref_records, stats, client, scheduler,
                 workers) -> dict:
    """The tasks on `client`, else on the Dask scheduler at `scheduler`, else on a LocalCluster of `workers`
    single-threaded processes; a cluster this function started is closed again, one it was given is left running."""
    from distributed import Client, LocalCluster  # Dask's distributed takes ~1 s to import: only for cluster runs

    own = None
    if client is None:
        if scheduler:
            client = own = Client(scheduler)
            stats["mode"] = f"scheduler {scheduler}"
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = own = Client(cluster)
            stats["mode"] = f"LocalCluster, {workers} workers"
    else:
        stats["mode"] = "client"
    try:
        _say(f"Dask: {stats['mode']}; {len(client.scheduler_info()['workers'])} workers connected")
        return _run_dask(client, manifest, todo, refs, out, store, variant, force, report, ref_records)
    finally:
        if own is not None:
            cluster = getattr(own, "cluster", None)
            own.close()
            if cluster is not None and not scheduler:
                cluster.close()


def _finish(manifest: Manifest, out: str, results: dict, ref_records: dict, todo: list, stats: dict,
            t_start: float) -> dict:
    """The table (CSV and Parquet), the batch index and the returned record."""
    rows = _rows(manifest, results)
    for r in rows:
        if r["status"] == "ok":
            fit = results[r["job"]]["fit"]["materials"][r["material"]]
            r["page"] = f"jobs/{r['job']}/{fit['page']}"
            r["md"] = f"jobs/{r['job']}/{fit['md']}"
    ok = sum(results[j.slug]["status"] == "ok" for j in manifest.jobs)
    rendered = sum(1 for r in ref_records.values() if r.get("rendered"))
    summary = (f"{len(manifest.jobs)} jobs: {ok} ok, {len(manifest.jobs) - ok} failed; {len(results) - len(todo)} "
               f"resumed from an earlier run; {rendered} references rendered, "
               f"{sum(1 for r in ref_records.values() if r.get('key') and not r.get('rendered'))} found in the store.")
    csv_path, pq_path = write_tables(out, manifest, rows)
    index = write_batch_index(out, manifest, rows, summary, write_sweep_plots(out, rows, manifest.param_columns))
    stats.update(ok=ok, failed=len(manifest.jobs) - ok, references_rendered=rendered,
                 wall_s=time.perf_counter() - t_start)
    _say(summary)
    return {"rows": rows, "results": results, "references": ref_records, "csv": csv_path, "parquet": pq_path,
            "index": index[0], "stats": stats, "summary": summary}


def run_batch(manifest_path: str, out: str | None = None, store: str | None = None, scheduler: str | None = None,
              workers: int = 2, serial: bool = False, force: bool = False, client=None) -> dict:
    """Run every job of the manifest; returns {"rows", "results", "csv", "parquet", "index", "stats"}.

    serial: run the tasks in this process, in order; client: an existing distributed.Client; scheduler: the
    address of a running Dask scheduler; else a LocalCluster of `workers` single-threaded worker processes."""
    t_start = time.perf_counter()
    out = out or os.path.join("reports", "batch", os.path.splitext(os.path.basename(manifest_path))[0])
    out = os.path.abspath(out)
    store = os.path.abspath(store or default_cache_dir())
    manifest = load_manifest(manifest_path, out)  # every check before anything is written
    try:
        variant = choose_variant(manifest.variant)
    except InputError as exc:
        raise InputError(f"{manifest_path}: variant: {str(exc).split(': ', 1)[-1]}") from None
    check_output(os.path.join(out, "results.csv"))
    check_output(os.path.join(store, "references", "probe"))
    write_variants(manifest)
    keys = {job.slug: job_key(job, store, variant) for job in manifest.jobs}
    results = _resumable(manifest, out, keys, force)
    todo = [j for j in manifest.jobs if j.slug not in results]
    refs = {}  # reference id -> the first job needing it
    for job in todo:
        refs.setdefault(_reference_id(job), job)
    _say(f"{len(manifest.jobs)} jobs ({len(results)} done earlier), {len(todo)} to run with {len(refs)} reference "
         f"tasks; store {store}; out {out}")
    stats = {"jobs": len(manifest.jobs), "resumed": len(results), "reference_tasks": len(refs), "fit_tasks": len(todo)}
    report = _Reporter(len(refs) + len(todo))
    ref_records = {}
    if todo and serial:
        stats["mode"] = "serial"
        results.update(_run_serial(todo, refs, out, store, variant, force, report, ref_records))
    elif todo:
        results.update(_run_cluster(manifest, todo, refs, out, store, variant, force, report, ref_records, stats,
                                    client, scheduler, workers))
    return _finish(manifest, out, results, ref_records, todo, stats, t_start)


def file_bytes_digest(path: str) -> str:
    return file_digest(referenced_files(path)) if os.path.isfile(path) else path


def worker_status(dask_worker) -> tuple[int, list[str]]:
    """(pid, keys of the tasks executing now) of a worker: for `client.run(worker_status)`."""
    return os.getpid(), sorted(str(ts.key) for ts in dask_worker.state.executing)


def _run_dask(client, manifest, todo, refs, out, store, variant, force, report, ref_records) -> dict:
    from distributed import as_completed  # see _run_cluster

    token = uuid.uuid4().hex[:8]
    ref_futs, owner = {}, {}
    for rid, job in refs.items():
        f = client.submit(reference_task, job, store, variant, key=f"phongval-reference-{job.slug}-{token}",
                          pure=False, retries=1, priority=1)
        ref_futs[rid] = f
        owner[f.key] = ("reference", job, rid)
    fit_futs = {}
    for job in todo:
        rid = _reference_id(job)
        f = client.submit(fit_task, job, ref_futs[rid], out, store, variant, force,
                          key=f"phongval-fit-{job.slug}-{token}", pure=False, retries=1)
        fit_futs[job.slug] = f
        owner[f.key] = ("fit", job, rid)
    results = {}
    for fut in as_completed(list(ref_futs.values()) + list(fit_futs.values())):
        kind, job, rid = owner[fut.key]
        try:
            rec = fut.result()
        except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the task killed its workers repeatedly
            rec = {"error": f"the task failed on the cluster: {_one_line(exc)}", "seconds": None}
            if kind == "fit":
                rec = {"job": job.slug, "index": job.index, "status": "error", "error": rec["error"],
                       "reference": ref_records.get(rid, {}), "seconds": None}
        if kind == "reference":
            ref_records[rid] = rec
        else:
            results[job.slug] = rec
        report(kind, job, rec)
    return results
