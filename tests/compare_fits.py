"""Behaviour check for refactors: validate every bundled scene with small, fixed settings (and three with --spp auto),
then compare two such runs' fit.json files, equal apart from timings, run keys, file lists and the schema version.

    python tests/compare_fits.py run OUT [--cache DIR] [--only L1,L2] [--extra ARGS]  # validate reference_scenes/
                                                            # (extreme/, public/ too)
    python tests/compare_fits.py diff BEFORE AFTER          # exit 1 on any difference, listing each
    python tests/compare_fits.py adopt OLD_CACHE NEW_CACHE   # an earlier format's references, under today's keys
    python tests/compare_fits.py answers BEFORE AFTER [--old-weights DIR]  # exit 1 where a model or an optimum
                                                            # left the earlier 68% interval, listing each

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


def run(out: str, cache: str, only: list[str] | None = None, extra: list[str] = ()) -> int:
    """Validate each run's scene into OUT/label (only the labels in `only` where given), with `extra` arguments
    appended to its settings (for instance --weights model, to reproduce a moved answer with the weights
    of a4aa673, where issue 22 started)."""
    failed = 0
    for label, path, settings in scenes():
        if only and label not in only:
            continue
        dest = os.path.join(out, label)
        cmd = [sys.executable, "-m", "phongval", "validate", path, "--out", dest, "--cache-dir", cache, "--force",
               *settings, *extra]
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


PHONG = ("k_a", "k_d", "k_s", "n")  # the answers a user takes; sigma_model is the noise model, not an answer


def _optimum_value(optimum: dict, key: str) -> float | None:
    """The optimum of posterior key `key` ("k_d.g", "log10_n", "n"), or None where the optimum has no such term."""
    name, _, ch = key.partition(".")
    if name == "log10_n":
        return math.log10(optimum["n"]) if optimum.get("n") else None
    v = optimum.get(name)
    if v is None:
        return None
    return float(v["rgb".index(ch)]) if ch else float(v)


def moved(before: dict, after: dict) -> list[tuple[str, str, str]]:
    """Where `after`'s answers leave `before`'s: (material, key, what) per material fitted in both with a different
    model (key "model"), or per optimum of a Phong term (PHONG; n as its posterior's parameter, log10 n) outside
    `before`'s 68% interval, `what` giving the value, the interval, the distance from its centre in half-widths and
    the relative change against the earlier optimum."""
    out = []
    for name, b in sorted(before.get("materials", {}).items()):
        a = after.get("materials", {}).get(name)
        if a is None:
            out.append((name, "model", "fitted before, not after"))
            continue
        if a.get("model") != b.get("model"):
            out.append((name, "model", f"{b.get('model')} -> {a.get('model')}"))
            continue
        for key, post in sorted((b.get("posterior") or {}).items()):
            if key.partition(".")[0] not in PHONG + ("log10_n",) or not post.get("ci68"):
                continue
            if key == "n" and "log10_n" in b["posterior"]:
                continue  # the same interval as log10_n's, the posterior's parameter
            x = _optimum_value(a.get("optimum") or {}, key)
            x0 = _optimum_value(b.get("optimum") or {}, key)
            lo, hi = post["ci68"]
            if x is not None and not lo <= x <= hi:
                half = (hi - lo) / 2
                rel = f", {x / x0 - 1:+.2%} from {x0:.6g}" if x0 else ""
                out.append((name, key, f"{x:.6g} outside [{lo:.6g}, {hi:.6g}] "
                                       f"({(x - (lo + hi) / 2) / half:+.2f} half-widths{rel})"))
    return out


def _fit_json(folder: str, label: str) -> dict | None:
    try:
        with open(os.path.join(folder, label, "fit.json")) as fh:
            return json.load(fh)
    except OSError:
        return None


def answers(before: str, after: str, old_weights: str | None = None) -> int:
    """Print, per run, whether every material keeps its model and every optimum stays inside the earlier 68%
    interval (issue 22 item 6), and list each that does not. With `old_weights` (a run of the same tree with
    --weights model, the validate default at a4aa673), each moved answer is marked by whether that run keeps it:
    "weights" where the old weights bring it back inside the interval (the weights are the cause), "not the
    weights" where it moves there too. Exit 1 if any moved."""
    problems = []
    for label, _, _ in scenes():
        docs = [_fit_json(before, label), _fit_json(after, label)]
        if docs[0] is None or docs[1] is None:
            print(f"{label}: fit.json {'in neither run' if docs[0] is docs[1] else 'only in one run'}")
            continue
        found = moved(*docs)
        old = _fit_json(old_weights, label) if old_weights else None
        still = {(m, k) for m, k, _ in moved(docs[0], old)} if old is not None else None
        n = len(docs[0].get("materials", {}))
        print(f"{label}: {n} materials, " + ("same models, every optimum inside the earlier 68% interval"
                                            if not found else f"{len(found)} moved"))
        for m, k, what in found:
            cause = "" if still is None else ("  [not the weights]" if (m, k) in still else "  [weights]")
            problems.append(f"{label}/{m}: {k} {what}{cause}")
    for p in problems:
        print("  " + p)
    print(f"{len(problems)} moved" + ("" if not old_weights else
          f"; {sum(p.endswith('[weights]') for p in problems)} of them come back with the old weights"))
    return 1 if problems else 0


NOT_REQUEST = {"key", "render_seconds", "overrides", "spp_per_batch", "batches_cached", "scene", "cache", "cache_path"}


def adopt(source: str, dest: str) -> int:
    """Store every reference of the cache `source` (an earlier tree's, an earlier REFERENCE_FORMAT) in the cache
    `dest` under the key this tree gives the same request, so that the after tree fits the very bytes the before
    tree fitted. Between formats 1 and 2 only the batches' seeds changed (phongval.reference.render.batch_seed): a
    before and an after reference are otherwise independent Monte Carlo draws, and an independent draw puts about
    half of all optima outside the other's 68% interval (the difference of two draws has sqrt(2) their spread)."""
    from phongval.reference import REFERENCE_FORMAT, ReferenceCache
    from phongval.reference.cache import load_reference
    from phongval.reference.image import request_key

    cache = ReferenceCache(dest)
    n = 0
    for path in sorted(glob.glob(os.path.join(source, "references", "*.exr"))):
        ref = load_reference(path)
        request = {k: v for k, v in ref.meta.items() if k not in NOT_REQUEST}
        request["format"] = REFERENCE_FORMAT
        cache.put(request_key(request), ref)
        n += 1
    print(f"{n} references of {source} stored in {dest} under this tree's keys")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("out")
    r.add_argument("--cache", default=os.path.join(ROOT, ".compare-cache"))
    r.add_argument("--only", default="", help="comma-separated labels (default: every run)")
    r.add_argument("--extra", default="", help="arguments appended to each validate, e.g. '--weights model'")
    d = sub.add_parser("diff")
    d.add_argument("before")
    d.add_argument("after")
    w = sub.add_parser("answers")
    w.add_argument("before")
    w.add_argument("after")
    w.add_argument("--old-weights", help="a run of the after tree with --extra '--weights model'")
    t = sub.add_parser("adopt")
    t.add_argument("source")
    t.add_argument("dest")
    a = ap.parse_args()
    if a.cmd == "run":
        return run(a.out, a.cache, [x for x in a.only.split(",") if x], a.extra.split())
    if a.cmd == "adopt":
        return adopt(a.source, a.dest)
    return diff(a.before, a.after) if a.cmd == "diff" else answers(a.before, a.after, a.old_weights)


if __name__ == "__main__":
    sys.exit(main())
