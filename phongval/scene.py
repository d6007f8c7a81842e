"""The scene model: camera, lights, shapes and materials, loaded from Mitsuba 3 XML through Mitsuba itself.

Values are read back with ``mi.traverse`` (never parsed from the XML text), so Mitsuba and the ray caster see the
same numbers. Everything is a frozen dataclass; arrays are float64.

Units (the correspondence the fits rely on):
- point and spot lights: the seed's I_0 is Mitsuba's intensity (W/sr); attenuation 1/(c_a + l_a d + q_a d^2) with
  the physical default (0, 0, 1), so K_D (N.L) I_L equals a diffuse BSDF's radiance when K_D = rho/pi;
- directional: I_L = Mitsuba's irradiance (W/m^2), L = -direction;
- constant emitter of radiance L: the ambient I_AL = pi L, the irradiance an unoccluded surface receives, so a
  diffuse surface has K_A = rho/pi as well (exact only where nothing occludes the sky);
- area emitter of radiance L_e on a surface of area A: the surface gets I_E = L_e (seen from its front) and lights
  the scene as N patches, each the seed's spot light with sd = 1, a 90 degree cutoff and I_0 = L_e A / N.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import warnings
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError, SceneError

__all__ = [
    "Camera", "PointLight", "SpotLight", "DirectionalLight", "TriangleMesh", "Quadric", "PhongParams", "Material",
    "Scene", "load_scene", "x_fov_from", "SPOT_FALLOFFS", "DEFAULT_AREA_LIGHT_SAMPLES", "referenced_files",
    "file_digest",
]

DEFAULT_AREA_LIGHT_SAMPLES = 16
PHYSICAL_ATTENUATION = (0.0, 0.0, 1.0)
SPOT_FALLOFFS = ("mitsuba", "seed")
QUADRIC_KINDS = ("sphere", "disk", "cylinder")


def _vec(a, n=3) -> np.ndarray:
    out = np.array(a, dtype=np.float64).reshape(-1)
    if out.size == 1:
        out = np.repeat(out, n)
    out.setflags(write=False)
    return out


# ----------------------------------------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class Camera:
    """A Mitsuba `perspective` sensor.

    to_world : ndarray, shape (4, 4); columns 0..2 are camera left, up and view direction, column 3 the position.
    x_fov : horizontal field of view in degrees, after Mitsuba's fov_axis conversion.
    width, height : the rendered (crop) size in pixels; full_width, full_height : the film size; crop_offset : (x, y).
    """
    to_world: np.ndarray
    x_fov: float
    width: int
    height: int
    full_width: int
    full_height: int
    crop_offset: tuple[int, int] = (0, 0)
    near_clip: float = 1e-2
    far_clip: float = 1e4

    @property
    def origin(self) -> np.ndarray:
        return self.to_world[:3, 3]

    def with_resolution(self, width: int, height: int) -> "Camera":
        """The same camera rendering a full film of width x height pixels (fov along x kept)."""
        if width < 1 or height < 1:
            raise InputError(f"resolution: expected positive width and height, got {width}x{height}")
        return dataclasses.replace(self, width=width, height=height, full_width=width, full_height=height,
                                   crop_offset=(0, 0))


def x_fov_from(fov: float, fov_axis: str, width: int, height: int) -> float:
    """Mitsuba's conversion of (fov, fov_axis) to the horizontal fov in degrees (src/render/sensor.cpp)."""
    aspect = width / height
    t = math.tan(math.radians(fov) / 2)
    axis = fov_axis.lower()
    if axis == "x":
        return fov
    if axis == "y":
        return math.degrees(2 * math.atan(t * aspect))
    if axis == "diagonal":
        diagonal = 2 * t
        w = diagonal / math.sqrt(1 + 1 / aspect ** 2)
        return math.degrees(2 * math.atan(w / 2))
    if axis == "smaller":
        return x_fov_from(fov, "y", width, height) if aspect > 1 else fov
    if axis == "larger":
        return fov if aspect > 1 else x_fov_from(fov, "y", width, height)
    raise InputError(f"fov_axis: expected x, y, diagonal, smaller or larger, got {fov_axis!r}")


# ----------------------------------------------------------------------------------------------------------- lights
@dataclass(frozen=True)
class PointLight:
    """The seed's point light: I_L = I_0 / (c_a + l_a d + q_a d^2). intensity : (3,) RGB I_0."""
    name: str
    position: np.ndarray
    intensity: np.ndarray
    attenuation: tuple[float, float, float] = PHYSICAL_ATTENUATION


@dataclass(frozen=True)
class SpotLight:
    """A spot light. direction : unit axis D. Falloff models (`falloff`):
    - ``seed``: (D.L')^sd for theta <= cutoff, else 0 (L' = direction from the light to the point);
    - ``mitsuba``: 1 for theta <= beam_width, (cutoff - theta)/(cutoff - beam_width) up to cutoff, else 0.
    Angles in radians."""
    name: str
    position: np.ndarray
    direction: np.ndarray
    intensity: np.ndarray
    cutoff: float
    beam_width: float
    falloff: str = "mitsuba"
    sd: float = 1.0
    attenuation: tuple[float, float, float] = PHYSICAL_ATTENUATION
    area_source: str | None = None  # the emitting shape this patch stands for, if any

    def __post_init__(self):
        if self.falloff not in SPOT_FALLOFFS:
            raise InputError(f"spot light {self.name}: falloff must be one of {SPOT_FALLOFFS}, got {self.falloff!r}")


@dataclass(frozen=True)
class DirectionalLight:
    """A directional light: no attenuation. direction : unit vector the light travels along; L = -direction."""
    name: str
    direction: np.ndarray
    irradiance: np.ndarray


Light = PointLight | SpotLight | DirectionalLight


# ----------------------------------------------------------------------------------------------------------- shapes
@dataclass(frozen=True)
class TriangleMesh:
    """World-space triangles. vertices (V, 3) float64; faces (F, 3) int64; normals (V, 3) per-vertex shading
    normals or None (then the face normal is used)."""
    name: str
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None
    material: int
    index: int = -1  # position in Mitsuba's scene.shapes()


@dataclass(frozen=True)
class Quadric:
    """An analytic Mitsuba shape in its local frame, placed by to_world (4, 4): sphere = unit sphere at the origin,
    disk = unit disk in z = 0 with normal +z, cylinder = x^2 + y^2 = 1, 0 <= z <= 1 (normals outward)."""
    name: str
    kind: str
    to_world: np.ndarray
    material: int
    flip_normals: bool = False
    index: int = -1  # position in Mitsuba's scene.shapes()

    @property
    def from_world(self) -> np.ndarray:
        return np.linalg.inv(self.to_world)


# -------------------------------------------------------------------------------------------------------- materials
@dataclass(frozen=True)
class PhongParams:
    """The seed's Phong parameters of one material: K_E (emitted radiance), K_A, K_D, K_S (RGB), shininess n."""
    k_e: np.ndarray = field(default_factory=lambda: _vec(0.0))
    k_a: np.ndarray = field(default_factory=lambda: _vec(0.0))
    k_d: np.ndarray = field(default_factory=lambda: _vec(0.0))
    k_s: np.ndarray = field(default_factory=lambda: _vec(0.0))
    shininess: float = 1.0

    def __post_init__(self):
        for name in ("k_e", "k_a", "k_d", "k_s"):
            object.__setattr__(self, name, _vec(getattr(self, name)))
        object.__setattr__(self, "shininess", float(self.shininess))

    def to_dict(self) -> dict:
        return {"k_e": self.k_e.tolist(), "k_a": self.k_a.tolist(), "k_d": self.k_d.tolist(),
                "k_s": self.k_s.tolist(), "n": self.shininess}

    @classmethod
    def from_dict(cls, d: dict, where: str = "params", base: "PhongParams | None" = None) -> "PhongParams":
        """Parse {k_e, k_a, k_d, k_s: number or [r, g, b], n: number}; missing keys keep `base`'s values."""
        base = base or cls()
        known = {"k_e", "k_a", "k_d", "k_s", "n", "shininess"}
        unknown = set(d) - known
        if unknown:
            raise InputError(f"{where}: unknown key {sorted(unknown)[0]!r}; expected some of k_e, k_a, k_d, k_s, n")
        vals = {}
        for key in ("k_e", "k_a", "k_d", "k_s"):
            v = d.get(key, getattr(base, key))
            try:
                arr = np.array(v, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise InputError(f"{where}.{key}: expected a number or [r, g, b], got {v!r}") from None
            if arr.size not in (1, 3) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise InputError(f"{where}.{key}: expected a finite non-negative number or [r, g, b], got {v!r}")
            vals[key] = arr
        n = d.get("n", d.get("shininess", base.shininess))
        if not isinstance(n, (int, float)) or isinstance(n, bool) or not math.isfinite(n) or n < 0:
            raise InputError(f"{where}.n: expected a finite number >= 0, got {n!r}")
        return cls(**vals, shininess=float(n))


@dataclass(frozen=True)
class Material:
    """A material as seen by both renderers.

    bsdf : the Mitsuba plugin name (diffuse, roughplastic, ...); bsdf_params : its parameters as read back;
    phong : the starting Phong parameters derived from the BSDF (a starting point only, see `phong_from_bsdf`);
    color : (3,) display colour used by the `unlit` mode; fittable False with a `reason` for BSDFs with no Phong
    analogue; twosided : whether the back face reflects like the front.
    """
    name: str
    bsdf: str
    bsdf_params: dict
    phong: PhongParams
    color: np.ndarray
    twosided: bool = False
    fittable: bool = True
    reason: str = ""


# ------------------------------------------------------------------------------------------------------------ scene
@dataclass(frozen=True)
class Scene:
    """Everything both renderers need. ambient : (3,) the seed's I_AL. source_files : files the scene was read from
    (the XML and every file it references), for cache keys. integrator : the scene's own integrator plugin name."""
    camera: Camera
    lights: tuple
    meshes: tuple[TriangleMesh, ...]
    quadrics: tuple[Quadric, ...]
    materials: tuple[Material, ...]
    ambient: np.ndarray
    path: str = ""
    integrator: str = "path"
    integrator_params: dict = field(default_factory=dict)
    source_files: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    sample_count: int = 0  # the scene's own samples per pixel (its sensor's sampler)

    def material_index(self, name: str) -> int:
        for i, m in enumerate(self.materials):
            if m.name == name:
                return i
        raise InputError(f"material {name!r} not in scene {self.path}; it has "
                         f"{', '.join(m.name for m in self.materials)}")

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (lo, hi) of all geometry."""
        pts = [m.vertices for m in self.meshes]
        cube = np.array([[x, y, z, 1.0] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        for q in self.quadrics:
            pts.append((cube @ q.to_world.T)[:, :3])
        if not pts:
            o = self.camera.origin
            return o.copy(), o.copy()
        allp = np.concatenate(pts)
        return allp.min(axis=0), allp.max(axis=0)

    @property
    def extent(self) -> float:
        """The length of the bounds' diagonal (the scene's scale), never 0."""
        lo, hi = self.bounds
        d = float(np.linalg.norm(hi - lo))
        return d if d > 0 else max(1.0, float(np.abs(lo).max()))

    def with_params(self, params: dict[str, PhongParams]) -> "Scene":
        """A copy whose materials use the given Phong parameters (by material name)."""
        mats = []
        for m in self.materials:
            mats.append(dataclasses.replace(m, phong=params[m.name]) if m.name in params else m)
        return dataclasses.replace(self, materials=tuple(mats))


# ------------------------------------------------------------------------------------------------ reading Mitsuba
def _rgb(params, key: str, default=None) -> np.ndarray | None:
    """An RGB value from mi.traverse params: `key.value`, `key` itself, or the mean of a texture's `key.data`."""
    for k in (f"{key}.value", key):
        if k in params.keys():
            v = params[k]
            try:
                return _vec(list(v) if hasattr(v, "__len__") else float(v))
            except TypeError:
                return _vec(float(v))
    if f"{key}.data" in params.keys():
        data = np.array(params[f"{key}.data"], dtype=np.float64)
        return _vec(data.reshape(-1, data.shape[-1]).mean(axis=0)[:3])
    return None if default is None else _vec(default)


def _scalar(params, key: str, default: float) -> float:
    v = _rgb(params, key)
    return default if v is None else float(np.mean(v))


def _matrix(t) -> np.ndarray:
    m = np.array(t.matrix if hasattr(t, "matrix") else t, dtype=np.float64).reshape(4, 4)
    return m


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


def phong_from_bsdf(mi, bsdf) -> tuple[str, dict, PhongParams, np.ndarray, bool, str]:
    """(plugin, params, starting PhongParams, display colour, fittable, reason) for a one-sided Mitsuba BSDF.

    The starting values are a documented heuristic, not a fit: diffuse rho -> K_D = K_A = rho/pi; rough BSDFs ->
    K_S and n from the microfacet peak (`_phong_lobe`); smooth plastic's delta lobe is invisible under delta lights
    (K_S = 0)."""
    read = getattr(bsdf, "phong_params", None)  # phongval's own plugin (phongval.mitsuba_phong)
    if callable(read):  # its classic variant is the caster's Phong: K_D, K_S and n read back exactly
        variant, k_d, k_s, n = read()
        info = {"variant": variant, "k_d": k_d.tolist(), "k_s": k_s.tolist(), "n": n}
        if variant == "normalized":  # f = k_d/pi + k_s (n+2)/(2 pi) cos^n: the lobe's peak at cos(theta_o) = 1
            k_d, k_s = k_d / math.pi, k_s * (n + 2) / (2 * math.pi)
        elif variant == "blinn":  # the mirror-vector exponent is about a quarter of the half-vector one
            n = n / 4
        return bsdf.plugin_name, info, PhongParams(k_d=k_d, k_s=k_s, shininess=n), math.pi * k_d, True, ""
    cls = bsdf.class_name()
    plugin = _PLUGINS.get(cls, cls)
    p = mi.traverse(bsdf)
    desc = str(bsdf)
    info: dict = {}
    zero = _vec(0.0)
    if plugin == "diffuse":
        rho = _rgb(p, "reflectance", 0.5)
        info["reflectance"] = rho.tolist()
        return plugin, info, PhongParams(k_a=rho / math.pi, k_d=rho / math.pi), rho, True, ""
    if plugin in ("roughplastic", "plastic"):
        rho = _rgb(p, "diffuse_reflectance", 0.5)
        spec = _rgb(p, "specular_reflectance", 1.0)
        eta = _scalar(p, "eta", 1.49)
        f0 = ((eta - 1) / (eta + 1)) ** 2 * spec
        info.update(diffuse_reflectance=rho.tolist(), eta=eta)
        if plugin == "plastic":
            return plugin, info, PhongParams(k_a=rho / math.pi, k_d=rho / math.pi), rho, True, ""
        alpha = _scalar(p, "alpha", 0.1)
        info.update(alpha=alpha, distribution="ggx" if "ggx" in desc else "beckmann")
        k_s, n = _phong_lobe(f0, alpha)
        return plugin, info, PhongParams(k_a=rho / math.pi, k_d=rho / math.pi, k_s=k_s, shininess=n), rho, True, ""
    if plugin in ("roughconductor", "conductor"):
        eta = _rgb(p, "eta", 0.0)
        k = _rgb(p, "k", 1.0)
        spec = _rgb(p, "specular_reflectance", 1.0)
        f0 = _fresnel_conductor_f0(eta, k) * spec
        info.update(eta=eta.tolist(), k=k.tolist())
        if plugin == "conductor":
            return (plugin, info, PhongParams(), f0, False,
                    "smooth conductor: a delta lobe, invisible under point, spot and directional lights")
        au = _scalar(p, "alpha_u", _scalar(p, "alpha", 0.1))
        av = _scalar(p, "alpha_v", au)
        alpha = math.sqrt(au * av)
        info.update(alpha=alpha, distribution="ggx" if "ggx" in desc else "beckmann")
        k_s, n = _phong_lobe(f0, alpha)
        return plugin, info, PhongParams(k_s=k_s, shininess=n), f0, True, ""
    if plugin == "principled":
        base = _rgb(p, "base_color", 0.5)
        rough = _scalar(p, "roughness", 0.5)
        metallic = _scalar(p, "metallic", 0.0)
        specular = _scalar(p, "specular", 0.5)
        alpha = max(0.001, rough ** 2)
        f0 = (1 - metallic) * 0.08 * specular + metallic * base
        k_d = (1 - metallic) * base / math.pi
        k_s, n = _phong_lobe(f0, alpha)
        info.update(base_color=base.tolist(), roughness=rough, metallic=metallic, specular=specular)
        return plugin, info, PhongParams(k_a=k_d, k_d=k_d, k_s=k_s, shininess=n), base, True, ""
    if plugin in ("dielectric", "roughdielectric", "thindielectric", "null"):
        info["eta"] = _scalar(p, "eta", 1.5)
        return plugin, info, PhongParams(), zero, False, f"{plugin}: transmission has no Phong analogue"
    return plugin, info, PhongParams(), zero, False, f"{plugin}: no Phong analogue in phongval"


def _material_for(mi, bsdf, name: str) -> Material:
    twosided = False
    inner = bsdf
    if bsdf.class_name() in ("TwoSided", "TwoSidedBRDF"):
        twosided = True
        # mi.traverse names the wrapped BSDFs brdf_0 (front) and brdf_1 (back, the same object unless given)
        children = [c for c in _children(mi, bsdf)]
        inner = children[0] if children else bsdf
    plugin, info, phong, color, fittable, reason = phong_from_bsdf(mi, inner)
    if twosided and inner is bsdf:
        fittable, reason = False, "twosided BSDF whose inner BSDF could not be read"
    return Material(name=name, bsdf=plugin, bsdf_params=info, phong=phong, color=color, twosided=twosided,
                    fittable=fittable, reason=reason)


def _children(mi, obj):
    """The child objects of a Mitsuba object (via its traverse callback)."""
    out = []

    class _Cb(mi.TraversalCallback):
        def put_parameter(self, name, value, flags):
            pass

        def put_object(self, name, value, flags):
            out.append(value)

        def put(self, name, value, flags):
            if hasattr(value, "class_name"):
                out.append(value)

    try:
        obj.traverse(_Cb())
    except Exception:  # noqa: BLE001 - fall back to none; the caller reports it
        return []
    return [o for o in out if hasattr(o, "class_name") and o.class_name() != obj.class_name()]


def _tessellate_quadric(kind: str, to_world: np.ndarray, segments: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """A world-space triangle mesh approximating a quadric (used only to place area-light patches)."""
    if kind == "sphere":
        th = np.linspace(0, np.pi, segments // 2 + 1)
        ph = np.linspace(0, 2 * np.pi, segments + 1)
        T, P = np.meshgrid(th, ph, indexing="ij")
        local = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
        nr, nc = T.shape
    elif kind == "cylinder":
        z = np.array([0.0, 1.0])
        ph = np.linspace(0, 2 * np.pi, segments + 1)
        Z, P = np.meshgrid(z, ph, indexing="ij")
        local = np.stack([np.cos(P), np.sin(P), Z], -1).reshape(-1, 3)
        nr, nc = Z.shape
    else:  # disk
        r = np.linspace(0, 1, segments // 4 + 1)
        ph = np.linspace(0, 2 * np.pi, segments + 1)
        R, P = np.meshgrid(r, ph, indexing="ij")
        local = np.stack([R * np.cos(P), R * np.sin(P), 0 * R], -1).reshape(-1, 3)
        nr, nc = R.shape
    idx = np.arange(nr * nc).reshape(nr, nc)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    world = local @ to_world[:3, :3].T + to_world[:3, 3]
    v0, v1, v2 = world[faces[:, 0]], world[faces[:, 1]], world[faces[:, 2]]
    keep = np.linalg.norm(np.cross(v1 - v0, v2 - v0), axis=1) > 0
    return world, faces[keep]


def _radical_inverse2(i: np.ndarray) -> np.ndarray:
    """Van der Corput sequence in base 2."""
    i = i.astype(np.uint64)
    out = np.zeros(i.shape, dtype=np.float64)
    f = 0.5
    while np.any(i):
        out += f * (i & np.uint64(1))
        i >>= np.uint64(1)
        f *= 0.5
    return out


def area_light_patches(name: str, vertices: np.ndarray, faces: np.ndarray, radiance: np.ndarray, count: int,
                       flip: bool = False) -> tuple[SpotLight, ...]:
    """`count` stratified patches over a triangle mesh's area (a Hammersley set warped onto the triangles by area),
    each the seed's spot light with sd = 1 and a 90 degree cutoff along the face normal, I_0 = L_e A / count."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    cr = np.cross(v1 - v0, v2 - v0)
    areas = 0.5 * np.linalg.norm(cr, axis=1)
    total = float(areas.sum())
    if total <= 0:
        return ()
    normals = cr / np.maximum(np.linalg.norm(cr, axis=1, keepdims=True), 1e-300)
    if flip:
        normals = -normals
    cdf = np.concatenate([[0.0], np.cumsum(areas) / total])
    j = np.arange(count)
    u = (j + 0.5) / count
    tri = np.clip(np.searchsorted(cdf, u, side="right") - 1, 0, len(faces) - 1)
    du = (u - cdf[tri]) / np.maximum(cdf[tri + 1] - cdf[tri], 1e-300)
    dv = _radical_inverse2(j)
    su = np.sqrt(np.clip(du, 0, 1))
    b0, b1 = 1 - su, dv * su
    pts = b0[:, None] * v0[tri] + b1[:, None] * v1[tri] + (1 - b0 - b1)[:, None] * v2[tri]
    i0 = radiance * (total / count)
    return tuple(SpotLight(name=f"{name}#area{k}", position=_vec(pts[k]), direction=_vec(normals[tri[k]]),
                           intensity=_vec(i0), cutoff=math.pi / 2, beam_width=math.pi / 2, falloff="seed", sd=1.0,
                           area_source=name)
                 for k in range(count))


def _seed_sd_for(cutoff: float, beam_width: float) -> float:
    """The seed-model exponent sd whose (cos theta)^sd is 1/2 half-way along Mitsuba's linear ramp (a documented
    default for switching a Mitsuba spot light to the seed falloff)."""
    mid = 0.5 * (cutoff + beam_width)
    c = math.cos(mid)
    return math.log(0.5) / math.log(c) if 0 < c < 1 else 1.0


def referenced_files(xml_path: str) -> tuple[str, ...]:
    """The XML file and every existing file named by a `filename` string in it (meshes, textures, includes)."""
    import xml.etree.ElementTree as ET

    files = [os.path.abspath(xml_path)]
    base = os.path.dirname(os.path.abspath(xml_path))
    try:
        root = ET.parse(xml_path).getroot()
    except ET.ParseError:
        return tuple(files)
    for el in root.iter():
        if el.get("name") == "filename" and el.get("value"):
            f = os.path.join(base, el.get("value"))
            if os.path.isfile(f):
                files.append(os.path.abspath(f))
    return tuple(files)


_POSITIVE = {"film": ("width", "height", "crop_width", "crop_height"), "sampler": ("sample_count",)}


def _check_sizes(path: str) -> None:
    """Film sizes and sample counts must be positive. Mitsuba accepts 0 and then fails on something else (a width
    of 0 is reported as a field of view out of range), so they are checked here first, naming the field."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:
        return  # Mitsuba reports the syntax error, with its line and column
    for tag, names in _POSITIVE.items():
        for el in root.iter(tag):
            for child in el.findall("integer"):
                name, value = child.get("name"), child.get("value", "")
                try:
                    v = int(value)
                except ValueError:
                    continue  # a $parameter, or something Mitsuba will report
                if name in names and v < 1:
                    raise SceneError(f"{path}: {tag} {el.get('type', '')} {name} is {v}; expected a positive "
                                     f"integer")


def file_digest(paths) -> str:
    """SHA-256 over the bytes of the given files (in order)."""
    h = hashlib.sha256()
    for p in paths:
        h.update(os.path.basename(p).encode())
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def load_scene(path: str, area_light_samples: int = DEFAULT_AREA_LIGHT_SAMPLES, spot_falloff: str = "mitsuba",
               resolution: tuple[int, int] | None = None) -> Scene:
    """Load a Mitsuba 3 XML scene into phongval's scene model.

    area_light_samples : patches per area emitter; spot_falloff : falloff model for Mitsuba spot lights
    ("mitsuba" reproduces Mitsuba exactly, "seed" uses (D.L)^sd); resolution : (width, height) override."""
    from ._mitsuba import clean_mitsuba_message, mitsuba

    if not os.path.isfile(path):
        raise SceneError(f"{path}: scene file not found")
    if area_light_samples < 1:
        raise InputError(f"area light samples: expected >= 1, got {area_light_samples}")
    if spot_falloff not in SPOT_FALLOFFS:
        raise InputError(f"spot falloff: expected one of {', '.join(SPOT_FALLOFFS)}, got {spot_falloff!r}")
    _check_sizes(path)
    mi = mitsuba("scalar_rgb")
    try:
        ms = mi.load_file(path, optimize=False)
    except Exception as exc:  # Mitsuba raises RuntimeError for every load failure
        msg = clean_mitsuba_message(exc)
        raise SceneError(msg if path in msg else f"{path}: {msg}") from None
    notes: list[str] = []

    # camera
    sensors = ms.sensors()
    if not sensors:
        raise SceneError(f"{path}: no sensor; expected one perspective sensor")
    sensor = sensors[0]
    if sensor.class_name() != "PerspectiveCamera":
        raise SceneError(f"{path}: sensor type {sensor.class_name()} not supported; expected perspective")
    sp = mi.traverse(sensor)
    if abs(float(sp["principal_point_offset_x"])) > 0 or abs(float(sp["principal_point_offset_y"])) > 0:
        raise SceneError(f"{path}: sensor principal_point_offset_x/y not supported; expected 0")
    film = sensor.film()
    full = tuple(int(v) for v in film.size())
    crop = tuple(int(v) for v in film.crop_size())
    off = tuple(int(v) for v in film.crop_offset())
    to_world = _matrix(sensor.world_transform())
    rot = to_world[:3, :3]
    scale = np.linalg.norm(rot, axis=0)
    if np.any(np.abs(scale - 1) > 1e-6):
        to_world = to_world.copy()
        to_world[:3, :3] = rot / scale
        notes.append("sensor to_world had a scale; it was removed (Mitsuba ignores it as well)")
    cam = Camera(to_world=to_world, x_fov=float(sp["x_fov"][0] if hasattr(sp["x_fov"], "__len__") else sp["x_fov"]),
                 width=crop[0], height=crop[1], full_width=full[0], full_height=full[1], crop_offset=off,
                 near_clip=float(sp["near_clip"]), far_clip=float(sp["far_clip"]))
    if resolution is not None:
        cam = cam.with_resolution(*resolution)

    integ = ms.integrator()
    integ_name = integ.class_name().lower().replace("integrator", "") if integ is not None else "path"
    integ_name = {"path": "path", "direct": "direct", "volumetricpath": "volpath"}.get(integ_name, integ_name)
    integ_params: dict = {}
    if integ is not None:
        for line in str(integ).splitlines():
            if "max_depth" in line:
                try:
                    integ_params["max_depth"] = int(line.split("=")[1].strip().rstrip(","))
                except ValueError:
                    pass

    # materials and shapes
    materials: list[Material] = []
    mat_index: dict[str, int] = {}
    meshes: list[TriangleMesh] = []
    quadrics: list[Quadric] = []
    lights: list = []
    kinds = {int(mi.ShapeType.Sphere): "sphere", int(mi.ShapeType.Disk): "disk",
             int(mi.ShapeType.Cylinder): "cylinder"}
    for si, shape in enumerate(ms.shapes()):
        sname = shape.id() or f"shape{si}"
        bsdf = shape.bsdf()
        emitter = shape.emitter()
        bname = bsdf.id() or f"{sname}.bsdf"
        if emitter is not None:
            bname = f"{sname}"  # an emitting surface has its own material (its own K_E)
        if bname not in mat_index:
            m = _material_for(mi, bsdf, bname)
            if m.reason and not m.fittable:
                notes.append(f"material {bname}: not fittable ({m.reason})")
            if emitter is not None:
                ep = mi.traverse(emitter)
                le = _rgb(ep, "radiance", 0.0)
                m = dataclasses.replace(m, phong=dataclasses.replace(m.phong, k_e=le))
            mat_index[bname] = len(materials)
            materials.append(m)
        mid = mat_index[bname]
        if shape.is_mesh():
            V = np.array(shape.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3)
            F = np.array(shape.faces_buffer(), dtype=np.int64).reshape(-1, 3)
            N = None
            if shape.has_vertex_normals():
                N = np.array(shape.vertex_normals_buffer(), dtype=np.float64).reshape(-1, 3)
                bad = ~(np.all(np.isfinite(N), axis=1) & (np.linalg.norm(np.nan_to_num(N), axis=1) > 1e-12))
                if bad.any():
                    used = np.isin(F, np.nonzero(bad)[0]).any(axis=1)
                    notes.append(f"mesh {sname!r}: {int(bad.sum())} of {len(N)} vertex normals are NaN or zero-length "
                                 f"({int(used.sum())} of {len(F)} triangles use them); Mitsuba renders those triangles "
                                 f"black (its film drops NaN samples), phongval shades them with the face normal, and "
                                 f"validate leaves their pixels out of the fit (correspondence mismatches)")
            area2 = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
            if np.any(area2 <= 0):
                notes.append(f"mesh {sname!r}: {int((area2 <= 0).sum())} zero-area triangles; neither renderer can "
                             f"hit them, so they are ignored")
            meshes.append(TriangleMesh(name=sname, vertices=V, faces=F, normals=N, material=mid, index=si))
            geo = (V, F)
        else:
            kind = kinds.get(int(shape.shape_type()))
            if kind is None:
                raise SceneError(f"{path}: shape {sname!r} of type {shape.class_name()} not supported; expected a "
                                 f"mesh, sphere, disk or cylinder")
            tw = _matrix(mi.traverse(shape)["to_world"])
            flip = "flip_normals = 1" in str(shape) or "flip_normals = true" in str(shape).lower()
            quadrics.append(Quadric(name=sname, kind=kind, to_world=tw, material=mid, flip_normals=flip, index=si))
            geo = _tessellate_quadric(kind, tw)
        if emitter is not None:
            ep = mi.traverse(emitter)
            le = _rgb(ep, "radiance", 0.0)
            lights.extend(area_light_patches(sname, geo[0], geo[1], le, area_light_samples))

    # emitters that are not surfaces
    ambient = _vec(0.0)
    for ei, em in enumerate(ms.emitters()):
        cls = em.class_name()
        name = em.id() or f"emitter{ei}"
        p = mi.traverse(em)
        if cls == "AreaLight":
            continue
        if cls == "PointLight":
            lights.append(PointLight(name=name, position=_vec(list(p["position"])),
                                     intensity=_rgb(p, "intensity", 1.0)))
        elif cls == "SpotLight":
            tw = _matrix(p["to_world"])
            axis = tw[:3, 2] / np.linalg.norm(tw[:3, 2])
            cutoff = math.radians(float(p["cutoff_angle"]))
            beam = math.radians(float(p["beam_width"]))
            lights.append(SpotLight(name=name, position=_vec(tw[:3, 3]), direction=_vec(axis),
                                    intensity=_rgb(p, "intensity", 1.0), cutoff=cutoff, beam_width=beam,
                                    falloff=spot_falloff, sd=_seed_sd_for(cutoff, beam)))
        elif cls == "DirectionalEmitter":
            tw = _matrix(p["to_world"])
            d = tw[:3, 2] / np.linalg.norm(tw[:3, 2])
            lights.append(DirectionalLight(name=name, direction=_vec(d), irradiance=_rgb(p, "irradiance", 1.0)))
        elif cls == "ConstantBackgroundEmitter":
            ambient = _vec(ambient + math.pi * _rgb(p, "radiance", 1.0))
        else:
            raise SceneError(f"{path}: emitter {name!r} of type {cls} not supported; expected point, spot, "
                             f"directional, constant or area")
    if not meshes and not quadrics:
        notes.append("scene has no shapes")
    for n in notes:
        warnings.warn(f"{path}: {n}", RuntimeWarning, stacklevel=2)
    return Scene(camera=cam, lights=tuple(lights), meshes=tuple(meshes), quadrics=tuple(quadrics),
                 materials=tuple(materials), ambient=ambient, path=os.path.abspath(path), integrator=integ_name,
                 integrator_params=integ_params, source_files=referenced_files(path), warnings=tuple(notes),
                 sample_count=int(sensor.sampler().sample_count()))
