"""phongval: how far is the classic Phong illumination model from physically based light transport?

Mitsuba 3 renders the physical reference; phongval's own NumPy/numba + Embree ray caster renders the seed lecture's
Phong model of the same scene, pixel for pixel; fits and reports say where and by how much Phong departs."""

import os as _os

# numba's OpenMP threading layer costs ~8 ms to start each parallel region on this kind of machine (measured in
# benchmarks/bench_raycast.py's development); the workqueue layer ~0.1 ms. A user's explicit choice wins.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    import numba as _numba

    _numba.config.THREADING_LAYER = "workqueue"

from .reference import phong_bsdf as _phong_bsdf  # noqa: E402

# <bsdf type="phongval_phong"> loads in Mitsuba (scalar_rgb, llvm_ad_rgb) once phongval is imported
_phong_bsdf.register()

__version__ = "0.1.0"
__all__ = ["__version__"]
