"""batch benchmark: `phongval batch` on a manifest of >= 16 jobs, serial against an embedded LocalCluster, as a user
runs it (a fresh process each time, an empty reference store each time, so every reference is rendered).

Prints both wall times and the speed-up, the per-task times of the cluster run (reference renders and fits: median,
max, sum), and an estimate of the wall time for W = 1, 2, 4, 8, 16 workers from them:

    T(W) ~ O + max(S / W, C)        (at best: the work spread evenly, or the longest job's chain)
    T(W) <= O + S / W + C           (Graham's bound for any greedy schedule)

with S the summed task time, C the longest reference + fit chain, and O the measured fixed overhead (process and
cluster start, imports, scheduling: the cluster run's wall time minus max(S / W, C) at its own W). It assumes one core
per worker and a store whose I/O is not the bottleneck.

    bash tools/env.sh python benchmarks/bench_batch.py [--manifest reference_scenes/batch_example.toml] [--workers 2]
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def run(manifest: str, out: str, store: str, *mode: str) -> float:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "phongval", "batch", manifest, "--out", out, "--store", store, *mode],
                       capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(r.stderr[-4000:])
    return wall


def task_times(out: str) -> tuple[list[float], list[float], list[float]]:
    """(reference task seconds, fit task seconds, reference + fit per job) from the jobs' result.json."""
    refs, fits, chains = [], [], []
    for p in sorted(glob.glob(os.path.join(out, "jobs", "*", "result.json"))):
        r = json.load(open(p))
        ref_s, fit_s = r["reference"]["seconds"] or 0.0, r["seconds"] or 0.0
        refs.append(ref_s)  # every job of these manifests has its own reference
        fits.append(fit_s)
        chains.append(ref_s + fit_s)
    return refs, fits, chains


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--manifest", default=os.path.join(ROOT, "reference_scenes", "batch_example.toml"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="phongval-bench-batch-")
    serial = run(args.manifest, os.path.join(tmp, "serial"), os.path.join(tmp, "store-serial"), "--serial")
    cluster = run(args.manifest, os.path.join(tmp, "cluster"), os.path.join(tmp, "store-cluster"), "--workers",
                  str(args.workers))
    a = list(csv.reader(open(os.path.join(tmp, "serial", "results.csv"))))
    b = list(csv.reader(open(os.path.join(tmp, "cluster", "results.csv"))))
    keep = [i for i, c in enumerate(a[0]) if c not in ("render_s", "reference_task_s", "fit_task_s")]
    same = [[r[i] for i in keep] for r in a] == [[r[i] for i in keep] for r in b]
    refs, fits, chains = task_times(os.path.join(tmp, "cluster"))
    s_refs, s_fits, _ = task_times(os.path.join(tmp, "serial"))
    jobs = len(fits)
    S = sum(refs) + sum(fits)
    C = max(chains)
    W0 = args.workers
    O = cluster - max(S / W0, C)
    print(f"manifest {os.path.relpath(args.manifest, ROOT)}: {jobs} jobs, {len(a) - 1} table rows; "
          f"{os.cpu_count()} cores")
    print(f"serial (--serial, one process):        {serial:7.1f} s")
    print(f"LocalCluster, {W0} worker processes:     {cluster:7.1f} s")
    print(f"speed-up: {serial / cluster:.2f}x; tables identical apart from wall times: {same}")
    print(f"{'task (cluster run)':22s} {'count':>5s} {'median s':>9s} {'max s':>7s} {'sum s':>7s}")
    for name, t in (("reference render", refs), ("fit (validate)", fits)):
        print(f"{name:22s} {len(t):5d} {np.median(t):9.2f} {max(t):7.2f} {sum(t):7.1f}")
    print(f"serial run's tasks: reference median {np.median(s_refs):.2f} s, fit median {np.median(s_fits):.2f} s, "
          f"sum {sum(s_refs) + sum(s_fits):.1f} s")
    print(f"total work S = {S:.1f} s, longest job chain C = {C:.1f} s, fixed overhead O = {O:.1f} s "
          f"(cluster wall - max(S/{W0}, C))")
    print("estimated wall time, one core per worker: W " + ", ".join(
        f"{w}: {O + max(S / w, C):.1f} s (<= {O + S / w + C:.1f})" for w in (1, 2, 4, 8, 16)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
