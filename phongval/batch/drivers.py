"""Running a batch: the serial and the Dask drivers, resume from the jobs already done, the results gathered."""

from __future__ import annotations

import json
import logging
import os
import time
import uuid

from .._mitsuba import choose_variant
from ..errors import InputError
from ..imageio import check_output
from ..plots.sweeps import write_sweep_plots
from ..reference.cache import default_cache_dir
from .jobs import file_bytes_digest, fit_task, job_dir, job_key, one_line, reference_task
from .manifest import Job, Manifest, load_manifest, write_variants
from .tables import table_rows, write_batch_index, write_tables

log = logging.getLogger("phongval")


# --------------------------------------------------------------------------------------------------- driver
def _say(text: str) -> None:
    log.info("batch: %s", text)


def _load_done(out: str, job: Job, key: str) -> dict | None:
    try:
        with open(os.path.join(job_dir(out, job), "result.json")) as fh:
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
    rows = table_rows(manifest, results)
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
            rec = {"error": f"the task failed on the cluster: {one_line(exc)}", "seconds": None}
            if kind == "fit":
                rec = {"job": job.slug, "index": job.index, "status": "error", "error": rec["error"],
                       "reference": ref_records.get(rid, {}), "seconds": None}
        if kind == "reference":
            ref_records[rid] = rec
        else:
            results[job.slug] = rec
        report(kind, job, rec)
    return results
