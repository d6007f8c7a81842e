"""validate benchmark: `phongval validate` on the default scene twice, as a user runs it (a fresh process each time),
first with an empty reference cache, then with the cache warm.

Runs: (1) an empty reference cache, (2) the same validate again (the report folder holds the results of the same
inputs, so they are reused), (3) a new report folder with the reference cache warm (fits and report redone). Prints
each run's wall time, the split of (1) and (3) into reference, correspondence, ray cast (basis), fit optimum,
posterior and report (from fit.json), phongval's own share (all but Mitsuba's rendering) and the ratios to (1).

    bash tools/env.sh python benchmarks/bench_validate.py [--scene SCENE.xml]

Targets (issue 5): phongval's share at most 25% of the total; the second run at most 10% of the first.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def run(scene: str, out: str, cache: str) -> tuple[float, dict]:
    env = {**os.environ, "PHONGVAL_CACHE": cache}
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "phongval", "validate", scene, "--out", out], capture_output=True,
                       text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(r.stderr)
    return wall, json.load(open(os.path.join(out, "fit.json")))


def split(doc: dict) -> dict:
    t = doc["timings"]
    mats = doc["materials"].values()
    fit_opt = sum(m["timings"]["statistics_s"] + m["timings"]["optimum_s"] for m in mats)
    post = sum(m["timings"]["posterior_s"] for m in mats)
    basis = max((m["timings"].get("basis_s", 0.0) for m in mats), default=0.0)
    rest = t["raycast_and_fit_s"] - fit_opt - post - basis
    return {"reference": t["reference_s"], "correspondence": t["correspondence_s"], "ray cast (basis)": basis,
            "fit optimum": fit_opt, "posterior": post, "fit other": rest, "analysis and report": t["analysis_and_report_s"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=os.path.join(ROOT, "reference_scenes", "plastic_and_clay_room.xml"))
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="phongval-bench-validate-")
    cache = os.path.join(tmp, "cache")
    wall1, doc1 = run(args.scene, os.path.join(tmp, "r1"), cache)
    wall2, _ = run(args.scene, os.path.join(tmp, "r1"), cache)  # the same validate again: results reused
    wall3, doc3 = run(args.scene, os.path.join(tmp, "r3"), cache)  # a new folder: only the reference cache helps
    s1, s3 = split(doc1), split(doc3)
    print(f"scene {os.path.basename(args.scene)}; reference {doc1['reference']['spp']} spp "
          f"({doc1['reference']['integrator']}), {doc1['reference']['variant']}"
          + (f"; spp auto: {doc1['spp_auto']['rule']}" if doc1.get("spp_auto") else ""))
    print(f"{'stage':24s} {'first run s':>12s} {'new folder s':>13s}")
    for k in s1:
        print(f"{k:24s} {s1[k]:12.2f} {s3[k]:13.2f}")
    print(f"{'process wall time':24s} {wall1:12.2f} {wall3:13.2f}")
    # Mitsuba's rendering: the reference's mi.render calls and the correspondence check's AOV pass
    auto = doc1.get("spp_auto")
    ref_render = (sum(st["render_seconds"] for st in auto["stages"]) if auto
                  else doc1["reference"].get("render_seconds", s1["reference"]))
    render = ref_render + doc1["correspondence"].get("render_seconds", 0)
    share = (wall1 - render) / wall1
    print(f"the same validate again (up to date): {wall2:.2f} s")
    print(f"phongval's share of the first run (all but Mitsuba's {render:.2f} s of rendering): {100 * share:.0f}% "
          f"(target <= 25%); second / first run: {wall2 / wall1:.3f} (target <= 0.10); a new folder with the "
          f"reference cached: {wall3 / wall1:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
