"""The batch manifest (TOML): scenes, parameter sweeps and settings, checked field by field, and the jobs they make."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import tomllib

from ..errors import InputError, SceneError
from ..imageio import atomic_path
from ..pipeline.options import (
    FIT_SPP,
    CasterOptions,
    FitOptions,
    ReferenceOptions,
    ReportOptions,
    SceneOptions,
    ValidateConfig,
)
from ..reference.image import INTEGRATORS, default_integrator
from ..scene.xml import bsdf_ids, bsdf_parameter, declared_integrator, parse_xml_bytes, scene_variant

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


# a job's settings where the manifest gives none: the library's own defaults (phongval.pipeline.options)
_DEFAULTS = {"spp": [FIT_SPP], "batches": ReferenceOptions.batches, "seed": ReferenceOptions.seed, "max_depth": None,
             "resolution": None, "area_samples": SceneOptions.area_samples, "spot_falloff": SceneOptions.spot_falloff,
             "supersample": CasterOptions.supersample, "walkers": FitOptions.walkers, "steps": FitOptions.steps,
             "posterior": FitOptions.posterior, "integrators": None}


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
def manifest_error(manifest: str, field: str, expected: str, got=None):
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
        manifest_error(m, f"{where}.{key}", _SETTINGS[key], v)


def _sweep_values(m: str, where: str, sw: dict) -> list:
    given = [k for k in ("values", "linspace", "logspace") if k in sw]
    if len(given) != 1:
        manifest_error(m, where, "exactly one of values, linspace or logspace", None if not given else given)
    k = given[0]
    v = sw[k]
    if k == "values":
        if not (isinstance(v, list) and v and all(_is_num(x) or isinstance(x, str) for x in v)):
            manifest_error(m, f"{where}.values", "a non-empty list of numbers or strings", v)
        if len({json.dumps(x) for x in v}) != len(v):
            manifest_error(m, f"{where}.values", "distinct values", v)
        return [float(x) if _is_num(x) else x for x in v]
    if not (isinstance(v, list) and len(v) == 3 and _is_num(v[0]) and _is_num(v[1]) and _is_int(v[2]) and v[2] >= 2
            and v[0] != v[1]):
        manifest_error(m, f"{where}.{k}", "[start, stop, count] with start != stop and an integer count >= 2", v)
    a, b, n = float(v[0]), float(v[1]), int(v[2])
    if k == "logspace":
        if a <= 0 or b <= 0:
            manifest_error(m, f"{where}.logspace", "positive start and stop (values spaced evenly in log)", v)
        return [float(a * (b / a) ** (i / (n - 1))) for i in range(n)]
    return [float(a + (b - a) * i / (n - 1)) for i in range(n)]


def format_value(v) -> str:
    return format(v, ".6g") if isinstance(v, float) else str(v)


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
            manifest_error(m, k, f"only the tables/keys {', '.join(sorted(_TOP_KEYS))}", None)
    variant = doc.get("variant")
    if variant is not None and not isinstance(variant, str):
        manifest_error(m, "variant", "a Mitsuba variant name (a string)", variant)
    defaults = dict(_DEFAULTS)
    d = doc.get("defaults", {})
    if not isinstance(d, dict):
        manifest_error(m, "defaults", "a table of settings", d)
    for k, v in d.items():
        if k not in _SETTINGS:
            manifest_error(m, f"defaults.{k}", f"one of the settings {', '.join(_SETTINGS)}", None)
        _check_setting(m, "defaults", k, v)
        defaults[k] = v
    scenes = doc.get("scene")
    if not isinstance(scenes, list) or not scenes or not all(isinstance(s, dict) for s in scenes):
        manifest_error(m, "scene", "at least one [[scene]] table", None)
    return variant, defaults, scenes


def _scene_table(m: str, where: str, s: dict, defaults: dict, base: str) -> tuple[str, dict]:
    """(the scene file, its settings) of one [[scene]] table, checked."""
    for k in s:
        if k not in _SCENE_KEYS:
            manifest_error(m, f"{where}.{k}", f"one of {', '.join(sorted(_SCENE_KEYS))}", None)
    if not isinstance(s.get("path"), str) or not s["path"]:
        manifest_error(m, f"{where}.path", "the path of a Mitsuba XML scene (relative to the manifest)", s.get("path"))
    src = os.path.normpath(os.path.join(base, s["path"]))
    if not os.path.isfile(src):
        manifest_error(m, f"{where}.path", "an existing scene file", s["path"])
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
        manifest_error(m, f"{where}.sweep", "[[scene.sweep]] tables", None)
    if not sweeps:
        return [], None
    with open(src, "rb") as fh:
        src_bytes = fh.read()
    try:
        root = parse_xml_bytes(src_bytes)
    except SceneError as exc:
        manifest_error(m, f"{where}.path", f"a scene that parses as XML for its sweeps ({s['path']}: {exc})", None)
    axes = []
    for j, sw in enumerate(sweeps):
        sw_where = f"{where}.sweep[{j}]"
        for k in sw:
            if k not in _SWEEP_KEYS:
                manifest_error(m, f"{sw_where}.{k}", f"one of {', '.join(sorted(_SWEEP_KEYS))}", None)
        for k in ("bsdf", "param"):
            if not isinstance(sw.get(k), str) or not sw[k]:
                what = ": the id of a BSDF in the scene" if k == "bsdf" else ": a parameter of that BSDF"
                manifest_error(m, f"{sw_where}.{k}", "a name (string)" + what, sw.get(k))
        el, _ = bsdf_parameter(root, sw["bsdf"], sw["param"])
        if el is None:
            ids = bsdf_ids(root)
            manifest_error(m, f"{sw_where}.bsdf",
                           f"the id of a BSDF in {s['path']} ({', '.join(ids) or 'it has none'})", sw["bsdf"])
        name = f"{sw['bsdf']}.{sw['param']}"
        if any(a[0] == name for a in axes):
            manifest_error(m, f"{sw_where}.param", f"each parameter swept once per scene ({name} is repeated)", None)
        axes.append((name, _sweep_values(m, sw_where, sw)))
    return axes, src_bytes


def _scene_jobs(m: str, where: str, src: str, opts: dict, axes: list, src_bytes: bytes | None, work: str,
                jobs: list, variants: dict, slugs: set) -> None:
    """Append the jobs of one scene (every sweep combination x integrator x spp) and its variant scenes."""
    label = os.path.splitext(os.path.basename(src))[0]
    integrators = opts["integrators"] or [default_integrator(declared_integrator(src))]
    spps = opts["spp"] if isinstance(opts["spp"], list) else [opts["spp"]]
    settings = tuple(sorted((k, tuple(int(x) for x in v.lower().split("x")) if k == "resolution" and v else v)
                            for k, v in opts.items() if k not in ("integrators", "spp")))
    for combo in itertools.product(*[[(name, v) for v in vals] for name, vals in axes]):
        params = tuple(combo)
        if params:
            vslug = label + "".join(f"__{k}={format_value(v)}" for k, v in params)
            scene_path = os.path.join(work, "scenes", f"{vslug}.xml")
            variants[scene_path] = (src, src_bytes, params)
        else:
            vslug, scene_path = label, src
        for integ in integrators:
            for spp in spps:
                slug = "".join(c if c.isalnum() or c in "._=-" else "_" for c in f"{vslug}__{integ}_{spp}spp")
                if slug in slugs:
                    manifest_error(m, f"{where}", f"jobs of their own, but job {slug} comes twice (the same scene "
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


def _write_variant(source: str, root_text: bytes, params: tuple, path: str) -> None:
    """The scene `source` with each swept parameter set (phongval.scene.xml.scene_variant), written atomically to
    `path` unless the file already holds those bytes (its mtime is then kept)."""
    data = scene_variant(source, root_text, params, f"phongval batch variant of {os.path.basename(source)}: "
                         + ", ".join(f"{k} = {format_value(v)}" for k, v in params))
    try:
        with open(path, "rb") as fh:
            if fh.read() == data:
                return  # already there: keep the file (and its mtime) as it is
    except OSError:
        pass
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)


def write_variants(manifest: Manifest) -> None:
    for path, (src, data, params) in manifest.variants.items():
        _write_variant(src, data, params, path)
