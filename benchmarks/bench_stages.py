"""Stage benchmark (issue 22 item 1): Mitsuba's render seconds against phongval's own seconds, per stage, on the
default scene, the public Cornell box, its envmap variant and a textured Cornell box, each at its bundled size
(and spp, or what `--spp auto` settles at) and at 96x72 64 spp, with the same runs at an earlier commit (`--before`)
in the same invocation.

Each run is a fresh `python -m phongval validate` process with an empty reference cache and an empty report folder,
one process at a time (the machine has two cores: run nothing else beside it). From the run's fit.json:
Mitsuba = `timings.reference_s` (every reference render, scene loads included); import = the process's wall time
less `timings.total_s` (Python, Mitsuba, drjit, numba and the rest imported before validate starts); own = wall -
Mitsuba; the stages are `timings.stages` (phongval.clock). The earlier commit has no stage clock: its own seconds
are split into correspondence, "cast and fits" and "analysis and report". Printed per configuration: the median
and [min, max] over --repeat runs, own / Mitsuba, and the ratio of the medians to the earlier commit's.

The earlier commit runs from a git worktree with its own virtual environment (its tools/env.sh, built once into
~/.cache/phongval-bench/; its pins differ from today's). The textured scene is cornell_box.xml with the floor's
reflectance a checkerboard, written next to the original so its relative paths hold.

    bash tools/env.sh python benchmarks/bench_stages.py [--before COMMIT] [--repeat 3] [--only NAME ...]
    bash tools/env.sh python benchmarks/bench_stages.py --sweep     # every bundled scene once at 96x72 64 spp
    bash tools/env.sh python benchmarks/bench_stages.py --only default --cold-numba   # numba's first compile

Targets: default scene (bundled) total <= 40 s and own <= 12 s; at 96x72 64 spp own <= 8 s; at the bundled size
own <= Mitsuba.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from phongval.clock import STAGES  # noqa: E402

SCENES = {
    "default": "reference_scenes/plastic_and_clay_room.xml",
    "cornell_box": "reference_scenes/public/cornell_box.xml",
    "cornell_box_envmap": "reference_scenes/public/cornell_box_envmap.xml",
    "cornell_box_textured": "reference_scenes/public/.bench_cornell_box_textured.xml",
}
SMALL = ["--resolution", "96x72", "--spp", "64"]
CHECKER = ('<texture type="checkerboard" name="reflectance"><rgb name="color0" value="0.2, 0.25, 0.7"/>'
           '<rgb name="color1" value="0.8, 0.75, 0.3"/><transform name="to_uv"><scale x="6" y="6"/>'
           '</transform></texture>')
OLD_STAGES = ("correspondence", "cast and fits", "analysis and report")


def textured_scene(root: str) -> str:
    """cornell_box.xml with the floor a diffuse checkerboard, beside the original (its relative paths hold)."""
    src = open(os.path.join(root, SCENES["cornell_box"])).read()
    start = src.index('<ref id="white"/>', src.index('id="floor"'))
    floor = f'<bsdf type="diffuse" id="floor_checker">{CHECKER}</bsdf>'
    out = os.path.join(root, SCENES["cornell_box_textured"])
    with open(out, "w") as fh:
        fh.write(src[:start] + floor + src[start + len('<ref id="white"/>'):])
    return out


def before_tree(commit: str) -> tuple[str, str]:
    """(worktree, python) of `commit`, with the virtual environment its own tools/env.sh builds."""
    base = os.path.join(os.path.expanduser("~"), ".cache", "phongval-bench", commit[:12])
    if not os.path.isdir(os.path.join(base, "phongval")):
        os.makedirs(os.path.dirname(base), exist_ok=True)
        subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", "-f", base, commit], check=True,
                       capture_output=True)
    py = os.path.join(base, ".venv", "bin", "python")
    subprocess.run(["bash", os.path.join(base, "tools", "env.sh"), "true"], check=True, cwd=base)
    return base, py


def run_once(tree: str, python: str, scene: str, extra: list[str], cold_numba: bool = False) -> dict:
    """One validate in a fresh process with empty caches; its wall, Mitsuba, import, own and stage seconds.
    cold_numba: with an empty numba cache as well (NUMBA_CACHE_DIR a new folder), as a fresh clone's first run
    compiles every kernel it calls."""
    tmp = tempfile.mkdtemp(prefix="phongval-bench-stages-")
    out = os.path.join(tmp, "report")
    env = {**os.environ, "PHONGVAL_CACHE": os.path.join(tmp, "cache")}
    if cold_numba:
        env["NUMBA_CACHE_DIR"] = os.path.join(tmp, "numba")
    cmd = [python, "-m", "phongval", "validate", os.path.join(tree, scene), "--out", out,
           "--cache-dir", os.path.join(tmp, "cache"), *extra]
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    wall = time.perf_counter() - t
    if r.returncode not in (0, 1):  # 1: some material departs beyond the noise, a result
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-3000:]}")
    doc = json.load(open(os.path.join(out, "fit.json")))
    shutil.rmtree(tmp, ignore_errors=True)
    t = doc["timings"]
    rec = {"wall": wall, "mitsuba": t["reference_s"], "import": wall - t["total_s"], "own": wall - t["reference_s"],
           "spp": doc["reference"]["spp"]}
    if "stages" in t:
        rec.update(t["stages"])
    else:
        rec.update({"correspondence": t["correspondence_s"], "cast and fits": t["raycast_and_fit_s"],
                    "analysis and report": t["analysis_and_report_s"]})
    return rec


def summary(runs: list[dict], key: str) -> tuple[float, float, float]:
    vals = [r.get(key, 0.0) for r in runs]
    return statistics.median(vals), min(vals), max(vals)


def fmt(runs: list[dict], key: str) -> str:
    m, lo, hi = summary(runs, key)
    return f"{m:7.2f} [{lo:.2f}, {hi:.2f}]"


def report(name: str, runs: dict[str, list[dict]]) -> None:
    now, old = runs["now"], runs.get("before")
    print(f"\n## {name}: spp {sorted({r['spp'] for r in now})} now"
          + (f", {sorted({r['spp'] for r in old})} before" if old else ""))
    print(f"{'seconds':24s} {'now: median [min, max]':>26s}" + (f" {'before':>26s}  now/before" if old else ""))
    keys = ["wall", "mitsuba", "own", "import", *[s for s in STAGES if any(s in r for r in now)]]
    if old:
        keys += [s for s in OLD_STAGES if s not in keys and any(s in r for r in old)]
    for k in keys:
        line = f"{k:24s} " + (fmt(now, k) if any(k in r for r in now) else f"{'':>26s}")
        if old:
            if any(k in r for r in old):
                ratio = summary(now, k)[0] / summary(old, k)[0] if summary(old, k)[0] > 0 and any(
                    k in r for r in now) else float("nan")
                line += f" {fmt(old, k)}  " + ("" if ratio != ratio else f"{ratio:.2f}x")
        print(line)
    m_own, m_mi = summary(now, "own")[0], summary(now, "mitsuba")[0]
    print(f"own / Mitsuba (medians): {m_own / m_mi:.2f}x now" + (
        f", {summary(old, 'own')[0] / summary(old, 'mitsuba')[0]:.2f}x before" if old else ""))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=None, help="an earlier commit to measure in the same run (e.g. a4aa673)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=None, help=f"configurations, of {list(SCENES)} x bundled/small")
    ap.add_argument("--sweep", action="store_true", help="every scene in reference_scenes/ once at 96x72 64 spp")
    ap.add_argument("--cold-numba", action="store_true",
                    help="also run each configuration with an empty numba cache (a fresh clone's first run)")
    args = ap.parse_args(argv)
    if args.sweep:
        scenes = sorted(glob.glob(os.path.join(ROOT, "reference_scenes", "*.xml"))
                        + glob.glob(os.path.join(ROOT, "reference_scenes", "public", "*.xml"))
                        + [os.path.join(ROOT, "reference_scenes", "public", "cornell_box_forms", "scene.xml")])
        print(f"{'scene':40s} {'mitsuba s':>9s} {'own s':>7s} {'import s':>8s}  slowest stages")
        worst = 0.0
        for s in scenes:
            r = run_once(ROOT, sys.executable, os.path.relpath(s, ROOT), SMALL)
            top = sorted(((r[k], k) for k in STAGES if k in r), reverse=True)[:3]
            worst = max(worst, r["own"])
            print(f"{os.path.relpath(s, ROOT):40s} {r['mitsuba']:9.2f} {r['own']:7.2f} {r['import']:8.2f}  "
                  + ", ".join(f"{k} {v:.2f}" for v, k in top), flush=True)
        print(f"largest own: {worst:.2f} s (target <= 8 s)")
        return 0
    trees = {"now": (ROOT, sys.executable)}
    if args.before:
        trees["before"] = before_tree(args.before)
    for tree, _ in trees.values():
        textured_scene(tree)
    configs = [(n, size) for n in SCENES for size in ("bundled", "96x72 64spp")]
    if args.only:
        configs = [c for c in configs if c[0] in args.only or f"{c[0]}:{c[1]}" in args.only]
    try:
        for name, size in configs:
            runs = {k: [] for k in trees}
            for i in range(args.repeat):  # alternate the commits, so both see the same load
                for k, (tree, py) in trees.items():
                    runs[k].append(run_once(tree, py, SCENES[name], SMALL if size != "bundled" else []))
                    r = runs[k][-1]
                    print(f"  {name} {size} {k} run {i + 1}: wall {r['wall']:.1f} s, Mitsuba {r['mitsuba']:.1f} s, "
                          f"own {r['own']:.1f} s", file=sys.stderr, flush=True)
            report(f"{name}, {size}", runs)
            if args.cold_numba:
                for k, (tree, py) in trees.items():
                    cold = [run_once(tree, py, SCENES[name], SMALL if size != "bundled" else [], True)
                            for _ in range(args.repeat)]
                    m, lo, hi = summary(cold, "own")
                    print(f"{k}: empty numba cache (a fresh clone's first run): own {m:.2f} [{lo:.2f}, {hi:.2f}] s, "
                          f"compiling adds {m - summary(runs[k], 'own')[0]:.2f} s to the warm median")
            sys.stdout.flush()
    finally:
        for tree, _ in trees.values():
            p = os.path.join(tree, SCENES["cornell_box_textured"])
            if os.path.exists(p):
                os.remove(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
