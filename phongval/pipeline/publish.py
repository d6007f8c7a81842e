"""Staging and publishing: a report folder is written whole or not at all, fit.json last."""

from __future__ import annotations

import os
import shutil
import tempfile

from ..errors import OutputError
from ..imageio import deferred_interrupt


# ------------------------------------------------------------------------------------------ staging and publishing
class Staged:
    """A staging folder `out/.phongval-stage-*` for a report; removed on exit, whatever happened. An OutputError
    raised while writing into it names the file's place in `out`, where it would have been published."""

    def __init__(self, out: str):
        self.out = out

    def __enter__(self) -> str:
        try:
            self.stage = tempfile.mkdtemp(prefix=".phongval-stage-", dir=self.out)
        except OSError as exc:
            raise OutputError.from_os(self.out, exc) from None
        return self.stage

    def __exit__(self, exc_type, exc, tb):
        shutil.rmtree(self.stage, ignore_errors=True)
        if isinstance(exc, OutputError) and exc.path.startswith(self.stage):
            raise OutputError(os.path.join(self.out, os.path.relpath(exc.path, self.stage)), exc.reason) from None
        if isinstance(exc, OSError):
            raise OutputError.from_os(os.path.join(self.out, os.path.relpath(exc.filename, self.stage))
                                      if isinstance(exc.filename, str) and exc.filename.startswith(self.stage)
                                      else self.out, exc) from None
        return False


def publish(stage: str, out: str) -> None:
    """Move every file of `stage` to the same place in `out` (renames within one file system), fit.json last: a
    folder whose fit.json names these files holds all of them. SIGINT waits until the moves are done."""
    with deferred_interrupt():
        moves = []
        for d, _, fs in os.walk(stage):
            for f in fs:
                src = os.path.join(d, f)
                moves.append((os.path.relpath(src, stage) == "fit.json", src,
                              os.path.join(out, os.path.relpath(src, stage))))
        for _, src, dst in sorted(moves):
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            os.replace(src, dst)
