"""Installed, it works (issue 21 item 5): `pip install .` (not editable) into a clean virtual environment, then
`phongval validate --help`, `phongval validate` of the bundled default scene and `phongval regress`, run from a
folder outside the checkout. The default scene and the golden arrays come from the package data
(phongval/data), so nothing may reach back into the checkout: the check runs with the checkout out of sight
(another working folder, and no PYTHONPATH)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONSTRAINTS = os.path.join(ROOT, "constraints.txt")


def _run(cmd, cwd, env, timeout=1800):
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))} exited {r.returncode}:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    return r


@pytest.mark.slow
def test_a_wheel_installed_in_a_clean_venv_validates_and_regresses(tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = str(venv / "bin" / "python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["PHONGVAL_CACHE"] = str(tmp_path / "cache")
    # the pinned set, as tools/env.sh installs it (pip's own cache makes this a local copy on a machine set up once):
    # the pinned pip first, which knows --build-constraint
    _run([py, "-m", "pip", "install", "-q", "-c", CONSTRAINTS, "--upgrade", "pip", "setuptools", "wheel"], tmp_path, env)
    # from a copy of the working tree: setuptools builds in <source>/build, and a build folder left by an earlier
    # build would hand the wheel files the package data no longer lists
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", "reports", ".pytest_cache", ".hypothesis", "docs_site"))
    _run([py, "-m", "pip", "install", "-q", "-c", CONSTRAINTS, "--build-constraint", CONSTRAINTS, str(src)], tmp_path,
         env)
    where = _run([py, "-c", "import phongval, os; print(os.path.dirname(phongval.__file__))"], tmp_path, env)
    site = where.stdout.strip()
    assert site.startswith(str(venv)) and not site.startswith((ROOT, str(src))), site  # the installed copy
    work = tmp_path / "elsewhere"
    work.mkdir()
    phongval = str(venv / "bin" / "phongval")
    help_text = _run([phongval, "validate", "--help"], work, env).stdout
    assert "--spp N|auto" in help_text and "report folder" in help_text
    # the default scene (package data) at a small size: a report in reports/<scene>/ of the working folder
    _run([phongval, "validate", "--resolution", "48x36", "--spp", "16", "--batches", "4", "--no-posterior"], work,
         env)
    doc = json.loads((work / "reports" / "plastic_and_clay_room" / "fit.json").read_text())
    assert doc["scene"].startswith(site) and os.path.basename(doc["scene"]) == "plastic_and_clay_room.xml"
    assert set(doc["materials"]) == {"walls", "clay", "blue_plastic"}
    # the regression check: Mitsuba Z-tests on the bundled Phong-exact scenes and the golden arrays (package data)
    out = _run([phongval, "regress"], work, env).stdout  # its own defaults (the Z-test is calibrated for them)
    assert "golden" in out and "FAIL" not in out, out
