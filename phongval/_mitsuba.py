"""Importing Mitsuba, choosing its variant safely, and turning its errors into one-line messages.

drjit aborts the whole interpreter when its llvm backend meets an unsuitable libLLVM (the system's 14/15), so the llvm
variant is probed once in a subprocess before it is chosen; where the probe fails phongval falls back to scalar_rgb
with a warning.
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import subprocess
import sys
import warnings
from dataclasses import dataclass

from .errors import InputError

__all__ = ["mitsuba", "probe_variant", "choose_variant", "clean_mitsuba_message", "isolated_file_resolver",
           "ProbeResult"]

_PROBE = (
    "import mitsuba as mi, drjit as dr\n"
    "mi.set_variant({v!r})\n"
    "x = dr.zeros(mi.Float, 7) + 2\n"
    "print(float(dr.sum(x * x)[0]) if hasattr(dr.sum(x * x), '__len__') else float(dr.sum(x * x)))\n"
)


@dataclass(frozen=True)
class ProbeResult:
    """Whether a variant ran in the probe subprocess; `detail` says why not (exit status or signal, and the tail
    of its stderr). True or False as a condition."""
    ok: bool
    detail: str = ""

    def __bool__(self) -> bool:
        return self.ok


_STDERR_LINES = 6  # the tail of the probe's stderr shown in the fallback warning


@functools.lru_cache(maxsize=None)
def probe_variant(variant: str) -> ProbeResult:
    """Whether `variant` can be set and run a tiny kernel in a fresh subprocess (it may crash the process)."""
    if variant.startswith("scalar"):
        return ProbeResult(True)
    try:
        out = subprocess.run([sys.executable, "-c", _PROBE.format(v=variant)], capture_output=True, text=True,
                             timeout=120, env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return ProbeResult(False, "the probe did not finish in 120 s")
    except OSError as exc:
        return ProbeResult(False, f"the probe could not start ({exc.strerror or exc})")
    if out.returncode == 0 and out.stdout.strip().startswith("28"):
        return ProbeResult(True)
    status = (f"killed by signal {-out.returncode}" if out.returncode < 0 else f"exit status {out.returncode}")
    if out.returncode == 0:
        status = f"printed {out.stdout.strip()[:80]!r} instead of 28"
    tail = " | ".join(line.strip() for line in out.stderr.strip().splitlines()[-_STDERR_LINES:] if line.strip())
    return ProbeResult(False, f"{status}; stderr: {tail}" if tail else f"{status}; no stderr")


def choose_variant(requested: str | None = None) -> str:
    """The Mitsuba variant to render with: `requested` if given (probed), else llvm_ad_rgb when it works, else
    scalar_rgb with a warning."""
    import mitsuba as mi

    if requested is not None:
        if requested not in mi.variants():
            raise InputError(f"--variant: {requested!r} is not a Mitsuba variant; expected one of "
                             f"{', '.join(sorted(mi.variants()))}")
        probe = probe_variant(requested)
        if not probe:
            detail = getattr(probe, "detail", "")
            raise InputError(f"--variant: {requested!r} does not run on this machine (for llvm variants install "
                             f"libllvm19){f'; probe: {detail}' if detail else ''}")
        return requested
    probe = probe_variant("llvm_ad_rgb")
    if probe:
        return "llvm_ad_rgb"
    detail = getattr(probe, "detail", "")
    warnings.warn(f"Mitsuba's llvm_ad_rgb variant does not run here (install Debian's libllvm19); "
                  f"falling back to the slower scalar_rgb{f' (probe: {detail})' if detail else ''}",
                  RuntimeWarning, stacklevel=2)
    return "scalar_rgb"


def mitsuba(variant: str = "scalar_rgb"):
    """Import mitsuba with `variant` set and return the module."""
    import mitsuba as mi

    if mi.variant() != variant:
        mi.set_variant(variant)
    return mi


_PREFIX = re.compile(r"\[[\w.]+:\d+\]\s*")


def clean_mitsuba_message(exc: BaseException) -> str:
    """Mitsuba's exception text without its source-file prefixes, on one line."""
    return " ".join(_PREFIX.sub("", str(exc)).split())


@contextlib.contextmanager
def isolated_file_resolver(mi):
    """Mitsuba's parser adds every `<path>` of a scene to its global file resolver and keeps it; restore the
    resolver afterwards, so one scene's search paths never leak into the next one loaded in the same process."""
    saved = mi.FileResolver(mi.file_resolver())
    try:
        yield
    finally:
        mi.set_file_resolver(saved)
