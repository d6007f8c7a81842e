"""What made a report: phongval's version, the git commit of its source and the command."""

from __future__ import annotations

import hashlib
import os
import subprocess

PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # phongval/


def provenance(command: str | None = None) -> dict:
    """What made a report: phongval's version, the git commit of its source (with "-dirty" when the checkout has
    uncommitted changes; None outside a git checkout) and the command (the CLI's argv, or the caller's words)."""
    from .. import __version__

    here = PACKAGE
    commit = None
    try:
        head = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode == 0:
            dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--", "."], capture_output=True,
                                   text=True, timeout=10)
            commit = head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.TimeoutExpired):  # no git here: the version alone identifies the code
        commit = None
    return {"phongval": __version__, "commit": commit, "command": command}


def source_digest() -> str:
    """SHA-256 over phongval's own source: every .py file of the package (its path inside the package and its
    bytes, in sorted order), so that a run key changes with any change of the code that made a report."""
    h = hashlib.sha256()
    files = sorted(os.path.relpath(os.path.join(d, f), PACKAGE) for d, _, fs in os.walk(PACKAGE) for f in fs
                   if f.endswith(".py"))
    for rel in files:
        h.update(rel.encode())
        with open(os.path.join(PACKAGE, rel), "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()
