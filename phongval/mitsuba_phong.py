"""The seed lecture's Phong model as a Mitsuba 3 BSDF plugin, ``phongval_phong``, and what goes with it.

The plugin evaluates exactly the function the ray caster evaluates (phongval/shading.py). Mitsuba's
``BSDF.eval(ctx, si, wo)`` returns f(wi, wo) cos(theta_o), with wi towards the viewer (V) and wo towards the light
(L), both in the shading frame (N = +z). Under a delta light of irradiance E = I / d^2 (measured perpendicular to
the light's direction, Mitsuba's emitter sample weight) a path tracer gives the radiance eval(wi, wo) E, and the
caster gives K_D (N.L) E + K_S (V.R)^n E. So the ``classic`` variant returns

    eval = K_D cos(theta_o) + K_S (V.R)^n,        R = 2 (N.L) N - L = (-wo.x, -wo.y, wo.z)

with (V.R)^n = exp(n log1p(-h)), h = 1 - V.R = |V - R|^2 / 2 computed from the vectors (as the caster does), and
(V.R)^n = 0 where h >= 1 (V.R <= 0). It is one-sided like Mitsuba's own BSDFs and the caster's one-sided
materials: zero unless cos(theta_i) = N.V > 0 and cos(theta_o) = N.L > 0. Wrap it in Mitsuba's ``twosided`` for
the caster's two-sided materials (which flip N towards the viewer, as ``twosided`` does). There is no K_A: a path
tracer does the interreflection that K_A stands for. K_E comes from the scene's area emitter, not the BSDF.

Parameters (XML or ``mi.load_dict``):
- ``k_d``: RGB or a texture (the caster's K_D, radiance per unit irradiance; a diffuse BSDF has K_D = rho / pi);
- ``k_s``: RGB (or a texture); ``n``: the exponent (float >= 0);
- ``sampling_n``, ``sampling_weight`` (optional, default -1: follow the parameters): importance sampling frozen at
  the exponent ``sampling_n`` and the lobe probability ``sampling_weight`` (``pdf`` returns the density drawn from,
  so renders stay unbiased). With them fixed, a render at a fixed seed traces the same paths whatever k_d, k_s and
  n are, so it is a smooth function of them (phongval.fitting.transport differentiates it by finite differences);
- ``variant``:
  - ``classic``: the caster's Phong, above;
  - ``normalized``: energy-conserving (Lafortune & Willems 1994): k_d and k_s are albedos and
    f = k_d / pi + k_s (n + 2) / (2 pi) (V.R)^n, so eval = f cos(theta_o). At normal incidence the albedo is exactly
    k_d + k_s; it never exceeds that, so k_d + k_s <= 1 conserves energy (`normalized_albedo` gives the closed form
    at every angle);
  - ``blinn``: the caster's scale with the half-vector lobe, eval = K_D cos(theta_o) + K_S (N.H)^n,
    H = (V + L) / |V + L|, (N.H)^n = exp(n log1p(-h_H)) with h_H = |H - N|^2 / 2.

Importance sampling: a mixture of the cosine-weighted hemisphere (pdf cos(theta_o) / pi) and the cos^n lobe, with
cos(alpha) = u^(1/(n+1)), pdf (n+1)/(2 pi) cos^n(alpha): alpha is measured from the mirror direction of wi for
``classic`` and ``normalized``, from N for the half vector of ``blinn`` (then pdf(wo) = pdf(H) / (4 wi.H)). The
lobe is chosen with probability w_s / (w_d + w_s), from cheap albedo estimates that depend only on the parameters
(`lobe_weights`). ``pdf`` returns the same mixture density that ``sample`` draws from.

Reciprocity: classic and blinn are the seed's formulas, f = K_D + K_S lobe / cos(theta_o), which are not reciprocal
(swapping wi and wo changes the 1 / cos); Mitsuba's path tracer evaluates them in radiance mode, as the caster does,
so the renders agree, but an adjoint (light-tracing) integrator would see the transposed BSDF. normalized is
reciprocal.

Registration: `register(variant)` registers the plugin with Mitsuba for a variant (idempotent). ``import phongval``
registers it for the variants phongval renders with (scalar_rgb and llvm_ad_rgb), so a scene containing
``<bsdf type="phongval_phong">`` loads through phongval and from Python after ``import phongval``. Registering a
class does not start drjit's LLVM backend, so this is safe where llvm variants cannot run.
"""

from __future__ import annotations

import importlib
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from .errors import InputError, SceneError
from .scene.resolver import resolve
from .scene.xml import expand_scene_xml, shape_elements, substitute

__all__ = ["PLUGIN_NAME", "PHONG_VARIANTS", "DEFAULT_VARIANTS", "register", "registered_variants", "lobe_weights",
           "phong_params_of", "AlbedoResult", "directional_albedo", "normalized_albedo", "export_fitted_xml"]

PLUGIN_NAME = "phongval_phong"
PHONG_VARIANTS = ("classic", "normalized", "blinn")
DEFAULT_VARIANTS = ("scalar_rgb", "llvm_ad_rgb")  # the Mitsuba variants phongval renders and loads scenes with
ALBEDO_SIGNIFICANCE = 3.0  # standard errors above 1 before a directional albedo is flagged as exceeding 1

_REGISTERED: dict[str, type] = {}


def lobe_weights(k_d_mean: float, k_s_mean: float, n: float, variant: str) -> tuple[float, float]:
    """Cheap albedo estimates (w_d, w_s) of the diffuse part and the lobe, from the parameters alone (means over the
    RGB channels). classic: pi K_D and K_S 2 pi / (n + 1) (the integral of cos^n over the hemisphere about the
    mirror direction); normalized: k_d and k_s (the albedos at normal incidence); blinn: pi K_D and
    K_S 8 pi / (n + 2) (the integral of (N.H)^n over wo at normal incidence, dwo = 4 (wo.H) dH)."""
    if variant == "classic":
        return math.pi * k_d_mean, k_s_mean * 2 * math.pi / (n + 1)
    if variant == "normalized":
        return k_d_mean, k_s_mean
    if variant == "blinn":
        return math.pi * k_d_mean, k_s_mean * 8 * math.pi / (n + 2)
    raise InputError(f"{PLUGIN_NAME}: variant: expected one of {', '.join(PHONG_VARIANTS)}, got {variant!r}")


def _plugin_class(m):  # a class factory: its length is the plugin class's methods, each short
    """The plugin class for one Mitsuba variant module `m` (mitsuba.scalar_rgb, mitsuba.llvm_ad_rgb, ...)."""
    import drjit as dr  # Mitsuba's array library: only needed where the plugin is built
    import mitsuba  # the variant-independent enums (BSDFFlags, ParamFlags) live in the top-level module

    flags = mitsuba.BSDFFlags
    diffuse_flags = flags.DiffuseReflection | flags.FrontSide
    glossy_flags = flags.GlossyReflection | flags.FrontSide
    inv_pi = 1.0 / math.pi
    inv_2pi = 0.5 / math.pi

    def log1p(x):
        # log(1 + x) without cancellation near x = 0 (Goldberg's correction); drjit has no log1p
        # (both sides of a select are evaluated, in scalar variants with Python floats: no division by 0)
        u = 1.0 + x
        exact = u == 1.0
        return dr.select(exact, x, dr.log(dr.select(exact, 2.0, u)) * (x / dr.select(exact, 1.0, u - 1.0)))

    def expm1(x):
        # exp(x) - 1 without cancellation near x = 0 (Kahan's correction); drjit has no expm1
        u = dr.exp(x)
        plain = (u == 1.0) | (u == 0.0)
        safe = dr.select(plain, 2.0, u)
        return dr.select(u == 1.0, x, dr.select(u == 0.0, -1.0, (safe - 1.0) * (x / dr.log(safe))))

    def pow1m(h, n):
        # (1 - h)^n as exp(n log1p(-h)), 0 where h >= 1: the caster's _pow1m
        inside = h < 1.0
        return dr.select(inside, dr.exp(n * log1p(-dr.select(inside, h, 0.0))), 0.0)

    def h_mirror(wi, wo):
        # 1 - V.R with R the mirror of wo (= 1 - wo.(mirror of wi)): |V - R|^2 / 2 from the vectors
        return 0.5 * (dr.square(wi.x + wo.x) + dr.square(wi.y + wo.y) + dr.square(wi.z - wo.z))

    def half_vector(wi, wo):
        return dr.normalize(wi + wo)

    def h_half(H):
        # 1 - N.H = |H - N|^2 / 2 for unit H
        return 0.5 * (dr.square(H.x) + dr.square(H.y) + dr.square(H.z - 1.0))

    class PhongvalPhong(m.BSDF):
        """The seed's Phong as a Mitsuba BSDF (see phongval.mitsuba_phong)."""

        plugin_name = PLUGIN_NAME

        def __init__(self, props):
            m.BSDF.__init__(self, props)
            variant = str(props.get("variant", "classic"))
            if variant not in PHONG_VARIANTS:
                raise InputError(f"{PLUGIN_NAME} {props.id() or ''}: variant: expected one of "
                                 f"{', '.join(PHONG_VARIANTS)}, got {variant!r}")
            n = float(props.get("n", 1.0))
            if not (math.isfinite(n) and n >= 0):
                raise InputError(f"{PLUGIN_NAME} {props.id() or ''}: n: expected a finite number >= 0, got {n!r}")
            self.phong_variant = variant
            self.k_d = props.get_unbounded_texture("k_d", 0.5)
            self.k_s = props.get_unbounded_texture("k_s", 0.0)
            self.n = m.Float(n)
            # sampling frozen at given values (phongval.fitting.transport): the sampled paths then do not depend on
            # the parameters, so a fixed-seed render is a smooth function of k_d, k_s and n; -1 follows them
            self.sampling_n = m.Float(float(props.get("sampling_n", -1.0)))
            self.sampling_weight = m.Float(float(props.get("sampling_weight", -1.0)))
            self.m_components = [diffuse_flags, glossy_flags]
            self.m_flags = diffuse_flags | glossy_flags
            if self.k_d.is_spatially_varying() or self.k_s.is_spatially_varying():
                self.m_flags = self.m_flags | flags.SpatiallyVarying
            self._update()

        def _update(self):
            kd = float(np.mean(np.array(self.k_d.mean(), dtype=np.float64)))
            ks = float(np.mean(np.array(self.k_s.mean(), dtype=np.float64)))
            self.n_value = float(np.array(self.n, dtype=np.float64).reshape(-1)[0])
            w_d, w_s = lobe_weights(kd, ks, self.n_value, self.phong_variant)
            self.spec_weight = 0.5 if w_d + w_s <= 0 else w_s / (w_d + w_s)
            fixed_w = float(np.array(self.sampling_weight, dtype=np.float64).reshape(-1)[0])
            fixed_n = float(np.array(self.sampling_n, dtype=np.float64).reshape(-1)[0])
            if 0.0 <= fixed_w <= 1.0:
                self.spec_weight = fixed_w
            self.n_sample = self.sampling_n if fixed_n >= 0 else self.n

        def phong_params(self):
            """(variant, k_d (3,), k_s (3,), n): the parameters as Mitsuba stores them, float64 (a textured k_d
            gives its mean texel). Read in the variant the object was made in."""
            return (self.phong_variant, _texture_rgb(mitsuba.traverse, self.k_d),
                    _texture_rgb(mitsuba.traverse, self.k_s), self.n_value)

        def traverse(self, cb):
            cb.put("k_d", self.k_d, mitsuba.ParamFlags.Differentiable)
            cb.put("k_s", self.k_s, mitsuba.ParamFlags.Differentiable)
            cb.put("n", self.n, mitsuba.ParamFlags.NonDifferentiable)
            cb.put("sampling_n", self.sampling_n, mitsuba.ParamFlags.NonDifferentiable)
            cb.put("sampling_weight", self.sampling_weight, mitsuba.ParamFlags.NonDifferentiable)

        def parameters_changed(self, keys=None):
            self._update()

        # ------------------------------------------------------------------------------------------ terms
        def _terms(self, wi, wo):
            """(diffuse, lobe) factors of eval: eval = k_d diffuse + k_s lobe."""
            cos_o = m.Frame3f.cos_theta(wo)
            if self.phong_variant == "blinn":
                return cos_o, pow1m(h_half(half_vector(wi, wo)), self.n)
            lobe = pow1m(h_mirror(wi, wo), self.n)
            if self.phong_variant == "classic":
                return cos_o, lobe
            return cos_o * inv_pi, lobe * ((self.n + 2.0) * inv_2pi) * cos_o

        def _lobe_pdf(self, wi, wo):
            ns = self.n_sample
            if self.phong_variant == "blinn":
                H = half_vector(wi, wo)
                return (ns + 1.0) * inv_2pi * pow1m(h_half(H), ns) / (4.0 * dr.maximum(dr.dot(wi, H), 1e-12))
            return (ns + 1.0) * inv_2pi * pow1m(h_mirror(wi, wo), ns)

        def _parts(self, ctx):
            has_d = ctx.is_enabled(flags.DiffuseReflection, 0)
            has_s = ctx.is_enabled(flags.GlossyReflection, 1)
            w = self.spec_weight if (has_d and has_s) else (1.0 if has_s else 0.0)
            return has_d, has_s, w

        def _eval(self, ctx, si, wo, active):
            has_d, has_s, _ = self._parts(ctx)
            ok = active & (m.Frame3f.cos_theta(si.wi) > 0) & (m.Frame3f.cos_theta(wo) > 0)
            diff, lobe = self._terms(si.wi, wo)
            value = m.Color3f(0.0)
            if has_d:
                value += self.k_d.eval(si, ok) * diff
            if has_s:
                value += self.k_s.eval(si, ok) * lobe
            return dr.select(ok, value, 0.0)

        def _pdf(self, ctx, si, wo, active):
            has_d, has_s, w = self._parts(ctx)
            ok = active & (m.Frame3f.cos_theta(si.wi) > 0) & (m.Frame3f.cos_theta(wo) > 0)
            p = m.Float(0.0)
            if has_d:
                p += (1.0 - w) * m.Frame3f.cos_theta(wo) * inv_pi
            if has_s:
                p += w * self._lobe_pdf(si.wi, wo)
            return dr.select(ok, p, 0.0)

        # --------------------------------------------------------------------------------- BSDF interface
        def eval(self, ctx, si, wo, active=True):
            return self._eval(ctx, si, wo, active)

        def pdf(self, ctx, si, wo, active=True):
            return self._pdf(ctx, si, wo, active)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self._eval(ctx, si, wo, active), self._pdf(ctx, si, wo, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            has_d, has_s, w = self._parts(ctx)
            wi = si.wi
            active = active & (m.Frame3f.cos_theta(wi) > 0)
            spec = sample1 < w
            wo_d = m.warp.square_to_cosine_hemisphere(sample2)
            # cos(alpha) = u^(1/(n+1)) with u = 1 - sample2.x in (0, 1]: 1 - cos(alpha) = -expm1(log(u) / (n+1))
            h = -expm1(dr.log(1.0 - sample2.x) / (self.n_sample + 1.0))
            sin_a = dr.safe_sqrt(h * (2.0 - h))
            sin_p, cos_p = dr.sincos(2.0 * dr.pi * sample2.y)
            local = m.Vector3f(sin_a * cos_p, sin_a * sin_p, 1.0 - h)
            if self.phong_variant == "blinn":
                wi_h = dr.dot(wi, local)
                wo_s = 2.0 * wi_h * local - wi
                spec_ok = wi_h > 0
            else:
                wo_s = m.Frame3f(m.Vector3f(-wi.x, -wi.y, wi.z)).to_world(local)
                spec_ok = None
            wo = dr.select(spec, wo_s, wo_d)
            ok = active & (m.Frame3f.cos_theta(wo) > 0)
            if spec_ok is not None:  # a half vector facing away from wi reflects wi below the surface
                ok = ok & dr.select(spec, spec_ok, True)
            pdf = self._pdf(ctx, si, wo, ok)
            value = self._eval(ctx, si, wo, ok)
            ok = ok & (pdf > 0)
            bs = dr.zeros(m.BSDFSample3f)
            bs.wo = wo
            bs.pdf = dr.select(ok, pdf, 0.0)
            bs.eta = 1.0
            bs.sampled_component = dr.select(spec, m.UInt32(1), m.UInt32(0))
            bs.sampled_type = dr.select(spec, m.UInt32(+flags.GlossyReflection), m.UInt32(+flags.DiffuseReflection))
            return bs, dr.select(ok, value / dr.select(ok, pdf, 1.0), 0.0)

        def to_string(self):
            return (f"PhongvalPhong[variant={self.phong_variant}, k_d={self.k_d}, k_s={self.k_s}, "
                    f"n={self.n_value}]")

    return PhongvalPhong


def register(variant: str | None = None) -> tuple[str, ...]:
    """Register ``phongval_phong`` with Mitsuba for `variant` (e.g. "llvm_ad_rgb"); with None, for every variant
    phongval uses (DEFAULT_VARIANTS) and the one currently set, if any. Idempotent: a variant already registered is
    left alone. Only RGB variants are supported (the parameters are RGB). Returns the variants registered now or
    before."""
    import mitsuba  # heavy, and only needed when a plugin is registered

    wanted = [variant] if variant is not None else list(DEFAULT_VARIANTS) + [v for v in (mitsuba.variant(),) if v]
    for v in wanted:
        if v in _REGISTERED:
            continue
        if v not in mitsuba.variants():
            raise InputError(f"{PLUGIN_NAME}: variant {v!r} is not a Mitsuba variant; expected one of "
                             f"{', '.join(sorted(mitsuba.variants()))}")
        if not v.endswith("_rgb"):
            if variant is None:
                continue  # the current variant is not one the plugin supports: the others are still registered
            raise InputError(f"{PLUGIN_NAME}: variant {v!r} is not supported; expected an RGB variant (*_rgb)")
        m = importlib.import_module(f"mitsuba.{v}")
        cls = _plugin_class(m)
        m.register_bsdf(PLUGIN_NAME, lambda props, cls=cls: cls(props))
        _REGISTERED[v] = cls
    return tuple(v for v in wanted if v in _REGISTERED)


def registered_variants() -> tuple[str, ...]:
    """The Mitsuba variants the plugin is registered for in this process."""
    return tuple(_REGISTERED)


def phong_params_of(bsdf) -> tuple[str, np.ndarray, np.ndarray, float] | None:
    """(variant, k_d (3,), k_s (3,), n) of a ``phongval_phong`` BSDF object (its `phong_params()`), or None when
    `bsdf` is not the plugin. k_d and k_s float64; a texture gives its mean texel."""
    read = getattr(bsdf, "phong_params", None)
    return read() if callable(read) and getattr(bsdf, "plugin_name", None) == PLUGIN_NAME else None


def _texture_rgb(traverse, texture) -> np.ndarray:
    """The RGB value of a texture, (3,) float64: a constant's value, a bitmap's mean texel (read with traverse)."""
    p = traverse(texture)
    if "value" in p.keys():
        v = np.array(p["value"], dtype=np.float64).reshape(-1)
    elif "data" in p.keys():
        d = np.array(p["data"], dtype=np.float64)
        v = d.reshape(-1, d.shape[-1]).mean(axis=0)[:3]
    else:
        v = np.array(texture.mean(), dtype=np.float64).reshape(-1)
    return np.repeat(v, 3) if v.size == 1 else v


# ------------------------------------------------------------------------------------------ directional albedo
@dataclass(frozen=True)
class AlbedoResult:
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


def directional_albedo(k_d, k_s, n: float, variant: str = "classic", theta_i: float = 0.0,
                       samples: int = 1 << 20, seed: int = 0, mitsuba_variant: str | None = None) -> AlbedoResult:
    """The directional albedo int f cos(theta_o) dwo of the plugin with these parameters, at incidence theta_i
    (degrees), estimated with the plugin's own importance sampling in Mitsuba (a JIT variant; `mitsuba_variant`
    None chooses as phongval's references do). k_d, k_s: a number or RGB."""
    from ._mitsuba import choose_variant, mitsuba

    if variant not in PHONG_VARIANTS:
        raise InputError(f"directional_albedo: variant: expected one of {', '.join(PHONG_VARIANTS)}, got {variant!r}")
    if not 0.0 <= theta_i < 90.0:
        raise InputError(f"directional_albedo: theta_i: expected degrees in [0, 90), got {theta_i!r}")
    if samples < 2:
        raise InputError(f"directional_albedo: samples: expected at least 2, got {samples}")
    v = choose_variant(mitsuba_variant)
    if v.startswith("scalar"):
        raise InputError(f"directional_albedo: Mitsuba variant {v!r} is scalar; expected a JIT variant "
                         f"(llvm_ad_rgb)")
    mi = mitsuba(v)
    register(v)
    import drjit as dr  # Mitsuba's array library, with the variant just set

    bsdf = mi.load_dict({"type": PLUGIN_NAME, "k_d": _rgb_dict(k_d), "k_s": _rgb_dict(k_s), "n": float(n),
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
    return AlbedoResult(variant=variant, theta_i=float(theta_i), albedo=mean, stderr=err, samples=int(samples),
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


def _rgb_dict(v) -> dict:
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.size != 3 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(f"{PLUGIN_NAME}: expected a finite non-negative number or [r, g, b], got {v!r}")
    return {"type": "rgb", "value": [float(x) for x in arr]}


# ---------------------------------------------------------------------------------------------- export
def _fmt(x: float) -> str:
    return repr(float(x))


def _plugin_element(name: str | None, params, variant: str) -> ET.Element:
    el = ET.Element("bsdf", {"type": PLUGIN_NAME})
    if name is not None:
        el.set("id", name)
    for key, val in (("k_d", params.k_d), ("k_s", params.k_s)):
        ET.SubElement(el, "rgb", {"name": key, "value": ", ".join(_fmt(x) for x in np.asarray(val).reshape(-1))})
    ET.SubElement(el, "float", {"name": "n", "value": _fmt(params.shininess)})
    ET.SubElement(el, "string", {"name": "variant", "value": variant})
    return el


def _replace_bsdf(old: ET.Element, name: str | None, params, variant: str) -> ET.Element:
    """The replacement of BSDF element `old`: the plugin, inside `old`'s twosided wrapper when it has one (the
    caster's two-sided materials flip N towards the viewer, as twosided does)."""
    if old.get("type") == "twosided":
        wrapper = ET.Element("bsdf", {k: v for k, v in old.attrib.items()})
        wrapper.append(_plugin_element(None, params, variant))
        wrapper.tail = old.tail
        return wrapper
    new = _plugin_element(name if old.get("id") is not None else None, params, variant)
    new.tail = old.tail
    return new


def export_fitted_xml(scene_xml_path: str, params_by_material: dict, out_path: str, variant: str = "classic",
                      relative_to: str | None = None, shape_materials=None, parameters=(),
                      group_members: dict[str, int] | None = None) -> str:
    """Write `scene_xml_path` to `out_path` with every material in `params_by_material` ({material name:
    PhongParams}) replaced by ``phongval_phong`` with its K_D, K_S and n (K_A and K_E are left out: the path tracer
    does the interreflection, and emission stays with the scene's emitters). Material names are phongval's
    (phongval.scene): a BSDF's id, or for a shape with a material of its own (an unnamed BSDF, Mitsuba's default
    diffuse, an emitting shape) the name in `shape_materials` (a sequence: the material name of shape i of
    Mitsuba's Scene.shapes(), from `Scene.shape_materials()`); without it such a shape is named by its id.
    Materials not listed keep their BSDFs. The scene is written as one file: its `<include>`s are inlined
    (phongval.scene.xml) and its search folders given as `<path>`s, so the materials of included files are
    replaced too; relative file names are rewritten relative to out_path's folder (or to `relative_to`, for a file
    written into a staging folder and moved there later). parameters : the load-time `$name` values, written as the
    file's `<default>`s. Written atomically. Returns out_path.

    group_members: {material name: k} for a material that is the unnamed BSDF of a shape inside a `shapegroup`,
    k the shape's number among the file's shape groups' shapes in the file's order (`TriangleMesh.member`); such a
    BSDF is replaced where it is, so every instance of the group shows the fitted material."""
    from .imageio import write_text

    if variant not in PHONG_VARIANTS:
        raise InputError(f"export_fitted_xml: variant: expected one of {', '.join(PHONG_VARIANTS)}, got {variant!r}")
    if not os.path.isfile(scene_xml_path):
        raise InputError(f"{scene_xml_path}: scene file not found")
    for name, p in params_by_material.items():
        for key in ("k_d", "k_s", "shininess"):
            if not hasattr(p, key):
                raise InputError(f"export_fitted_xml: material {name!r}: expected PhongParams, got "
                                 f"{type(p).__name__}")
    try:
        expanded = expand_scene_xml(scene_xml_path, parameters)
    except SceneError as exc:
        raise InputError(str(exc)) from None
    root = expanded.root
    done = _replace_materials(root, dict(params_by_material), variant, shape_materials, group_members)
    missing = [k for k in params_by_material if k not in done]
    if missing:
        raise InputError(f"{scene_xml_path}: material {missing[0]!r}: no such BSDF id or shape with a material of "
                         f"its own in the scene; expected one of the scene's materials")
    out_dir = os.path.abspath(relative_to) if relative_to else os.path.dirname(os.path.abspath(out_path))
    _relocate(root, expanded, out_dir)
    ET.indent(root, space="    ")  # the replaced elements come in unindented; the bundled scenes use 4 spaces
    text = ET.tostring(root, encoding="unicode")
    write_text(out_path, '<?xml version="1.0" encoding="utf-8"?>\n'
               f"<!-- {os.path.basename(scene_xml_path)} with fitted materials replaced by {PLUGIN_NAME} "
               f"({variant}): {', '.join(sorted(done))} -->\n" + text + "\n")
    return out_path


def _replace_materials(root: ET.Element, todo: dict, variant: str, shape_materials, group_members=None) -> set[str]:
    """Replace, in place, each BSDF declared with an id in `todo`, each shape group's unnamed BSDF named in
    `group_members` (see export_fitted_xml), and each shape whose own material is in `todo`. The tree has its
    includes inlined, so the groups' numbering is the whole scene's. Returns the names replaced."""
    done: set[str] = set()
    by_member = {k: name for name, k in (group_members or {}).items() if name in todo}
    members = [c for g in root.iter("shape") if g.get("type") == "shapegroup" for c in g if c.tag == "shape"]
    for k, name in by_member.items():
        inner = [j for j, c in enumerate(members[k]) if c.tag == "bsdf" and c.get("id") is None
                 ] if k < len(members) else []  # a named BSDF is found by its id below
        if inner:
            members[k][inner[0]] = _replace_bsdf(members[k][inner[0]], None, todo[name], variant)
            done.add(name)
    declared = {el.get("id") for el in root.iter("bsdf") if el.get("id")}

    def walk(parent):
        for i, child in enumerate(list(parent)):
            if child.tag == "bsdf" and child.get("id") in todo and child.get("id") not in done:
                name = child.get("id")
                parent[i] = _replace_bsdf(child, name, todo[name], variant)
                done.add(name)
                continue
            walk(child)

    walk(root)
    for k, shape in enumerate(shape_elements(root)):
        key = shape.get("id") if shape_materials is None else (
            shape_materials[k] if k < len(shape_materials) else None)
        if key in todo and key not in done and key not in declared:
            _replace_shape_bsdf(root, shape, todo[key], variant)
            done.add(key)
    return done


def _replace_shape_bsdf(root: ET.Element, shape: ET.Element, params, variant: str) -> None:
    """Give `shape` alone the plugin: its nested BSDF replaced, a shared one by reference or Mitsuba's default
    diffuse replaced by a BSDF of its own (inside the shared BSDF's twosided wrapper when it has one)."""
    inner = [j for j, c in enumerate(shape) if c.tag in ("bsdf", "ref")]
    old = shape[inner[0]] if inner else None
    if old is not None and old.tag == "bsdf":
        shape[inner[0]] = _replace_bsdf(old, None, params, variant)
        return
    new = _plugin_element(None, params, variant)
    if old is None:
        shape.append(new)
        return
    ref = _find_bsdf(root, old.get("id"))
    if ref is not None and ref.get("type") == "twosided":
        new = _replace_bsdf(ref, None, params, variant)
    new.tail = old.tail
    shape[inner[0]] = new


def _relocate(root: ET.Element, expanded, out_dir: str) -> None:
    """Make the tree read the same files from `out_dir`: relative file names resolved as Mitsuba resolves them
    and rewritten relative to out_dir, the search folders given as <path>s (in Mitsuba's order: each <path> is
    prepended, so the first to search comes last), and the load-time values as <default>s."""
    for el in root.iter():
        attr = "value" if el.tag == "string" and el.get("name") == "filename" else (
            "filename" if el.tag == "spectrum" and el.get("filename") else None)
        value = el.get(attr) if attr else None
        if value and not os.path.isabs(value):
            found = resolve(substitute(value, expanded.values), expanded.search_dirs)
            if found is not None and "$" not in value:
                el.set(attr, os.path.relpath(found, out_dir))
    for d in reversed(expanded.search_dirs):
        path_el = ET.Element("path", {"value": os.path.relpath(d, out_dir)})
        root.insert(0, path_el)
    defaults = {el.get("name"): el for el in root.iter("default")}
    for name, value in expanded.values.items():
        if name in defaults:
            defaults[name].set("value", value)
        else:
            root.insert(0, ET.Element("default", {"name": name, "value": value}))


def _find_bsdf(root: ET.Element, bsdf_id: str | None) -> ET.Element | None:
    if bsdf_id is None:
        return None
    for el in root.iter("bsdf"):
        if el.get("id") == bsdf_id:
            return el
    return None
