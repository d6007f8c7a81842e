"""Validate every Mitsuba 3 scene under a folder, each in its own subprocess, and print one line per scene.

    python tools/survey_scenes.py FOLDER [--jobs 1] [--resolution 48x36] [--spp 32] [--timeout 600] [--variant V] [--out DIR]

A file is a scene when no other file under FOLDER <include>s it, its root element is <scene>, and a <sensor> is
reachable from it (its own, or in a file it <include>s, found beside it or through its <path>s as Mitsuba does).
Every other *.xml file is listed as skipped with which of these it failed.
Each scene runs `python -m phongval validate SCENE --out TMP --resolution WxH --spp N --no-posterior` with a timeout
and is classified by what the process did:

- ok: exit 0 (the line counts the materials fitted and not fitted, with each reason);
- correspondence: exit 1 without a traceback (Mitsuba and the caster disagree about the geometry; the report is
  still written);
- refused: exit 2, the one-line reason phongval printed;
- crash: a traceback (its last line);
- timeout: the process ran past --timeout seconds.

Then the totals. The exit status is 1 when any scene crashed, else 0.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor

from tqdm import tqdm

CATEGORIES = ("ok", "correspondence", "refused", "crash", "timeout")


def parse(path: str):
    """The root element of `path`, or None when it is not well-formed XML."""
    try:
        return ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return None


def includes(path: str, root) -> list[str]:
    """The files `root` (parsed from `path`) <include>s, found as Mitsuba finds them: beside `path`, then in each
    <path> folder (relative to `path`'s folder). Names with $parameters, or not found, are left out."""
    here = os.path.dirname(os.path.abspath(path))
    folders = [here] + [os.path.join(here, p.get("value", "")) for p in root.iter("path")]
    found = []
    for inc in root.iter("include"):
        name = inc.get("filename", "")
        if "$" in name:
            continue
        for folder in folders:
            cand = os.path.normpath(os.path.join(folder, name))
            if os.path.isfile(cand):
                found.append(cand)
                break
    return found


def has_sensor(path: str, root, depth: int = 0) -> bool:
    """Whether `root` has a <sensor>, directly or in a file it <include>s."""
    if root.find("sensor") is not None:
        return True
    return depth < 8 and any(sub is not None and has_sensor(inc, sub, depth + 1)
                             for inc in includes(path, root) for sub in [parse(inc)])


def scene_or_reason(path: str, included_by: dict[str, str]) -> str | None:
    """None when `path` is a scene to validate, else why it is skipped: it is <include>d by another file, its root
    is not <scene>, or no <sensor> is reachable from it (a fragment)."""
    root = parse(path)
    if root is None:
        return "not well-formed XML"
    if os.path.abspath(path) in included_by:
        return f"<include>d by {included_by[os.path.abspath(path)]}"
    if root.tag != "scene":
        return f"root element is <{root.tag}>, not <scene>"
    if not has_sensor(path, root):
        return "a <scene> without a <sensor>, directly or through its <include>s (a fragment)"
    return None


def find_scenes(folder: str) -> tuple[list[str], dict[str, str]]:
    """The scene files under `folder` (sorted) and the skipped *.xml files with why."""
    paths = []
    for base, dirs, files in os.walk(folder):
        dirs.sort()
        paths += [os.path.join(base, n) for n in sorted(files) if n.endswith(".xml")]
    included_by = {}
    for path in paths:
        root = parse(path)
        for inc in (includes(path, root) if root is not None else []):
            included_by.setdefault(os.path.abspath(inc), os.path.relpath(path, folder))
    scenes, skipped = [], {}
    for path in paths:
        why = scene_or_reason(path, included_by)
        if why is None:
            scenes.append(path)
        else:
            skipped[path] = why
    return scenes, skipped


def last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else "(no output)"


def material_summary(out: str) -> str:
    """'N fitted, M not fitted (name: reason; ...)' from the report's fit.json, or '' when there is none."""
    try:
        with open(os.path.join(out, "fit.json")) as f:
            doc = json.load(f)
    except (OSError, ValueError):
        return ""
    fitted, skipped = doc.get("materials", {}), doc.get("not_fitted", {})
    text = f"{len(fitted)} fitted, {len(skipped)} not fitted"
    if skipped:
        text += " (" + "; ".join(f"{k}: {v}" for k, v in sorted(skipped.items())) + ")"
    if not os.path.exists(os.path.join(out, "fitted.xml")):
        text += "; no fitted.xml"
    return text


def classify(rc: int | None, stderr: str) -> tuple[str, str]:
    """(category, one-line detail) of a finished (rc) or timed-out (None) validate process."""
    if rc is None:
        return "timeout", ""
    if "Traceback (most recent call last)" in stderr:
        return "crash", last_line(stderr.split("Traceback (most recent call last)")[-1])
    if rc == 0:
        return "ok", ""
    if rc == 1:
        return "correspondence", last_line(stderr)
    if rc == 2:
        return "refused", last_line(stderr)
    return "crash", f"exit status {rc}: {last_line(stderr)}"


def run_one(scene: str, args, workdir: str, index: int) -> tuple[str, str, str]:
    """Validate `scene` in a subprocess: (scene, category, detail)."""
    out = os.path.join(workdir, f"{index:04d}")
    cmd = [sys.executable, "-m", "phongval", "validate", scene, "--out", out, "--resolution", args.resolution,
           "--spp", str(args.spp), "--no-posterior"] + (["--variant", args.variant] if args.variant else [])
    env = dict(os.environ, PHONGVAL_CACHE=os.path.join(workdir, "cache"))
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout, env=env,
                              cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    except subprocess.TimeoutExpired:
        return scene, "timeout", f"over {args.timeout:g} s"
    cat, detail = classify(proc.returncode, proc.stderr)
    if cat in ("ok", "correspondence"):
        mats = material_summary(out)
        detail = "; ".join(x for x in (detail, mats) if x)
    return scene, cat, detail


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--resolution", default="48x36")
    ap.add_argument("--spp", type=int, default=32)
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per scene (default 600)")
    ap.add_argument("--variant", help="Mitsuba variant passed to validate (scalar_rgb is faster at this size)")
    ap.add_argument("--out", help="keep the reports here (default: a temporary folder, removed afterwards)")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if not os.path.isdir(args.folder):
        print(f"survey_scenes: {args.folder}: not a folder", file=sys.stderr)
        return 2
    scenes, skipped = find_scenes(args.folder)
    for path, why in skipped.items():
        print(f"skipped  {os.path.relpath(path, args.folder)}: {why}")
    with tempfile.TemporaryDirectory(prefix="survey_") as tmp:
        workdir = args.out or tmp
        results = []
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = [pool.submit(run_one, s, args, workdir, i) for i, s in enumerate(scenes)]
            for fut in tqdm(futures, desc="scenes", unit="scene", file=sys.stderr):
                scene, cat, detail = fut.result()
                results.append((scene, cat, detail))
                tqdm.write(f"{cat:14s} {os.path.relpath(scene, args.folder)}" + (f": {detail}" if detail else ""))
    counts = {c: sum(1 for r in results if r[1] == c) for c in CATEGORIES}
    print(f"totals: {len(results)} scenes, " + ", ".join(f"{counts[c]} {c}" for c in CATEGORIES)
          + f"; {len(skipped)} files skipped")
    return 1 if counts["crash"] else 0


if __name__ == "__main__":
    sys.exit(main())
