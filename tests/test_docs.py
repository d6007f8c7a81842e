"""The manual builds with warnings as errors (issue 21 item 6): MkDocs with the Material theme, the API reference
generated from the docstrings (mkdocstrings), every page in the navigation, every link between pages resolving."""

from __future__ import annotations

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_docs_build_strict(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}  # Material's notice about MkDocs 2, not a build warning
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    for name in ("FittedPhong", "load_scene", "fit_material", "validate", "RayCaster", "render_reference"):
        assert name in api, f"the API reference lacks {name}"
    # every page of docs/ is in the navigation (mkdocs warns only in its INFO log otherwise)
    assert 'not included in the "nav"' not in r.stderr, r.stderr


def test_the_readme_stays_short():
    with open(os.path.join(ROOT, "README.md")) as fh:
        n = sum(1 for _ in fh)
    assert n <= 150, f"README.md has {n} lines: the rest belongs in docs/"
