"""The two kinds of task a worker runs: a reference task (one Mitsuba reference into the shared store) and a fit
task (validate on one job, its report in the job's folder, committed by result.json)."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
import traceback
import warnings

from ..errors import PhongvalError
from ..fitting.params import FittedPhong
from ..imageio import atomic_path
from ..pipeline.reuse import run_key
from ..pipeline.stages import load, reference_for
from ..pipeline.validate import validate
from ..scene.files import file_digest, referenced_files
from .manifest import Job

log = logging.getLogger("phongval")


# --------------------------------------------------------------------------------------------------- tasks
def log_failure(log: "_JobLog", exc: BaseException) -> None:
    """A phongval error is the user's to fix and its one line says it all; anything else is a bug in phongval
    (or a library), so the job's log keeps its traceback."""
    if not isinstance(exc, PhongvalError):
        log.lines.append("".join(traceback.format_exception(exc)).rstrip("\n"))


def one_line(exc: BaseException) -> str:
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
def job_log():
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
    with job_log() as log:
        try:
            scene = load(job.scene, config.scene)
            ref, _ = reference_for(scene, config.reference)
        except Exception as exc:  # noqa: BLE001 - a failing job is recorded, never fatal to the batch
            log_failure(log, exc)
            return {"error": one_line(exc), "seconds": time.perf_counter() - t0, "log": log.text(),
                    "pid": os.getpid()}
    m = ref.meta
    return {"key": m["key"], "rendered": m.get("cache") != "hit", "render_seconds": m.get("render_seconds"),
            "seconds": time.perf_counter() - t0, "log": log.text(), "pid": os.getpid()}


def job_dir(out: str, job: Job) -> str:
    return os.path.join(out, "jobs", job.slug)


def job_key(job: Job, store: str, variant: str | None) -> str:
    return run_key(job.scene, job.config(store, variant))


def fit_task(job: Job, ref: dict, out: str, store: str, variant: str | None, force: bool = False) -> dict:
    """Validate one job into out/jobs/<slug>/ (reference from the store) and publish its result.json."""
    t0 = time.perf_counter()
    folder = job_dir(out, job)
    result = {"job": job.slug, "index": job.index, "reference": {k: ref.get(k) for k in ("key", "rendered",
                                                                                             "render_seconds",
                                                                                             "seconds", "error")}}
    log = ref.get("log", "")
    if ref.get("error"):
        result.update(status="error", error=ref["error"], key=None)
    else:
        with job_log() as buf:
            try:
                validate(job.scene, folder, job.config(store, variant, force))
                # as stored: a rerun reads the same fit.json back, so the table is the same whether a job ran now
                # or was resumed (the in-memory document holds numpy scalars, whose reprs differ)
                with open(os.path.join(folder, "fit.json")) as fh:
                    doc = json.load(fh)
                # the run key validate computed and stored: the job key a rerun compares
                result.update(status="ok", error=None, key=doc["run_key"], fit=job_summary(doc))
            except Exception as exc:  # noqa: BLE001 - a failing job is recorded, never fatal to the batch
                log_failure(buf, exc)
                result.update(status="error", error=one_line(exc), key=None)
        log += buf.text()
    result["seconds"] = time.perf_counter() - t0
    result["log"] = log
    result["pid"] = os.getpid()
    os.makedirs(folder, exist_ok=True)
    with atomic_path(os.path.join(folder, "result.json")) as tmp:
        with open(tmp, "w") as fh:
            json.dump(result, fh, indent=1, default=float)
    return result


def job_summary(doc: dict) -> dict:
    """What the table needs from a validate fit.json."""
    mats = {}
    for name, f in doc["materials"].items():
        post, c = f.get("posterior") or {}, f["chi2"]
        p = FittedPhong.from_dict(f["optimum"], f["model"], post, where=f"materials.{name}.optimum")
        n = p.intervals.get("n")
        mats[name] = {"model": p.model, **p.to_dict(), "n_median": n.median if n else None,
                      "n_ci68": list(n.ci68) if n else None, "reduced_chi2": c["reduced_chi2"],
                      "reduced_chi2_noise_only": c["reduced_chi2_noise_only"], "pixels": f["pixels"],
                      "converged": f["diagnostics"].get("converged"), "ess": f["diagnostics"].get("ess"),
                      "metrics": f["departure"]["metrics"], "page": f"{name.replace(os.sep, '_')}.html",
                      "md": f"{name.replace(os.sep, '_')}.md"}
    return {"integrator": doc["integrator"], "materials": mats, "not_fitted": doc.get("not_fitted", {}),
            "correspondence_passed": doc["correspondence"]["passed"], "timings": doc["timings"],
            "reference_key": doc["reference"].get("key"), "render_seconds": doc["reference"].get("render_seconds")}


def file_bytes_digest(path: str) -> str:
    return file_digest(referenced_files(path)) if os.path.isfile(path) else path


def worker_status(dask_worker) -> tuple[int, list[str]]:
    """(pid, keys of the tasks executing now) of a worker: for `client.run(worker_status)`."""
    return os.getpid(), sorted(str(ts.key) for ts in dask_worker.state.executing)
