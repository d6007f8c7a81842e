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

- `manifest`: the manifest and its jobs; `jobs`: the two tasks; `tables`: the table and the index;
  `drivers`: serial and Dask runs, resume.
"""

from .drivers import run_batch
from .jobs import fit_task, reference_task, worker_status
from .manifest import Job, load_manifest, write_variants
from .tables import COLUMNS, TIMING_COLUMNS, read_results_csv

__all__ = ["Job", "load_manifest", "run_batch", "reference_task", "fit_task", "COLUMNS", "TIMING_COLUMNS",
           "read_results_csv", "write_variants", "worker_status"]
