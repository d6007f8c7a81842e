"""`phongval survey FOLDER`: validate every Mitsuba 3 scene under a folder, each in its own process, and say of each
whether it validated, was refused (and why), crashed or timed out.

A file is a scene when no other file under the folder `<include>`s it, its root element is `<scene>`, and a
`<sensor>` is reachable from it (phongval.scene.xml.find_scene_files); every other *.xml file is skipped with the
reason. Each scene runs `python -m phongval validate SCENE --out DIR --resolution WxH --spp N --no-posterior` in a
child process (so that a Mitsuba abort ends that process, not the survey) with a timeout, and is classified by
what the process did:

- ok: exit 0 (with the materials fitted and not fitted, each reason);
- correspondence: exit 1 without a traceback (Mitsuba and the caster disagree about the geometry; the report is
  still written);
- refused: exit 2, the one-line reason phongval printed;
- crash: a traceback (its last line), or any other exit status;
- timeout: the process ran past the timeout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from ..scene.xml import find_scene_files

__all__ = ["CATEGORIES", "SurveyOptions", "SceneOutcome", "SurveyResult", "survey", "classify"]

CATEGORIES = ("ok", "correspondence", "refused", "crash", "timeout")


@dataclass(frozen=True)
class SurveyOptions:
    """How each scene is validated: resolution (width, height), spp, seconds before a scene is stopped, the Mitsuba
    variant (None: phongval's default), processes at once, and the folder the reports are kept in (None: a
    temporary one, removed afterwards)."""
    resolution: tuple[int, int] = (48, 36)
    spp: int = 32
    timeout: float = 600.0
    variant: str | None = None
    jobs: int = 1
    out: str | None = None


@dataclass(frozen=True)
class SceneOutcome:
    """One scene's outcome: its path, its category (one of CATEGORIES) and a one-line detail."""
    scene: str
    category: str
    detail: str


@dataclass(frozen=True)
class SurveyResult:
    """Every scene's outcome (in the folder's sorted order) and the skipped files with why."""
    folder: str
    outcomes: tuple[SceneOutcome, ...]
    skipped: dict = field(default_factory=dict)

    def counts(self) -> dict[str, int]:
        return {c: sum(1 for o in self.outcomes if o.category == c) for c in CATEGORIES}


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else "(no output)"


def _material_summary(out: str) -> str:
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
        return "crash", _last_line(stderr.split("Traceback (most recent call last)")[-1])
    if rc == 0:
        return "ok", ""
    if rc == 1:
        return "correspondence", _last_line(stderr)
    if rc == 2:
        return "refused", _last_line(stderr)
    return "crash", f"exit status {rc}: {_last_line(stderr)}"


def _run_one(scene: str, options: SurveyOptions, workdir: str, index: int) -> SceneOutcome:
    out = os.path.join(workdir, f"{index:04d}")
    w, h = options.resolution
    cmd = [sys.executable, "-m", "phongval", "validate", scene, "--out", out, "--resolution", f"{w}x{h}",
           "--spp", str(options.spp), "--no-posterior"] + (["--variant", options.variant] if options.variant else [])
    env = dict(os.environ, PHONGVAL_CACHE=os.path.join(workdir, "cache"))
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=options.timeout, env=env)
    except subprocess.TimeoutExpired:
        return SceneOutcome(scene, "timeout", f"over {options.timeout:g} s")
    cat, detail = classify(proc.returncode, proc.stderr)
    if cat in ("ok", "correspondence"):
        detail = "; ".join(x for x in (detail, _material_summary(out)) if x)
    return SceneOutcome(scene, cat, detail)


def survey(folder: str, options: SurveyOptions = SurveyOptions(), report=None) -> SurveyResult:
    """Validate every scene under `folder` (see the module docstring). report: called with each SceneOutcome as
    it finishes (the command line prints it)."""
    scenes, skipped = find_scene_files(folder)
    outcomes: list[SceneOutcome] = []
    with tempfile.TemporaryDirectory(prefix="phongval-survey-") as tmp:
        workdir = options.out or tmp
        with ThreadPoolExecutor(max_workers=max(1, options.jobs)) as pool:
            futures = [pool.submit(_run_one, s, options, workdir, i) for i, s in enumerate(scenes)]
            for fut in futures:
                outcome = fut.result()
                outcomes.append(outcome)
                if report is not None:
                    report(outcome)
    return SurveyResult(folder=folder, outcomes=tuple(outcomes), skipped=skipped)
