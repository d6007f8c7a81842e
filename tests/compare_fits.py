"""Behaviour check for refactors: validate every bundled scene with small, fixed settings (and three with --spp auto),
then compare two such runs' fit.json files, equal apart from timings, run keys, file lists and the schema version.

    python tests/compare_fits.py run OUT [--cache DIR]      # validate reference_scenes/ (extreme/, public/ too)
    python tests/compare_fits.py diff BEFORE AFTER          # exit 1 on any difference, listing each

The run uses `python -m phongval` of whatever phongval PYTHONPATH selects, so the same script measures the tree
before a change (a git worktree of the old commit) and after it. Give both runs the same --cache, and run the
"before" side twice, comparing the second: a reference read from the cache is float32 EXR, while a freshly
rendered one is not yet rounded, so only two cache-hit runs see the same bytes. Everything downstream is
deterministic (fixed seeds).
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SETTINGS = ["--resolution", "48x36", "--spp", "32", "--batches", "8", "--walkers", "16", "--steps", "1000"]
IGNORED = {"timings", "run_key", "files", "summary", "seconds", "render_seconds", "cache", "batches_cached",
           "basis_s", "provenance", "log", "schema", "cache_path", "reference_seconds", "final_seconds"}
AUTO_SCENES = ("plastic_and_clay_room.xml", "conductor_copper_directional.xml", "diffuse_spot.xml")
AUTO_SETTINGS = ["--resolution", "48x36", "--spp", "auto", "--max-spp", "256", "--walkers", "16", "--steps", "1000"]
REL_TOL = 1e-9  # floating-point values equal to this relative tolerance (the same operations, possibly reordered)


def scenes() -> list[tuple[str, str, list[str]]]:
    """(label, scene path, settings) of every run."""
    here = os.path.join(ROOT, "reference_scenes")
    paths = sorted(glob.glob(os.path.join(here, "*.xml")) + glob.glob(os.path.join(here, "extreme", "*.xml"))
                   + glob.glob(os.path.join(here, "public", "*.xml"))
                   + [os.path.join(here, "public", "cornell_box_forms", "scene.xml")])
    runs = [(os.path.relpath(p, here)[:-4].replace(os.sep, "_"), p, SETTINGS) for p in paths]
    return runs + [(f"auto_{s[:-4]}", os.path.join(here, s), AUTO_SETTINGS) for s in AUTO_SCENES]


def run(out: str, cache: str) -> int:
    failed = 0
    for label, path, settings in scenes():
        dest = os.path.join(out, label)
        cmd = [sys.executable, "-m", "phongval", "validate", path, "--out", dest, "--cache-dir", cache, "--force",
               *settings]
        r = subprocess.run(cmd, capture_output=True, text=True)
        status = "ok" if r.returncode == 0 else f"exit {r.returncode}"
        failed += r.returncode not in (0, 1)
        with open(os.path.join(out, f"{label}.log"), "w") as fh:
            fh.write(r.stdout + r.stderr)
        print(f"{label}: {status}", flush=True)
    return 1 if failed else 0


def _diff(a, b, where: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in IGNORED or k.endswith("_s"):
                continue
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'after' if k in b else 'before'}")
                continue
            _diff(a[k], b[k], f"{where}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: length {len(a)} != {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, f"{where}[{i}]", out)
    elif isinstance(a, float) and isinstance(b, (int, float)) or isinstance(b, float) and isinstance(a, (int, float)):
        if not (a == b or (math.isnan(a) and math.isnan(b))
                or abs(a - b) <= REL_TOL * max(abs(a), abs(b))):
            out.append(f"{where}: {a!r} != {b!r}")
    elif a != b:
        out.append(f"{where}: {a!r} != {b!r}")


def diff(before: str, after: str) -> int:
    problems = []
    for label, _, _ in scenes():
        docs = []
        for d in (before, after):
            try:
                with open(os.path.join(d, label, "fit.json")) as fh:
                    docs.append(json.load(fh))
            except OSError:
                docs.append(None)
        if docs[0] is None or docs[1] is None:
            if docs[0] is not docs[1]:
                problems.append(f"{label}: fit.json only in {'after' if docs[0] is None else 'before'}")
            continue
        found: list[str] = []
        _diff(docs[0], docs[1], label, found)
        problems += found
        print(f"{label}: {'equal' if not found else f'{len(found)} differences'}")
    for p in problems:
        print("  " + p)
    print(f"{len(problems)} differences")
    return 1 if problems else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out")
    r.add_argument("--cache", default=os.path.join(ROOT, ".compare-cache"))
    d = sub.add_parser("diff")
    d.add_argument("before")
    d.add_argument("after")
    a = ap.parse_args()
    return run(a.out, a.cache) if a.cmd == "run" else diff(a.before, a.after)


if __name__ == "__main__":
    sys.exit(main())
