"""The directional albedo of the phongval_phong plugin: sampled by Mitsuba with the plugin's own importance
sampling (`sampled_albedo`), and in closed form for the energy-conserving variant (`normalized_albedo`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .phong_bsdf import PHONG_VARIANTS, PLUGIN_NAME, register, rgb_dict

ALBEDO_SIGNIFICANCE = 3.0  # standard errors above 1 before a directional albedo is flagged as exceeding 1


# ------------------------------------------------------------------------------------------ directional albedo
@dataclass(frozen=True)
class SampledAlbedo:
    """The plugin's directional albedo at incidence theta_i, measured by Mitsuba (its own `sample`):
    albedo (3,) float64, the mean of the sample weights eval / pdf over `samples` draws; stderr (3,) its standard
    error; exceeds_one: some channel is above 1 by more than ALBEDO_SIGNIFICANCE standard errors (the surface
    reflects more than it receives at this angle, which classic Phong can)."""
    variant: str
    theta_i: float  # degrees
    albedo: np.ndarray
    stderr: np.ndarray
    samples: int
    exceeds_one: bool


def sampled_albedo(k_d, k_s, n: float, variant: str = "classic", theta_i: float = 0.0,
                       samples: int = 1 << 20, seed: int = 0, mitsuba_variant: str | None = None) -> SampledAlbedo:
    """The directional albedo int f cos(theta_o) dwo of the plugin with these parameters, at incidence theta_i
    (degrees), estimated with the plugin's own importance sampling in Mitsuba (a JIT variant; `mitsuba_variant`
    None chooses as phongval's references do). k_d, k_s: a number or RGB."""
    from .._mitsuba import choose_variant, mitsuba

    if variant not in PHONG_VARIANTS:
        raise InputError(f"sampled_albedo: variant: expected one of {', '.join(PHONG_VARIANTS)}, got {variant!r}")
    if not 0.0 <= theta_i < 90.0:
        raise InputError(f"sampled_albedo: theta_i: expected degrees in [0, 90), got {theta_i!r}")
    if samples < 2:
        raise InputError(f"sampled_albedo: samples: expected at least 2, got {samples}")
    v = choose_variant(mitsuba_variant)
    if v.startswith("scalar"):
        raise InputError(f"sampled_albedo: Mitsuba variant {v!r} is scalar; expected a JIT variant "
                         f"(llvm_ad_rgb)")
    mi = mitsuba(v)
    register(v)
    import drjit as dr  # Mitsuba's array library, with the variant just set

    bsdf = mi.load_dict({"type": PLUGIN_NAME, "k_d": rgb_dict(k_d), "k_s": rgb_dict(k_s), "n": float(n),
                         "variant": variant})
    t = math.radians(theta_i)
    si = dr.zeros(mi.SurfaceInteraction3f, samples)
    si.wi = mi.Vector3f(math.sin(t), 0.0, math.cos(t))
    rng = mi.PCG32(size=samples, initstate=seed)
    s1 = rng.next_float32()
    s2 = mi.Point2f(rng.next_float32(), rng.next_float32())
    _, weight = bsdf.sample(mi.BSDFContext(), si, s1, s2)
    w = np.stack([np.array(weight[c], dtype=np.float64) for c in range(3)])  # (3, samples)
    mean = w.mean(axis=1)
    err = w.std(axis=1, ddof=1) / math.sqrt(samples)
    return SampledAlbedo(variant=variant, theta_i=float(theta_i), albedo=mean, stderr=err, samples=int(samples),
                        exceeds_one=bool(np.any(mean - ALBEDO_SIGNIFICANCE * err > 1.0)))


def normalized_albedo(k_d, k_s, n: float, theta_i: float) -> np.ndarray:
    """Closed form of the ``normalized`` variant's directional albedo at incidence theta_i (degrees), (3,) float64.

    A(theta_i) = k_d + k_s (n + 2) / (2 pi) int_{H+} cos^n(alpha) cos(theta_o) dwo, alpha from the mirror direction
    R of wi (|R.N| = cos theta_i). In polar coordinates (alpha, phi) about R, cos(theta_o) = a + b cos(phi) with
    a = cos(alpha) cos(theta_i), b = sin(alpha) sin(theta_i), and int_0^{2 pi} max(0, a + b cos phi) dphi =
    2 pi a where a >= b, else 2 (a phi0 + b sin phi0) with phi0 = arccos(-a / b). The ring is whole for
    alpha <= pi/2 - theta_i, which gives 2 pi cos(theta_i) (1 - sin^(n+2) theta_i) / (n + 2); the rest,
    alpha in (pi/2 - theta_i, pi/2), is a 1-D integral done with scipy's adaptive quadrature. At theta_i = 0 this is
    k_d + k_s exactly."""
    from scipy import integrate

    t = math.radians(theta_i)
    ct, st = math.cos(t), math.sin(t)
    full = 2 * math.pi * ct * (1 - st ** (n + 2)) / (n + 2)

    def ring(alpha):
        a, b = math.cos(alpha) * ct, math.sin(alpha) * st
        if a >= b:
            return 2 * math.pi * a
        if a <= -b:
            return 0.0
        phi0 = math.acos(-a / b)
        return 2 * (a * phi0 + b * math.sin(phi0))

    lo = math.pi / 2 - t
    part = 0.0
    if t > 0:
        part, _ = integrate.quad(lambda al: math.cos(al) ** n * math.sin(al) * ring(al), lo, math.pi / 2,
                                 epsabs=1e-13, epsrel=1e-11, limit=200)
    lobe = (n + 2) / (2 * math.pi) * (full + part)
    return np.asarray(k_d, dtype=np.float64) * np.ones(3) + np.asarray(k_s, dtype=np.float64) * np.ones(3) * lobe
