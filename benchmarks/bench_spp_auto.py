"""--spp auto against a fixed reference: the first-run wall time of `phongval validate` (a fresh process, an empty
reference cache each) with `--spp auto` and with `--spp 2048` in the same run, on the default scene and on a
rough-plastic scene, with the spp auto chose, the rule that stopped it, each material's model and optimum in both
runs, and whether the auto optimum lies inside the fixed run's 68% interval.

    bash tools/env.sh python benchmarks/bench_spp_auto.py [--fixed-spp 2048] [--scene A.xml --scene B.xml]

Target (issue 16): at least 3x faster on the default scene with the same conclusions.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = [os.path.join(ROOT, "reference_scenes", "plastic_and_clay_room.xml"),
          os.path.join(ROOT, "reference_scenes", "roughplastic_sphere_spot.xml")]


def validate(scene: str, out: str, cache: str, spp: str) -> tuple[float, dict]:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "phongval", "validate", scene, "--out", out, "--spp", spp,
                        "--cache-dir", cache], capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    if r.returncode not in (0, 1):
        raise SystemExit(r.stderr)
    with open(os.path.join(out, "fit.json")) as fh:
        return wall, json.load(fh)


def inside(auto: dict, fixed: dict) -> str:
    """Which of K_D, K_S (green) and n of the auto optimum lie in the fixed run's 68% interval."""
    out = []
    for key, post in (("k_d", "k_d.g"), ("k_s", "k_s.g"), ("n", "n")):
        p = (fixed.get("posterior") or {}).get(post)
        v = auto["optimum"][key]
        v = v[1] if isinstance(v, list) else v
        if p is None or v is None:
            continue
        lo, hi = p["ci68"]
        out.append(f"{key} {'in' if lo <= v <= hi else 'OUT'}")
    return ", ".join(out) or "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", action="append", default=None)
    ap.add_argument("--fixed-spp", default="2048")
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="phongval-bench-spp-auto-")
    for scene in args.scene or SCENES:
        label = os.path.splitext(os.path.basename(scene))[0]
        wa, da = validate(scene, os.path.join(tmp, label, "auto"), os.path.join(tmp, label, "cache-auto"), "auto")
        wf, df = validate(scene, os.path.join(tmp, label, "fixed"), os.path.join(tmp, label, "cache-fixed"),
                          args.fixed_spp)
        rec = da["spp_auto"]
        print(f"{label}: --spp auto {wa:.1f} s (stopped at {rec['spp']} spp: {rec['rule']}), --spp "
              f"{args.fixed_spp} {wf:.1f} s: {wf / wa:.2f}x faster")
        print("  doublings: " + ", ".join(f"{st['spp']} spp {st['seconds']:.1f} s" for st in rec["stages"])
              + f"; the final posteriors and family {rec['stages'][-1].get('final_seconds', 0.0):.1f} s; Mitsuba "
              f"{sum(st['render_seconds'] for st in rec['stages']):.1f} s in all")
        # the bound: both runs do the work after the reference, so a run whose reference cost nothing would take
        # at least that long (fit.json's timings of the fixed run: its stages, wall time outside them aside)
        t = df["timings"]
        after = t["correspondence_s"] + t["raycast_and_fit_s"] + t["analysis_and_report_s"]
        print(f"  fixed run: reference {t['reference_s']:.1f} s (Mitsuba {df['reference']['render_seconds']:.1f} s),"
              f" correspondence, fits and report {after:.1f} s of {wf:.1f} s: a free reference would make it at"
              f" most {wf / after:.2f}x faster")
        for name, a in da["materials"].items():
            f = df["materials"].get(name)
            if f is None:
                print(f"  {name}: not fitted in the fixed run")
                continue
            settled = next((st["materials"][name]["settled"] for st in rec["stages"]
                            if st["materials"].get(name, {}).get("settled")), None)
            print(f"  {name}: model {a['model']} (fixed {f['model']}); K_D {a['optimum']['k_d'][1]:.4g} "
                  f"(fixed {f['optimum']['k_d'][1]:.4g}); {inside(a, f)}; settled: {settled or 'at the cap'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
