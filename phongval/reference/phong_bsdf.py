"""The seed lecture's Phong model as a Mitsuba 3 BSDF plugin, ``phongval_phong``, and what goes with it.

The plugin evaluates exactly the function the ray caster evaluates (phongval/caster/shading.py). Mitsuba's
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

import numpy as np

from ..errors import InputError, SceneError
from ..scene.xml import BsdfElement, rewrite_bsdfs

PLUGIN_NAME = "phongval_phong"


PHONG_VARIANTS = ("classic", "normalized", "blinn")


DEFAULT_VARIANTS = ("scalar_rgb", "llvm_ad_rgb")  # the Mitsuba variants phongval renders and loads scenes with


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
        """The seed's Phong as a Mitsuba BSDF (see phongval.reference.phong_bsdf)."""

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


def rgb_dict(v) -> dict:
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.size != 3 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(f"{PLUGIN_NAME}: expected a finite non-negative number or [r, g, b], got {v!r}")
    return {"type": "rgb", "value": [float(x) for x in arr]}


# ---------------------------------------------------------------------------------------------- export
def _fmt(x: float) -> str:
    return repr(float(x))


def plugin_element(params, variant: str = "classic") -> BsdfElement:
    """The ``phongval_phong`` BSDF of PhongParams `params` (its K_D, K_S and n) for a scene file."""
    rgb = [("rgb", key, ", ".join(_fmt(x) for x in np.asarray(val).reshape(-1)))
           for key, val in (("k_d", params.k_d), ("k_s", params.k_s))]
    return BsdfElement(PLUGIN_NAME, (*rgb, ("float", "n", _fmt(params.shininess)), ("string", "variant", variant)))


def export_fitted_xml(scene_xml_path: str, params_by_material: dict, out_path: str, variant: str = "classic",
                      relative_to: str | None = None, shape_materials=None, parameters=(),
                      group_members: dict[str, int] | None = None) -> str:
    """Write `scene_xml_path` to `out_path` with every material in `params_by_material` ({material name:
    PhongParams}) replaced by ``phongval_phong`` with its K_D, K_S and n (K_A and K_E are left out: the path tracer
    does the interreflection, and emission stays with the scene's emitters). Materials not listed keep their BSDFs.
    The scene is written as one file (phongval.scene.xml.rewrite_bsdfs: includes inlined, search folders as
    `<path>`s, load-time `parameters` as `<default>`s, shape_materials and group_members as there), its relative
    file names rewritten relative to out_path's folder (or to `relative_to`, for a file written into a staging
    folder and moved there later). Written atomically. Returns out_path."""
    from ..imageio import write_text

    if variant not in PHONG_VARIANTS:
        raise InputError(f"export_fitted_xml: variant: expected one of {', '.join(PHONG_VARIANTS)}, got {variant!r}")
    if not os.path.isfile(scene_xml_path):
        raise InputError(f"{scene_xml_path}: scene file not found")
    for name, p in params_by_material.items():
        for key in ("k_d", "k_s", "shininess"):
            if not hasattr(p, key):
                raise InputError(f"export_fitted_xml: material {name!r}: expected PhongParams, got "
                                 f"{type(p).__name__}")
    out_dir = os.path.abspath(relative_to) if relative_to else os.path.dirname(os.path.abspath(out_path))
    try:
        bsdfs = {k: plugin_element(p, variant) for k, p in params_by_material.items()}
        text, done = rewrite_bsdfs(scene_xml_path, bsdfs, out_dir, shape_materials, parameters, group_members)
    except SceneError as exc:
        raise InputError(str(exc)) from None
    missing = [k for k in params_by_material if k not in done]
    if missing:
        raise InputError(f"{scene_xml_path}: material {missing[0]!r}: no such BSDF id or shape with a material of "
                         f"its own in the scene; expected one of the scene's materials")
    write_text(out_path, '<?xml version="1.0" encoding="utf-8"?>\n'
               f"<!-- {os.path.basename(scene_xml_path)} with fitted materials replaced by {PLUGIN_NAME} "
               f"({variant}): {', '.join(sorted(done))} -->\n" + text + "\n")
    return out_path
