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

import json
import logging
import os
import time
from dataclasses import dataclass

from .. import clock
from ..caster.raycast import RayCaster
from ..imageio import atomic_path, check_output
from ..reference.correspondence import Correspondence, check_correspondence
from ..report.index import write_index
from ..scene.model import Scene
from .export import export_fitted, render_fitted, run_transport_fit
from .fit_json import move_samples, write_samples
from .options import Progress, ValidateConfig
from .pages import scene_lighting_error, validation_document, write_reports
from .provenance import provenance
from .publish import Staged, publish
from .results import FitRun, ValidationResult
from .reuse import run_key, up_to_date
from .spp_auto import auto_reference
from .stages import fit_scene, load, reference_for, scene_label

log = logging.getLogger("phongval")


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
    with clock.stage("correspondence"):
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
                  m: _Measured, timings: dict, made_by: dict, progress: Progress | None, t_all: float,
                  up: str | None = None):
    """Every report file into `stage`, fit.json last; returns (fit.json's document, departures)."""
    run = m.run
    t = time.perf_counter()
    fitted_ref = None
    if config.report.split and run.fits:
        log.info("the fitted Phong rendered by Mitsuba (exact split)")
        fitted_ref = render_fitted(scene_path, run, config, stage, progress)
        timings["split_render_s"] = time.perf_counter() - t
    transport = None
    if config.report.transport_fit and run.fits:
        log.info("transport-aware fit (Mitsuba's path tracer in the loop)")
        t_tf = time.perf_counter()
        transport = run_transport_fit(scene_path, run, config, progress)
        timings["transport_fit_s"] = time.perf_counter() - t_tf
    with clock.stage("lighting error"):
        light_err = scene_lighting_error(run.scene, config, m.caster)
    if light_err:
        timings["lighting_error_s"] = light_err.pop("seconds")
    with clock.stage("pages"):
        departures, entries, splits, lobes, crossovers = write_reports(
            stage, label, run, m.caster, m.centres, m.corr, timings, fitted_ref, made_by, config.reference.variant,
            light_err, transport, m.spp_auto, up=up)
        fitted_xml_error = export_fitted(run.scene, run.fits, stage, out)
    timings["analysis_and_report_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_all
    timings["stages"] = clock.seconds()  # phongval's own work per stage (phongval.clock), Mitsuba's not in it
    files = sorted(os.path.relpath(os.path.join(d, f), stage) for d, _, fs in os.walk(stage) for f in fs
                   if f != "fit.json" and not f.startswith(".phongval-"))
    doc = validation_document(run, key, config, m.corr, timings, departures, splits, entries, files, made_by,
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
    samples = move_samples(doc["materials"], "posterior_samples.npz")  # binary, beside fit.json (fit_json.py)
    if samples:
        write_samples(os.path.join(stage, "posterior_samples.npz"), samples)
        doc["files"] = sorted(doc["files"] + ["posterior_samples.npz"])
    with atomic_path(os.path.join(stage, "fit.json")) as tmp:
        with open(tmp, "w") as fh:
            json.dump(doc, fh, indent=1, default=float)
    return doc, departures


def fit(scene_path: str, config: ValidateConfig = ValidateConfig(), progress: Progress | None = None) -> FitRun:
    """Load the scene, get its reference and fit its materials (no correspondence check, no report)."""
    scene = load(scene_path, config.scene)
    if config.reference.spp == "auto":
        return auto_reference(scene, config, progress=progress)[2]
    ref, integrator = reference_for(scene, config.reference, progress)
    return fit_scene(scene, ref, integrator, config, progress=progress)


def validate(scene_path: str, out: str | None = None, config: ValidateConfig = ValidateConfig(),
             progress: Progress | None = None, command: str | None = None, up: str | None = None
             ) -> ValidationResult:
    """Validate one scene into folder `out` (default reports/<scene name>): reference, correspondence check, fits,
    departure analysis, reports and fit.json. When `out` already holds the results of the same inputs (run key)
    and config.report.force is False, they are reused as they are. The folder is published whole or not at all.
    command: what to record as the command that made the report (the CLI passes its argv); up: the index one level
    up that the scene's index links (validate_many's)."""
    label = scene_label(scene_path)
    out = out or os.path.join("reports", label)
    key = run_key(scene_path, config)
    done = None if config.report.force else up_to_date(out, key)
    if done is not None:
        return ValidationResult(scene_path=scene_path, label=label, out=out, document=done, reused=True)
    t_all = time.perf_counter()
    clock.reset()
    scene = load(scene_path, config.scene)
    check_output(os.path.join(out, "fit.json"))
    timings = {}
    m = _measure(scene, config, label, timings, progress)
    log.info("analysis and reports")
    made_by = provenance(command or f"phongval.pipeline.validate({scene_path!r}, {out!r}, {config!r})")
    # every report file is written into a staging folder inside `out` and published only when all of them are
    # complete (fit.json last), so a failure or an interrupt leaves `out` as it was: no half-written report
    with Staged(out) as stage:
        doc, departures = _write_folder(stage, out, scene_path, label, key, config, m, timings, made_by, progress,
                                        t_all, up)
        publish(stage, out)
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
        r = validate(path, os.path.join(out, label), config, progress, command, up="../index.html")
        results.append(r)
        for e in r.index_entries:
            entries.append({**e, **{k: f"{label}/{e[k]}" if e.get(k) else None for k in ("page", "md", "thumb")}})
    write_index(out, entries)
    return results, os.path.join(out, "index.html")
