"""Each BSDF as phongval reads it: its parameters, whether Phong can be fitted to it, and starting values.

The starting values are a documented heuristic, not a fit: diffuse rho -> K_D = K_A = rho/pi; rough BSDFs -> K_S
and n from the microfacet peak (Fresnel's F0 and Walter et al. 2007's exponent); smooth plastic's delta lobe is
invisible under delta lights (K_S = 0). The wrappers twosided, mask (opacity 1) and blendbsdf (a constant weight)
are seen through. A material phongval cannot fit is a reading with fittable False and the reason, never an
exception."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .._mitsuba import clean_mitsuba_message
from .model import Material, PhongParams, vector
from .traverse import ParameterReader, child_objects, format_rgb


def _fresnel_conductor_f0(eta: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Normal-incidence reflectance of a conductor of complex index eta + ik."""
    return ((eta - 1) ** 2 + k ** 2) / ((eta + 1) ** 2 + k ** 2)


def _phong_lobe(f0: np.ndarray, alpha: float) -> tuple[np.ndarray, float]:
    """Starting K_S and n for a microfacet lobe of roughness alpha and normal-incidence reflectance f0.

    At the mirror direction with normal incidence, F D G / (4 cos_o) with D(h = n) = 1/(pi alpha^2) (Beckmann and
    GGX alike) and G ~ 1 gives f0 / (4 pi alpha^2) per unit I_L: that is K_S. The Blinn-Phong exponent is
    about 2/alpha^2 - 2 (Walter et al. 2007) and the mirror-vector exponent about a quarter of it."""
    alpha = max(float(alpha), 1e-4)
    k_s = f0 / (4 * math.pi * alpha ** 2)
    n = max(1.0, (2 / alpha ** 2 - 2) / 4)
    return k_s, n


_PLUGINS = {
    "SmoothDiffuse": "diffuse", "RoughPlastic": "roughplastic", "SmoothPlastic": "plastic",
    "RoughConductor": "roughconductor", "SmoothConductor": "conductor", "Principled": "principled",
    "SmoothDielectric": "dielectric", "RoughDielectric": "roughdielectric", "ThinDielectric": "thindielectric",
    "TwoSidedBRDF": "twosided", "TwoSided": "twosided", "BlendBSDF": "blendbsdf", "MaskBSDF": "mask", "NullBSDF": "null",
    "BumpMap": "bumpmap", "NormalMap": "normalmap", "PrincipledThin": "principledthin",
}


# wrappers phongval does not see through, each with the reason it cannot
_OPAQUE_WRAPPERS = {"bumpmap": "it perturbs the shading normals, which the caster does not reproduce",
                    "normalmap": "it replaces the shading normals, which the caster does not reproduce"}


@dataclass(frozen=True)
class BSDFReading:
    """What phongval reads from one BSDF: plugin name, parameters read back, the starting Phong parameters (a
    documented heuristic, not a fit), a display colour (3,), whether Phong can be fitted to it (else the reason),
    and one note per textured value replaced by its mean."""
    plugin: str
    params: dict
    phong: PhongParams
    color: np.ndarray
    fittable: bool = True
    reason: str = ""
    texture_notes: tuple[str, ...] = ()


def _diffuse(r: ParameterReader, plugin: str, info: dict, desc: str):
    rho = r.rgb("reflectance", 0.5)
    info["reflectance"] = rho.tolist()
    return PhongParams(k_a=rho / math.pi, k_d=rho / math.pi), rho, True, ""


def _plastic(r: ParameterReader, plugin: str, info: dict, desc: str):
    """Smooth plastic: a Fresnel-weighted diffuse base and a delta lobe (K_S = 0); rough: a microfacet lobe."""
    rho = r.rgb("diffuse_reflectance", 0.5)
    spec = r.rgb("specular_reflectance", 1.0)
    eta = r.scalar("eta", 1.49)
    f0 = ((eta - 1) / (eta + 1)) ** 2 * spec
    info.update(diffuse_reflectance=rho.tolist(), eta=eta)
    if plugin == "plastic":
        return PhongParams(k_a=rho / math.pi, k_d=rho / math.pi), rho, True, ""
    alpha = r.scalar("alpha", 0.1)
    info.update(alpha=alpha, distribution="ggx" if "ggx" in desc else "beckmann")
    k_s, n = _phong_lobe(f0, alpha)
    return PhongParams(k_a=rho / math.pi, k_d=rho / math.pi, k_s=k_s, shininess=n), rho, True, ""


def _conductor(r: ParameterReader, plugin: str, info: dict, desc: str):
    eta = r.rgb("eta", 0.0)
    k = r.rgb("k", 1.0)
    spec = r.rgb("specular_reflectance", 1.0)
    f0 = _fresnel_conductor_f0(eta, k) * spec
    info.update(eta=eta.tolist(), k=k.tolist())
    if plugin == "conductor":
        return (PhongParams(), f0, False,
                "smooth conductor: a delta lobe, invisible under point, spot and directional lights")
    au = r.scalar("alpha_u", r.scalar("alpha", 0.1))
    av = r.scalar("alpha_v", au)
    alpha = math.sqrt(au * av)
    info.update(alpha=alpha, distribution="ggx" if "ggx" in desc else "beckmann")
    k_s, n = _phong_lobe(f0, alpha)
    return PhongParams(k_s=k_s, shininess=n), f0, True, ""


def _principled(r: ParameterReader, plugin: str, info: dict, desc: str):
    base = r.rgb("base_color", 0.5)
    rough = r.scalar("roughness", 0.5)
    metallic = r.scalar("metallic", 0.0)
    specular = r.scalar("specular", 0.5)
    alpha = max(0.001, rough ** 2)
    f0 = (1 - metallic) * 0.08 * specular + metallic * base
    k_d = (1 - metallic) * base / math.pi
    k_s, n = _phong_lobe(f0, alpha)
    info.update(base_color=base.tolist(), roughness=rough, metallic=metallic, specular=specular)
    return PhongParams(k_a=k_d, k_d=k_d, k_s=k_s, shininess=n), base, True, ""


def _transmissive(r: ParameterReader, plugin: str, info: dict, desc: str):
    info["eta"] = r.scalar("eta", 1.5)
    return PhongParams(), vector(0.0), False, f"{plugin}: transmission has no Phong analogue"


# plugin -> reader(ParameterReader, plugin, info to fill, Mitsuba's description) -> (phong, colour, fittable, reason)
_BSDF_READERS = {"diffuse": _diffuse, "plastic": _plastic, "roughplastic": _plastic, "conductor": _conductor,
                 "roughconductor": _conductor, "principled": _principled, "dielectric": _transmissive,
                 "roughdielectric": _transmissive, "thindielectric": _transmissive, "null": _transmissive}


def phong_from_bsdf(mi, bsdf, where: str = "bsdf") -> BSDFReading:
    """Read a one-sided Mitsuba BSDF (wrappers are handled by `read_bsdf`).

    The starting values are a documented heuristic, not a fit: diffuse rho -> K_D = K_A = rho/pi; rough BSDFs ->
    K_S and n from the microfacet peak (`_phong_lobe`); smooth plastic's delta lobe is invisible under delta lights
    (K_S = 0). A BSDF without a Phong analogue is a reading with fittable False and the reason."""
    read = getattr(bsdf, "phong_params", None)  # phongval's own plugin (phongval.reference.phong_bsdf)
    if callable(read):  # its classic variant is the caster's Phong: K_D, K_S and n read back exactly
        variant, k_d, k_s, n = read()
        info = {"variant": variant, "k_d": k_d.tolist(), "k_s": k_s.tolist(), "n": n}
        if variant == "normalized":  # f = k_d/pi + k_s (n+2)/(2 pi) cos^n: the lobe's peak at cos(theta_o) = 1
            k_d, k_s = k_d / math.pi, k_s * (n + 2) / (2 * math.pi)
        elif variant == "blinn":  # the mirror-vector exponent is about a quarter of the half-vector one
            n = n / 4
        return BSDFReading(bsdf.plugin_name, info, PhongParams(k_d=k_d, k_s=k_s, shininess=n), vector(math.pi * k_d))
    cls = bsdf.class_name()
    plugin = _PLUGINS.get(cls, cls)
    r = ParameterReader(mi, bsdf, where)
    info: dict = {}
    reader = _BSDF_READERS.get(plugin)
    if reader is not None:
        phong, color, fittable, reason = reader(r, plugin, info, str(bsdf))
    elif plugin in _OPAQUE_WRAPPERS:
        phong, color, fittable, reason = (PhongParams(), vector(0.0), False, f"{plugin}: a wrapper phongval does not "
                                          f"see through; {_OPAQUE_WRAPPERS[plugin]}")
    else:
        phong, color, fittable, reason = PhongParams(), vector(0.0), False, f"{plugin}: no Phong analogue in phongval"
    return BSDFReading(plugin, info, phong, vector(color), fittable, reason, tuple(r.notes))


def _blend(a: BSDFReading, b: BSDFReading, w: float) -> PhongParams:
    """The documented Phong starting value of blendbsdf (1 - w) a + w b: the K terms blend linearly (Phong is
    linear in them, so the diffuse part is exact); a blend of two lobes is not a Phong lobe, so n is the one of the
    child with the larger share of K_S."""
    pa, pb = a.phong, b.phong
    sa, sb = (1 - w) * float(np.mean(pa.k_s)), w * float(np.mean(pb.k_s))
    return PhongParams(k_e=(1 - w) * pa.k_e + w * pb.k_e, k_a=(1 - w) * pa.k_a + w * pb.k_a,
                       k_d=(1 - w) * pa.k_d + w * pb.k_d, k_s=(1 - w) * pa.k_s + w * pb.k_s,
                       shininess=pa.shininess if sa >= sb else pb.shininess)


def read_bsdf(mi, bsdf, where: str = "bsdf") -> tuple[BSDFReading, bool]:
    """(reading, twosided) of a BSDF, seeing through the wrappers phongval understands:
    - twosided: the front BSDF, used on both sides (a different back BSDF is not fittable: one Phong material
      cannot be two);
    - mask: opacity 1 is its nested BSDF; any other opacity is a see-through cut-out, not fittable;
    - blendbsdf: a constant weight gives the blend of its two children (`_blend`); fittable when both are."""
    cls = bsdf.class_name()
    plugin = _PLUGINS.get(cls, cls)
    kids = dict(child_objects(mi, bsdf))
    wanted = {"twosided": ("brdf_0",), "mask": ("nested_bsdf",), "blendbsdf": ("bsdf_0", "bsdf_1")}.get(plugin, ())
    missing = [k for k in wanted if k not in kids]
    if missing:
        return BSDFReading(plugin, {}, PhongParams(), vector(0.0), False, f"{plugin} whose nested BSDF "
                           f"{missing[0]} Mitsuba's traversal does not show"), plugin == "twosided"
    if plugin == "twosided":
        front, back = kids["brdf_0"], kids.get("brdf_1")
        inner, _ = read_bsdf(mi, front, f"{where}.brdf_0")
        if back is not None and back is not front:
            inner = dataclasses.replace(inner, fittable=False, reason=f"twosided with a different back BSDF "
                                        f"({_PLUGINS.get(back.class_name(), back.class_name())}): one Phong "
                                        f"material cannot be two")
        return inner, True
    if plugin == "mask":
        r = ParameterReader(mi, bsdf, where)
        opacity = r.rgb("opacity", 1.0)
        inner, twosided = read_bsdf(mi, kids["nested_bsdf"], f"{where}.nested_bsdf")
        notes = inner.texture_notes + tuple(r.notes)
        if r.notes or np.any(opacity < 1):
            return dataclasses.replace(inner, fittable=False, texture_notes=notes, reason=(
                f"mask with opacity {format_rgb(opacity) if not r.notes else 'from a texture'}: a see-through cut-out, "
                f"which the caster's opaque surfaces cannot show")), twosided
        return dataclasses.replace(inner, texture_notes=notes), twosided
    if plugin == "blendbsdf":
        r = ParameterReader(mi, bsdf, where)
        w = r.scalar("weight", 0.5)
        (a, ta), (b, tb) = (read_bsdf(mi, kids[k], f"{where}.{k}") for k in ("bsdf_0", "bsdf_1"))
        notes = a.texture_notes + b.texture_notes + tuple(r.notes)
        params = {"weight": w, "bsdf_0": {"plugin": a.plugin, **a.params}, "bsdf_1": {"plugin": b.plugin, **b.params}}
        color = (1 - w) * a.color + w * b.color
        bad = [f"bsdf_{i} {x.plugin} ({x.reason})" for i, x in enumerate((a, b)) if not x.fittable]
        reason = f"blendbsdf of a child without a Phong analogue: {'; '.join(bad)}" if bad else ""
        if ta != tb:
            reason = reason or "blendbsdf of a one-sided and a two-sided BSDF: one Phong material cannot be both"
        return BSDFReading("blendbsdf", params, _blend(a, b, w), vector(color), not reason, reason, notes), ta and tb
    return phong_from_bsdf(mi, bsdf, where), False


def read_material(mi, bsdf, name: str, emitter=None) -> Material:
    """The Material of one shape's BSDF named `name`. An emitting shape's material gets K_E = its radiance and is
    not fitted: its pixels show the emitter, and no light of its own reaches its front."""
    try:
        reading, twosided = read_bsdf(mi, bsdf, name)
    except RuntimeError as exc:  # Mitsuba could not traverse it: this material is not fitted, the scene goes on
        reading, twosided = BSDFReading(_PLUGINS.get(bsdf.class_name(), bsdf.class_name()), {}, PhongParams(),
                                        vector(0.0), False, f"Mitsuba could not read its parameters back "
                                        f"({clean_mitsuba_message(exc)})"), False
    phong, fittable, reason = reading.phong, reading.fittable, reading.reason
    if emitter is not None:
        le = ParameterReader(mi, emitter, f"{name}.emitter").rgb("radiance", 0.0)
        phong = dataclasses.replace(phong, k_e=le)
        fittable, reason = False, (f"the shape of an area emitter (radiance {format_rgb(le)}): its pixels show the "
                                   f"emission, not reflected light")
    return Material(name=name, bsdf=reading.plugin, bsdf_params=reading.params, phong=phong, color=reading.color,
                    twosided=twosided, fittable=fittable, reason=reason, texture_notes=reading.texture_notes)
