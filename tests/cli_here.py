"""The command line in the test's own process: phongval.cli.main with a working folder, an environment and its
stdout and stderr captured, for the tests whose subject is what the command does, not its process (a new Python
imports Mitsuba, drjit and numba again: ~1.5 s a call)."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess

from phongval import cli


def run_here(args, cwd, env) -> subprocess.CompletedProcess:
    """phongval.cli.main(ARGS) in this process, in folder `cwd` with the environment `env`: the command line's own
    entry point, its exit code (argparse's SystemExit included) and everything it writes to stdout and stderr
    (its log and Python's warnings go there through the handler main installs), without starting a Python that
    imports Mitsuba, drjit and numba again (~1.5 s a case)."""
    out, err = io.StringIO(), io.StringIO()
    old_cwd, old_env = os.getcwd(), dict(os.environ)
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(list(args))
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(old_cwd)
        os.environ.clear()
        os.environ.update(old_env)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())
