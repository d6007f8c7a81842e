"""Importing Mitsuba, choosing its variant safely, and turning its errors into one-line messages.

drjit aborts the whole interpreter when its llvm backend meets an unsuitable libLLVM (the system's 14/15), so the llvm
variant is probed once in a subprocess before it is chosen; where the probe fails phongval falls back to scalar_rgb
with a warning.
"""

from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
import warnings

__all__ = ["mitsuba", "probe_variant", "choose_variant", "clean_mitsuba_message"]

_PROBE = (
    "import mitsuba as mi, drjit as dr\n"
    "mi.set_variant({v!r})\n"
    "x = dr.zeros(mi.Float, 7) + 2\n"
    "print(float(dr.sum(x * x)[0]) if hasattr(dr.sum(x * x), '__len__') else float(dr.sum(x * x)))\n"
)


@functools.lru_cache(maxsize=None)
def probe_variant(variant: str) -> bool:
    """True when `variant` can be set and run a tiny kernel in a fresh subprocess (it may crash the process)."""
    if variant.startswith("scalar"):
        return True
    try:
        out = subprocess.run([sys.executable, "-c", _PROBE.format(v=variant)], capture_output=True, text=True,
                             timeout=120, env=dict(os.environ))
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0 and out.stdout.strip().startswith("28")


def choose_variant(requested: str | None = None) -> str:
    """The Mitsuba variant to render with: `requested` if given (probed), else llvm_ad_rgb when it works, else
    scalar_rgb with a warning."""
    import mitsuba as mi

    if requested is not None:
        if requested not in mi.variants():
            from .errors import InputError
            raise InputError(f"--variant: {requested!r} is not a Mitsuba variant; expected one of "
                             f"{', '.join(sorted(mi.variants()))}")
        if not probe_variant(requested):
            from .errors import InputError
            raise InputError(f"--variant: {requested!r} does not run on this machine (for llvm variants install "
                             f"libllvm19)")
        return requested
    if probe_variant("llvm_ad_rgb"):
        return "llvm_ad_rgb"
    warnings.warn("Mitsuba's llvm_ad_rgb variant does not run here (install Debian's libllvm19); "
                  "falling back to the slower scalar_rgb", RuntimeWarning, stacklevel=2)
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
