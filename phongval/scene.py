"""The scene model: camera, lights, shapes and materials, loaded from Mitsuba 3 XML through Mitsuba itself.

Values are read back with ``mi.traverse`` (never parsed from the XML text), so Mitsuba and the ray caster see the
same numbers; what is not an object's parameter (the integrator's max_depth and hide_emitters, the files a scene
reads through ``<include>``, ``<path>`` and ``$name``) comes from Mitsuba's own parser (``mi.parser``). Everything
is a frozen dataclass; arrays are float64.

Reading is split by concept: `_read_camera`, `_read_integrator`, `_read_shapes` (with `read_bsdf` for materials,
through the twosided, mask and blendbsdf wrappers; an `instance` of a `shapegroup` becomes copies of the group's
shapes, `instance_groups`) and `_read_emitters`, whose `EMITTER_READERS` registry takes one
function per Mitsuba emitter class. A material phongval cannot fit is a Material with fittable False and a reason,
never an exception; textured values are replaced by their mean and named in `Material.texture_notes`.

Units (the correspondence the fits rely on):
- point and spot lights: the seed's I_0 is Mitsuba's intensity (W/sr); attenuation 1/(c_a + l_a d + q_a d^2) with
  the physical default (0, 0, 1), so K_D (N.L) I_L equals a diffuse BSDF's radiance when K_D = rho/pi;
- directional: I_L = Mitsuba's irradiance (W/m^2), L = -direction;
- constant emitter of radiance L: the ambient I_AL = pi L, the irradiance an unoccluded surface receives, so a
  diffuse surface has K_A = rho/pi as well (exact only where nothing occludes the sky);
- envmap emitter: N shadowed directional lights, one per median-cut region of the map (phongval.envmap), and the
  map itself on Scene.environment for camera rays that miss;
- area emitter of radiance L_e on a surface of area A: the surface gets I_E = L_e (seen from its front) and lights
  the scene as N patches, each the seed's spot light with sd = 1, a 90 degree cutoff and I_0 = L_e A / N.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from ._mitsuba import clean_mitsuba_message, isolated_file_resolver, mitsuba
from .envmap import DEFAULT_ENV_LIGHTS, EnvironmentMap, median_cut, read_envmap
from .errors import InputError, SceneError

__all__ = [
    "Camera", "PointLight", "SpotLight", "DirectionalLight", "TriangleMesh", "Quadric", "PhongParams", "Material",
    "Scene", "load_scene", "x_fov_from", "SPOT_FALLOFFS", "DEFAULT_AREA_LIGHT_SAMPLES", "BSDFReading",
    "phong_from_bsdf", "read_bsdf", "referenced_files", "file_digest", "area_light_patches", "EmitterOptions",
    "EmitterReading", "EMITTER_READERS", "group_shapes", "instance_groups", "ShapeInstance",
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
    index: int = -1  # position in Mitsuba's scene.shapes() (of its instance, for a shape of a shape group)
    member: int = -1  # for a shape of a shape group: its number among all groups' shapes (`group_shapes`), else -1


@dataclass(frozen=True)
class Quadric:
    """An analytic Mitsuba shape in its local frame, placed by to_world (4, 4): sphere = unit sphere at the origin,
    disk = unit disk in z = 0 with normal +z, cylinder = x^2 + y^2 = 1, 0 <= z <= 1 (normals outward)."""
    name: str
    kind: str
    to_world: np.ndarray
    material: int
    flip_normals: bool = False
    index: int = -1  # position in Mitsuba's scene.shapes() (of its instance, for a shape of a shape group)
    member: int = -1  # for a shape of a shape group: its number among all groups' shapes (`group_shapes`), else -1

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
    color : (3,) display colour used by the `unlit` mode; fittable False with a `reason` for a material Phong cannot
    be fitted to (a BSDF with no Phong analogue, an emitter's own shape, a see-through mask, ...); twosided : whether
    the back face reflects like the front; texture_notes : each texture replaced by its mean, named.
    """
    name: str
    bsdf: str
    bsdf_params: dict
    phong: PhongParams
    color: np.ndarray
    twosided: bool = False
    fittable: bool = True
    reason: str = ""
    texture_notes: tuple[str, ...] = ()  # one per textured value whose mean stands in for it (see _TEXTURE_FATE)


# ------------------------------------------------------------------------------------------------------------ scene
@dataclass(frozen=True)
class Scene:
    """Everything both renderers need. ambient : (3,) the seed's I_AL. source_files : files the scene was read from
    (the XML, its includes and every file they reference), for cache keys. integrator : the scene's own integrator
    plugin name; integrator_params : its parameters as Mitsuba parsed them (max_depth -1 is unbounded)."""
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
    parameters: tuple[tuple[str, str], ...] = ()  # load-time $name values, sorted (name, value) pairs
    environment: EnvironmentMap | None = None  # an envmap emitter: what camera rays that miss see (phongval.envmap)
    film_filter: str = "box"  # the scene's own reconstruction filter (both renderers use box)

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

    def shape_materials(self) -> list[str | None]:
        """The material name of each shape of Mitsuba's Scene.shapes(), by its index (None for an index phongval
        holds no shape for): how fitted.xml and the BSDF-space view find a shape's own, unnamed material."""
        shapes = [s for s in list(self.meshes) + list(self.quadrics) if s.index >= 0]
        out: list[str | None] = [None] * (max((s.index for s in shapes), default=-1) + 1)
        for s in shapes:
            out[s.index] = self.materials[s.material].name
        return out

    def with_params(self, params: dict[str, PhongParams]) -> "Scene":
        """A copy whose materials use the given Phong parameters (by material name)."""
        mats = []
        for m in self.materials:
            mats.append(dataclasses.replace(m, phong=params[m.name]) if m.name in params else m)
        return dataclasses.replace(self, materials=tuple(mats))


# ------------------------------------------------------------------------------------------------ reading Mitsuba
def _matrix(t) -> np.ndarray:
    m = np.array(t.matrix if hasattr(t, "matrix") else t, dtype=np.float64).reshape(4, 4)
    return m


def _children(mi, obj) -> list[tuple[str, object]]:
    """The child objects of a Mitsuba object as (name, object), from its traverse callback. Errors propagate: a
    traversal that fails is a bug to see, not an object without children."""
    out: list[tuple[str, object]] = []

    class _Cb(mi.TraversalCallback):
        def put_parameter(self, name, value, flags, *rest):
            pass

        def put_value(self, name, value, flags, *rest):
            pass

        def put_object(self, name, value, flags, *rest):
            out.append((name, value))

        def put(self, name, value, flags, *rest):  # Mitsuba 3.7+: one method for values and objects
            if hasattr(value, "class_name"):
                out.append((name, value))

    obj.traverse(_Cb())
    return [(n, o) for n, o in out if hasattr(o, "class_name") and o.class_name() != obj.class_name()]


def _describe_texture(mi, owner, key: str) -> str:
    """`checkerboard texture 'planetex'`: the plugin and id of the texture bound to `key` of `owner`."""
    for name, obj in _children(mi, owner):
        if name == key:
            cls = obj.class_name().split("[", 1)[0]  # BitmapTextureImpl[float32] -> BitmapTexture
            cls = cls[:-4] if cls.endswith("Impl") else cls
            kind = _TEXTURES.get(cls, cls)
            return f"{kind} texture {obj.id()!r}" if obj.id() else f"{kind} texture"
    return "texture"


_TEXTURES = {"BitmapTexture": "bitmap", "Checkerboard": "checkerboard", "MeshAttribute": "mesh attribute",
             "VolumeAdapter": "volume", "SRGBReflectanceSpectrum": "srgb", "UniformSpectrum": "uniform"}


# what becomes of a textured value beyond its starting value: a diffuse reflectance keeps its pattern in the fit
# (phongval.textures evaluates it at each caster sample, K_D(x) = k_d T(x)); anything else is its mean throughout
_DIFFUSE_TEXTURE = "; the fit keeps the texture's pattern (K_D(x) = k_d T(x), evaluated by Mitsuba at each hit)"
_MEAN_ONLY = "; the caster uses the mean throughout (only diffuse reflectance textures keep their pattern)"
_TEXTURE_FATE = {"reflectance": _DIFFUSE_TEXTURE, "diffuse_reflectance": _DIFFUSE_TEXTURE, "base_color": _DIFFUSE_TEXTURE}


class _Reader:
    """Reads a BSDF's spectra and floats back from mi.traverse, recording every texture met: a textured value is
    replaced by its mean (bitmap: mean of its texels; checkerboard: mean of its two colours, the area average over
    whole periods), or by the default when its mean is unknown, and each replacement is noted."""

    def __init__(self, mi, bsdf, where: str):
        self.mi, self.bsdf, self.p, self.where = mi, bsdf, mi.traverse(bsdf), where
        self.notes: list[str] = []

    def rgb(self, key: str, default) -> np.ndarray:
        p = self.p
        for k in (f"{key}.value", key):
            if k in p.keys():
                v = p[k]
                try:
                    return _vec(list(v) if hasattr(v, "__len__") else float(v))
                except TypeError:
                    return _vec(float(v))
        sub = [k for k in p.keys() if k.startswith(f"{key}.")]
        if not sub:
            return _vec(default)
        what = _describe_texture(self.mi, self.bsdf, key)
        if f"{key}.data" in p.keys():
            data = np.array(p[f"{key}.data"], dtype=np.float64)
            mean = _vec(data.reshape(-1, data.shape[-1]).mean(axis=0)[:3])
        elif f"{key}.color0.value" in p.keys() and f"{key}.color1.value" in p.keys():
            c0, c1 = (_vec(list(np.atleast_1d(np.array(p[f"{key}.color{i}.value"], dtype=np.float64))))
                      for i in (0, 1))
            mean = _vec(0.5 * (c0 + c1))
        else:
            mean = _vec(default)
            self.notes.append(f"{self.where}.{key}: {what} whose mean phongval cannot compute; the default "
                              f"{_fmt(mean)} is the starting value{_TEXTURE_FATE.get(key, _MEAN_ONLY)}")
            return mean
        self.notes.append(f"{self.where}.{key}: {what}: its mean {_fmt(mean)} is the starting value"
                          f"{_TEXTURE_FATE.get(key, _MEAN_ONLY)}")
        return mean

    def scalar(self, key: str, default: float) -> float:
        return float(np.mean(self.rgb(key, default)))


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in np.atleast_1d(v)) + ")"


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


def _diffuse(r: _Reader, plugin: str, info: dict, desc: str):
    rho = r.rgb("reflectance", 0.5)
    info["reflectance"] = rho.tolist()
    return PhongParams(k_a=rho / math.pi, k_d=rho / math.pi), rho, True, ""


def _plastic(r: _Reader, plugin: str, info: dict, desc: str):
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


def _conductor(r: _Reader, plugin: str, info: dict, desc: str):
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


def _principled(r: _Reader, plugin: str, info: dict, desc: str):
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


def _transmissive(r: _Reader, plugin: str, info: dict, desc: str):
    info["eta"] = r.scalar("eta", 1.5)
    return PhongParams(), _vec(0.0), False, f"{plugin}: transmission has no Phong analogue"


# plugin -> reader(_Reader, plugin, info to fill, Mitsuba's description) -> (phong, colour, fittable, reason)
_BSDF_READERS = {"diffuse": _diffuse, "plastic": _plastic, "roughplastic": _plastic, "conductor": _conductor,
                 "roughconductor": _conductor, "principled": _principled, "dielectric": _transmissive,
                 "roughdielectric": _transmissive, "thindielectric": _transmissive, "null": _transmissive}


def phong_from_bsdf(mi, bsdf, where: str = "bsdf") -> BSDFReading:
    """Read a one-sided Mitsuba BSDF (wrappers are handled by `read_bsdf`).

    The starting values are a documented heuristic, not a fit: diffuse rho -> K_D = K_A = rho/pi; rough BSDFs ->
    K_S and n from the microfacet peak (`_phong_lobe`); smooth plastic's delta lobe is invisible under delta lights
    (K_S = 0). A BSDF without a Phong analogue is a reading with fittable False and the reason."""
    read = getattr(bsdf, "phong_params", None)  # phongval's own plugin (phongval.mitsuba_phong)
    if callable(read):  # its classic variant is the caster's Phong: K_D, K_S and n read back exactly
        variant, k_d, k_s, n = read()
        info = {"variant": variant, "k_d": k_d.tolist(), "k_s": k_s.tolist(), "n": n}
        if variant == "normalized":  # f = k_d/pi + k_s (n+2)/(2 pi) cos^n: the lobe's peak at cos(theta_o) = 1
            k_d, k_s = k_d / math.pi, k_s * (n + 2) / (2 * math.pi)
        elif variant == "blinn":  # the mirror-vector exponent is about a quarter of the half-vector one
            n = n / 4
        return BSDFReading(bsdf.plugin_name, info, PhongParams(k_d=k_d, k_s=k_s, shininess=n), _vec(math.pi * k_d))
    cls = bsdf.class_name()
    plugin = _PLUGINS.get(cls, cls)
    r = _Reader(mi, bsdf, where)
    info: dict = {}
    reader = _BSDF_READERS.get(plugin)
    if reader is not None:
        phong, color, fittable, reason = reader(r, plugin, info, str(bsdf))
    elif plugin in _OPAQUE_WRAPPERS:
        phong, color, fittable, reason = (PhongParams(), _vec(0.0), False, f"{plugin}: a wrapper phongval does not "
                                          f"see through; {_OPAQUE_WRAPPERS[plugin]}")
    else:
        phong, color, fittable, reason = PhongParams(), _vec(0.0), False, f"{plugin}: no Phong analogue in phongval"
    return BSDFReading(plugin, info, phong, _vec(color), fittable, reason, tuple(r.notes))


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
    kids = dict(_children(mi, bsdf))
    wanted = {"twosided": ("brdf_0",), "mask": ("nested_bsdf",), "blendbsdf": ("bsdf_0", "bsdf_1")}.get(plugin, ())
    missing = [k for k in wanted if k not in kids]
    if missing:
        return BSDFReading(plugin, {}, PhongParams(), _vec(0.0), False, f"{plugin} whose nested BSDF "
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
        r = _Reader(mi, bsdf, where)
        opacity = r.rgb("opacity", 1.0)
        inner, twosided = read_bsdf(mi, kids["nested_bsdf"], f"{where}.nested_bsdf")
        notes = inner.texture_notes + tuple(r.notes)
        if r.notes or np.any(opacity < 1):
            return dataclasses.replace(inner, fittable=False, texture_notes=notes, reason=(
                f"mask with opacity {_fmt(opacity) if not r.notes else 'from a texture'}: a see-through cut-out, "
                f"which the caster's opaque surfaces cannot show")), twosided
        return dataclasses.replace(inner, texture_notes=notes), twosided
    if plugin == "blendbsdf":
        r = _Reader(mi, bsdf, where)
        w = r.scalar("weight", 0.5)
        (a, ta), (b, tb) = (read_bsdf(mi, kids[k], f"{where}.{k}") for k in ("bsdf_0", "bsdf_1"))
        notes = a.texture_notes + b.texture_notes + tuple(r.notes)
        params = {"weight": w, "bsdf_0": {"plugin": a.plugin, **a.params}, "bsdf_1": {"plugin": b.plugin, **b.params}}
        color = (1 - w) * a.color + w * b.color
        bad = [f"bsdf_{i} {x.plugin} ({x.reason})" for i, x in enumerate((a, b)) if not x.fittable]
        reason = f"blendbsdf of a child without a Phong analogue: {'; '.join(bad)}" if bad else ""
        if ta != tb:
            reason = reason or "blendbsdf of a one-sided and a two-sided BSDF: one Phong material cannot be both"
        return BSDFReading("blendbsdf", params, _blend(a, b, w), _vec(color), not reason, reason, notes), ta and tb
    return phong_from_bsdf(mi, bsdf, where), False


def _read_material(mi, bsdf, name: str, emitter=None) -> Material:
    """The Material of one shape's BSDF named `name`. An emitting shape's material gets K_E = its radiance and is
    not fitted: its pixels show the emitter, and no light of its own reaches its front."""
    try:
        reading, twosided = read_bsdf(mi, bsdf, name)
    except RuntimeError as exc:  # Mitsuba could not traverse it: this material is not fitted, the scene goes on
        reading, twosided = BSDFReading(_PLUGINS.get(bsdf.class_name(), bsdf.class_name()), {}, PhongParams(),
                                        _vec(0.0), False, f"Mitsuba could not read its parameters back "
                                        f"({clean_mitsuba_message(exc)})"), False
    phong, fittable, reason = reading.phong, reading.fittable, reading.reason
    if emitter is not None:
        le = _Reader(mi, emitter, f"{name}.emitter").rgb("radiance", 0.0)
        phong = dataclasses.replace(phong, k_e=le)
        fittable, reason = False, (f"the shape of an area emitter (radiance {_fmt(le)}): its pixels show the "
                                   f"emission, not reflected light")
    return Material(name=name, bsdf=reading.plugin, bsdf_params=reading.params, phong=phong, color=reading.color,
                    twosided=twosided, fittable=fittable, reason=reason, texture_notes=reading.texture_notes)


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


# ------------------------------------------------------------------------------------- files Mitsuba reads
def _parameters(parameters) -> tuple[tuple[str, str], ...]:
    """Load-time parameters ($name values) as sorted (name, value) string pairs."""
    if not parameters:
        return ()
    items = parameters.items() if isinstance(parameters, dict) else parameters
    return tuple(sorted((str(k), str(v)) for k, v in items))


def _parse_scene(mi, path: str, parameters: tuple[tuple[str, str], ...]):
    """Mitsuba's own parse of the scene (includes expanded, $names substituted, defaults applied) and the search
    paths: those the scene's `<path>` entries added to Mitsuba's file resolver, and those it held before."""
    config = mi.parser.ParserConfig(mi.variant())
    with isolated_file_resolver(mi):
        before = _search_paths(mi.file_resolver())
        state = mi.parser.parse_file(config, path, **dict(parameters))
        added = [p for p in _search_paths(mi.file_resolver()) if p not in before]
    return state, added, before


def _search_paths(resolver) -> list[str]:
    return [str(resolver[i]) for i in range(len(resolver))]


def _resolve(name: str, dirs: list[str]) -> str | None:
    if os.path.isabs(name):
        return name if os.path.isfile(name) else None
    for d in dirs:
        f = os.path.join(d, name)
        if os.path.isfile(f):
            return os.path.abspath(f)
    return None


def referenced_files(path: str, parameters=None) -> tuple[str, ...]:
    """Absolute paths of the XML file, every XML file it `<include>`s (recursively), and every file any of them
    names in a `filename` property (meshes, textures, environment maps), as Mitsuba resolves them: with `$name`
    parameters substituted (`parameters`, else each `<default>`), searched in the scene's `<path>` folders, then
    beside the main scene file (not beside an included file), then in Mitsuba's other search paths. A scene
    Mitsuba cannot parse gives the XML file alone (loading it reports the error). Mitsuba's own resolver is
    restored afterwards."""
    mi = mitsuba(_variant_or_default())
    try:
        parsed = _parse_scene(mi, path, _parameters(parameters))
    except RuntimeError:  # Mitsuba's parse error: load_scene reports it with its file, line and column
        return (os.path.abspath(path),)
    return _files_of(mi, path, parsed, _parameters(parameters))


def _files_of(mi, path: str, parsed, parameters: tuple[tuple[str, str], ...] = ()) -> tuple[str, ...]:
    """The files of `referenced_files` from a `_parse_scene` result (state, added search paths, earlier ones)."""
    state, added, before = parsed
    main = os.path.abspath(path)
    xmls = [os.path.abspath(str(f)) for f in state.files]
    out = dict.fromkeys([main] + xmls)
    string = mi.Properties.Type.String
    names = [node.props["filename"] for node in state.nodes
             if "filename" in node.props.keys() and node.props.type("filename") == string]
    for name in names + _spectrum_files(xmls, parameters):
        found = _resolve(name, added + [os.path.dirname(main)] + before)
        if found is not None:
            out[found] = None
    return tuple(out)


def _spectrum_files(xmls: list[str], parameters: tuple[tuple[str, str], ...]) -> list[str]:
    """`<spectrum filename="..."/>` files: Mitsuba's parser reads them into values, so its state no longer names
    them; they are taken from the XML files, with `$name` replaced by the load-time value or the `<default>`."""
    trees = []
    for f in xmls:
        try:
            trees.append(ET.parse(f).getroot())
        except (ET.ParseError, OSError):  # Mitsuba parsed these files; nothing is lost if ElementTree cannot
            continue
    values = {el.get("name"): el.get("value", "") for root in trees for el in root.iter("default")}
    values.update(dict(parameters))
    out = []
    for root in trees:
        for el in root.iter("spectrum"):
            name = el.get("filename")
            if name:
                out.append(re.sub(r"\$(\w+)", lambda m: values.get(m.group(1), m.group(0)), name))
    return out


def _variant_or_default() -> str:
    """The Mitsuba variant already set in this process, else scalar_rgb (scene reading needs no other)."""
    import mitsuba as mi  # heavy: imported only where a scene is read

    return mi.variant() or "scalar_rgb"




_POSITIVE = {"film": ("width", "height", "crop_width", "crop_height"), "sampler": ("sample_count",)}


def _check_sizes(path: str) -> None:
    """Film sizes and sample counts must be positive. Mitsuba accepts 0 and then fails on something else (a width
    of 0 is reported as a field of view out of range), so they are checked here first, naming the field."""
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




# --------------------------------------------------------------------------------------------- load_scene
def _read_camera(mi, ms, path: str, resolution, notes: list[str]) -> tuple[Camera, int, str]:
    """(camera, the sensor's own samples per pixel, its reconstruction filter's plugin name)."""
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
    x_fov = sp["x_fov"]
    cam = Camera(to_world=to_world, x_fov=float(x_fov[0] if hasattr(x_fov, "__len__") else x_fov),
                 width=crop[0], height=crop[1], full_width=full[0], full_height=full[1], crop_offset=off,
                 near_clip=float(sp["near_clip"]), far_clip=float(sp["far_clip"]))
    if resolution is not None:
        cam = cam.with_resolution(*resolution)
    rfilter = _FILTERS.get(film.rfilter().class_name(), film.rfilter().class_name())
    if rfilter != "box":
        notes.append(f"film reconstruction filter {rfilter}: both renderers use box instead (pixels must be "
                     f"independent); the reference records the override")
    return cam, int(sensor.sampler().sample_count()), rfilter


_FILTERS = {"BoxFilter": "box", "GaussianFilter": "gaussian", "TentFilter": "tent", "LanczosSincFilter": "lanczos",
            "MitchellNetravaliFilter": "mitchell", "CatmullRomFilter": "catmullrom"}
_SIMPLE = (bool, int, float, str)
_DEPTH_PLUGINS = ("path", "volpath", "volpathmis", "prb", "prb_basic", "prbvolpath", "ptracer")


def _read_integrator(mi, state) -> tuple[str, dict]:
    """(plugin name, parameters) of the scene's integrator, from Mitsuba's own parsed Properties. A path tracer's
    max_depth is Mitsuba's default -1 (unbounded) unless given; hide_emitters defaults to false. A wrapping
    integrator (aov, moment, ...) records the integrator it wraps as `nested`."""
    nodes = [n for n in state.nodes if n.type == mi.ObjectType.Integrator]
    if not nodes:
        return "path", {"max_depth": -1, "hide_emitters": False}  # Mitsuba's default integrator

    def simple(props) -> dict:
        return {k: props[k] for k in props.keys() if isinstance(props[k], _SIMPLE)}

    top = nodes[0]
    name = top.props.plugin_name()
    params = simple(top.props)
    if len(nodes) > 1:
        inner = nodes[1].props
        params["nested"] = inner.plugin_name()
        for k, v in simple(inner).items():
            params.setdefault(k, v)
    if name in _DEPTH_PLUGINS or params.get("nested") in _DEPTH_PLUGINS:
        params["max_depth"] = int(params.get("max_depth", -1))
    params["hide_emitters"] = bool(params.get("hide_emitters", False))
    return name, params


def _unique(name: str, used: set[str]) -> str:
    out, k = name, 2
    while out in used:
        out, k = f"{name}_{k}", k + 1
    used.add(out)
    return out


def _shape_name(shape, index: int, used: set[str]) -> str:
    """A shape's id; else the stem of its mesh file (Mitsuba names a loaded mesh after its file, shown in its
    description since it has no accessor); else its kind and position, `sphere3`."""
    if shape.id():
        return _unique(shape.id(), used)
    if shape.is_mesh():
        head = str(shape).split("\n", 2)
        if len(head) > 1 and head[1].strip().startswith("name = \""):
            stem = os.path.splitext(head[1].strip()[len("name = \""):].rstrip("\",").strip())[0]
            if stem:
                return _unique(stem, used)
    kind = shape.class_name().lower().replace("mesh", "") or "shape"
    return _unique(f"{kind}{index}", used)


def _mesh_arrays(shape, name: str, notes: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """World-space vertices (V, 3) float64, faces (F, 3) int64 and vertex normals (V, 3) or None."""
    V = np.array(shape.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3)
    F = np.array(shape.faces_buffer(), dtype=np.int64).reshape(-1, 3)
    N = None
    if shape.has_vertex_normals():
        N = np.array(shape.vertex_normals_buffer(), dtype=np.float64).reshape(-1, 3)
        bad = ~(np.all(np.isfinite(N), axis=1) & (np.linalg.norm(np.nan_to_num(N), axis=1) > 1e-12))
        if bad.any():
            used = np.isin(F, np.nonzero(bad)[0]).any(axis=1)
            notes.append(f"mesh {name!r}: {int(bad.sum())} of {len(N)} vertex normals are NaN or zero-length "
                         f"({int(used.sum())} of {len(F)} triangles use them); Mitsuba renders those triangles "
                         f"black (its film drops NaN samples), phongval shades them with the face normal, and "
                         f"validate leaves their pixels out of the fit (correspondence mismatches)")
    area2 = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    if np.any(area2 <= 0):
        notes.append(f"mesh {name!r}: {int((area2 <= 0).sum())} zero-area triangles; neither renderer can hit "
                     f"them, so they are ignored")
    return V, F, N


@dataclass(frozen=True)
class _Shapes:
    materials: tuple[Material, ...]
    meshes: tuple[TriangleMesh, ...]
    quadrics: tuple[Quadric, ...]
    area_lights: tuple[SpotLight, ...]


# --------------------------------------------------------------------------------------- shape groups, instances
@dataclass(frozen=True)
class ShapeInstance:
    """One `instance` of a `shapegroup`: its position in Mitsuba's scene.shapes(), its group's id, its to_world
    (4, 4) as Mitsuba holds it, the group's shapes (Mitsuba's objects, in the group's order) and their numbers among
    all groups' shapes (`group_shapes`' order, the `member` of each copy)."""
    index: int
    group: str
    to_world: np.ndarray
    shapes: tuple
    members: tuple[int, ...]


def _node_children(state, node) -> list:
    """The parser nodes `node` holds (resolved references), in the file's order."""
    return [state.nodes[node.props[key].index()] for key in node.props.keys()
            if str(node.props.type(key)).endswith("ResolvedReference")]


def group_shapes(mi, ms) -> dict[str, list]:
    """{shape group id: its shapes as Mitsuba built them, in the group's order}, groups in the scene's order.
    Mitsuba's Python API has no accessor for a group's shapes (an Instance traverses its to_world alone), but its
    traversal of the scene names every parameter by the path of the objects that own it, `<group id>.<shape>.
    <parameter>`, and holds the owning object: a group's shapes are the Shape objects, not among scene.shapes(),
    that own parameters under its id. The numbering of these shapes in this order (the file's, checked by
    `instance_groups`) is each copy's `member`."""
    top = {sh.ptr for sh in ms.shapes()}
    out: dict[str, list] = {}
    seen: set[int] = set()
    for key, value in mi.traverse(ms).properties.items():
        owner = value[2]
        if isinstance(owner, mi.Shape) and owner.ptr not in top and owner.ptr not in seen:
            seen.add(owner.ptr)
            out.setdefault(key.split(".", 1)[0], []).append(owner)
    return out


def instance_groups(mi, ms, state, path: str) -> list[ShapeInstance]:
    """Every instance of the scene (`ms` loaded with optimize=False, `state` Mitsuba's parse of the same file):
    the k-th Instance of scene.shapes() is the k-th `instance` node of the scene, checked by its to_world; its
    group is the node's reference, and the group's shapes come from `group_shapes`, checked against the count of
    shapes the group node holds."""
    nodes = [n for n in _node_children(state, state.nodes[0]) if n.props.plugin_name() == "instance"]
    placed = [(si, sh) for si, sh in enumerate(ms.shapes()) if sh.class_name() == "Instance"]
    if not placed:
        return []
    if len(nodes) != len(placed):
        raise SceneError(f"{path}: {len(placed)} instances in Mitsuba's scene but {len(nodes)} instance elements "
                         f"in its file; expected instances at the scene's top level")
    groups = group_shapes(mi, ms)
    in_file = [n.props.id() for n in state.nodes if n.props.plugin_name() == "shapegroup"]
    if [g for g in in_file if g in groups] != list(groups):
        raise SceneError(f"{path}: Mitsuba traverses the shape groups in the order {list(groups)}, the file holds "
                         f"{in_file}; expected the file's order (the numbering of the groups' shapes relies on it)")
    first, k = {}, 0
    for g in groups:
        first[g], k = k, k + len(groups[g])
    out = []
    for (si, shape), node in zip(placed, nodes):
        ref = next((node.props[key].id() for key in node.props.keys()
                    if str(node.props.type(key)).endswith(".Reference")), None)
        if ref not in state.id_to_index:
            raise SceneError(f"{path}: instance {si} refers to {ref!r}, not a shapegroup of the scene")
        tw = _matrix(mi.traverse(shape)["to_world"])
        parsed = _matrix(node.props["to_world"]) if "to_world" in node.props.keys() else np.eye(4)
        if not np.allclose(tw, parsed, rtol=1e-5, atol=1e-5 * max(1.0, float(np.abs(parsed).max()))):
            raise SceneError(f"{path}: instance {si}'s to_world does not match its element's; expected Mitsuba "
                             f"to keep the file's order of instances")
        count = len(_node_children(state, state.nodes[state.id_to_index[ref]]))
        if count != len(groups.get(ref, ())):
            raise SceneError(f"{path}: shapegroup {ref!r} holds {count} shapes, Mitsuba's traversal gave "
                             f"{len(groups.get(ref, ()))}; expected shapes Mitsuba traverses")
        out.append(ShapeInstance(index=si, group=ref, to_world=tw, shapes=tuple(groups[ref]),
                                 members=tuple(range(first[ref], first[ref] + len(groups[ref])))))
    return out


def _placed_mesh(V: np.ndarray, F: np.ndarray, N: np.ndarray | None, T: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A group's mesh placed by an instance's to_world T, as Mitsuba's Instance sees it: points by T; normals by
    the inverse transpose of T's linear part, left unnormalised (Mitsuba interpolates the group's normals, then
    transforms and normalises, so the caster's interpolate-then-normalise gives the same normal); and, where T
    mirrors (det < 0), each triangle's winding reversed, so the face normal stays the transformed one (Mitsuba's
    Instance transforms the face normal; the cross product of mirrored edges would point the other way)."""
    A = T[:3, :3]
    V2 = V @ A.T + T[:3, 3]
    N2 = None if N is None else N @ np.linalg.inv(A)
    F2 = F[:, [0, 2, 1]] if np.linalg.det(A) < 0 else F
    return V2, np.ascontiguousarray(F2), N2


_INSTANCE_TEXTURE_REASON = ("a textured diffuse reflectance on a shape of a shapegroup: phongval evaluates "
                            "textures at Mitsuba's top-level shapes, which an instance's shapes are not, and a "
                            "mean would stand in for the texture silently")


class _ShapeReader:
    """Reads shapes one by one into materials, meshes, quadrics and area-light patches (`_read_shapes`)."""

    def __init__(self, mi, path: str, area_light_samples: int, hide_emitters: bool, notes: list[str]):
        self.mi, self.path, self.samples, self.hide, self.notes = mi, path, area_light_samples, hide_emitters, notes
        self.kinds = {int(mi.ShapeType.Sphere): "sphere", int(mi.ShapeType.Disk): "disk",
                      int(mi.ShapeType.Cylinder): "cylinder"}
        self.materials: list[Material] = []
        self.by_key: dict[tuple, int] = {}  # ("bsdf", id) named, ("shape", index) or ("member", k) of its own
        self.meshes, self.quadrics, self.lights = [], [], []
        self.shape_names: set[str] = set()
        self.material_names: set[str] = set()

    def material(self, shape, own_key: tuple, own_name: str, in_group: bool) -> int:
        bsdf, emitter = shape.bsdf(), shape.emitter()
        key = ("bsdf", bsdf.id()) if bsdf.id() and emitter is None else own_key
        if key not in self.by_key:
            m = _read_material(self.mi, bsdf, _unique(key[1] if key[0] == "bsdf" else own_name,
                                                      self.material_names), emitter)
            if emitter is not None and self.hide:
                m = dataclasses.replace(m, phong=dataclasses.replace(m.phong, k_e=_vec(0.0)))
            if not m.fittable and emitter is None:
                self.notes.append(f"material {m.name}: not fittable ({m.reason})")
            self.notes.extend(m.texture_notes)
            self.by_key[key] = len(self.materials)
            self.materials.append(m)
        mid = self.by_key[key]
        m = self.materials[mid]
        if in_group and m.fittable and any(f".{k}:" in n for k in _TEXTURE_FATE for n in m.texture_notes):
            # a textured BSDF shared by a top-level shape (read first) and a group's shape
            self.materials[mid] = dataclasses.replace(m, fittable=False, reason=_INSTANCE_TEXTURE_REASON)
            self.notes.append(f"material {m.name}: not fittable ({_INSTANCE_TEXTURE_REASON})")
        return mid

    def geometry(self, shape, sname: str, mid: int, index: int, T: np.ndarray | None = None, member: int = -1):
        """Adds one shape, placed by an instance's to_world T when it is a group's shape."""
        if shape.is_mesh():
            V, F, N = _mesh_arrays(shape, sname, self.notes)
            if T is not None:
                V, F, N = _placed_mesh(V, F, N, T)
            self.meshes.append(TriangleMesh(name=sname, vertices=V, faces=F, normals=N, material=mid, index=index,
                                            member=member))
            geo = (V, F)
        else:
            kind = self.kinds.get(int(shape.shape_type()))
            if kind is None:
                raise SceneError(f"{self.path}: shape {sname!r} of type {shape.class_name()} not supported; "
                                 f"expected a mesh, sphere, disk or cylinder")
            tw = _matrix(self.mi.traverse(shape)["to_world"])
            tw = tw if T is None else T @ tw
            self.quadrics.append(Quadric(name=sname, kind=kind, to_world=tw, material=mid,
                                         flip_normals=bool(shape.has_flipped_normals()), index=index,
                                         member=member))
            geo = _tessellate_quadric(kind, tw)
        if shape.emitter() is not None:
            le = _Reader(self.mi, shape.emitter(), f"{sname}.emitter").rgb("radiance", 0.0)
            self.lights.extend(area_light_patches(sname, geo[0], geo[1], le, self.samples))

    def instance(self, inst: ShapeInstance, shape, member_names: dict[int, str]) -> None:
        """Each of the group's shapes, placed by the instance's to_world after its own; its material is the group
        shape's own (one material per BSDF, shared by every instance)."""
        iname = _unique(shape.id() or f"instance{inst.index}", self.shape_names)
        for member, inner in zip(inst.members, inst.shapes):
            if member not in member_names:
                member_names[member] = _shape_name(inner, member, set(member_names.values()))
            mname = member_names[member]
            mid = self.material(inner, ("member", member), mname, True)
            self.geometry(inner, _unique(f"{iname}/{mname}", self.shape_names), mid, inst.index, inst.to_world,
                          member)


def _read_shapes(mi, ms, path: str, area_light_samples: int, hide_emitters: bool, notes: list[str],
                 state=None) -> _Shapes:
    """Every shape of the scene with its material. A named BSDF is one material shared by its shapes; an unnamed
    (nested) one is named after its shape; an emitting shape has its own material (its K_E). With hide_emitters
    the camera does not see emission, so K_E is 0 while the area light still lights the scene. An instance of a
    shapegroup becomes the group's shapes, each placed by the instance's to_world (`instance_groups`; `state` is
    Mitsuba's parse of the scene, needed only when it has instances)."""
    r = _ShapeReader(mi, path, area_light_samples, hide_emitters, notes)
    instances = {i.index: i for i in instance_groups(mi, ms, state, path)} if state is not None else {}
    member_names: dict[int, str] = {}
    for si, shape in enumerate(ms.shapes()):
        if shape.class_name() == "Instance":
            if si not in instances:
                raise SceneError(f"{path}: shape {si} is an instance of a shapegroup, read without the scene's "
                                 f"parse; expected load_scene")
            r.instance(instances[si], shape, member_names)
            continue
        sname = _shape_name(shape, si, r.shape_names)
        mid = r.material(shape, ("shape", si), sname, False)
        r.geometry(shape, sname, mid, si)
    return _Shapes(tuple(r.materials), tuple(r.meshes), tuple(r.quadrics), tuple(r.lights))


@dataclass(frozen=True)
class EmitterOptions:
    """What reading an emitter may depend on: the spot falloff model, the patches per area emitter, the directional
    lights per envmap emitter, and the scene file (for messages)."""
    spot_falloff: str = "mitsuba"
    area_light_samples: int = DEFAULT_AREA_LIGHT_SAMPLES
    env_lights: int = DEFAULT_ENV_LIGHTS
    path: str = ""


@dataclass(frozen=True)
class EmitterReading:
    """What one emitter contributes: lights, an ambient I_AL (3,) or None, notes of what was approximated, and an
    environment map for the rays that miss or None."""
    lights: tuple = ()
    ambient: np.ndarray | None = None
    notes: tuple[str, ...] = ()
    environment: EnvironmentMap | None = None


def _point(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    r = _Reader(mi, em, name)
    return EmitterReading((PointLight(name=name, position=_vec(list(p["position"])),
                                      intensity=r.rgb("intensity", 1.0)),), None, tuple(r.notes))


def _spot(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    """Mitsuba's spot; a `texture` projected through its cone is replaced by its mean (noted)."""
    r = _Reader(mi, em, name)
    tw = _matrix(p["to_world"])
    axis = tw[:3, 2] / np.linalg.norm(tw[:3, 2])
    cutoff = math.radians(float(p["cutoff_angle"]))
    beam = math.radians(float(p["beam_width"]))
    intensity = r.rgb("intensity", 1.0) * r.rgb("texture", 1.0)
    return EmitterReading((SpotLight(name=name, position=_vec(tw[:3, 3]), direction=_vec(axis), intensity=intensity,
                                     cutoff=cutoff, beam_width=beam, falloff=options.spot_falloff,
                                     sd=_seed_sd_for(cutoff, beam)),), None, tuple(r.notes))


def _directional(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    r = _Reader(mi, em, name)
    tw = _matrix(p["to_world"])
    d = tw[:3, 2] / np.linalg.norm(tw[:3, 2])
    return EmitterReading((DirectionalLight(name=name, direction=_vec(d), irradiance=r.rgb("irradiance", 1.0)),),
                          None, tuple(r.notes))


def _constant(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    r = _Reader(mi, em, name)
    return EmitterReading((), math.pi * r.rgb("radiance", 1.0), tuple(r.notes))  # I_AL = pi L


def _envmap(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    """Mitsuba's envmap: options.env_lights shadowed directional lights, one per median-cut region of the map
    (phongval.envmap), and the map itself for the camera rays that miss."""
    env = read_envmap(p, name, options.path)
    quad = median_cut(env, options.env_lights)
    return EmitterReading(tuple(DirectionalLight(name=f"{name}#env{k}", direction=_vec(-quad.directions[k]),
                                                 irradiance=_vec(quad.irradiance[k]))
                                for k in range(len(quad.directions))), None, (), env)


# Mitsuba emitter class -> reader(mi, emitter, its mi.traverse params, name, options) -> EmitterReading.
# Area emitters are read with their shapes (`_read_shapes`).
EMITTER_READERS = {"PointLight": _point, "SpotLight": _spot, "DirectionalEmitter": _directional,
                   "ConstantBackgroundEmitter": _constant, "EnvironmentMapEmitter": _envmap}
_EMITTER_PLUGINS = {"EnvironmentMapEmitter": "envmap", "ConstantBackgroundEmitter": "constant",
                    "DirectionalEmitter": "directional", "PointLight": "point", "SpotLight": "spot",
                    "Projector": "projector", "SunSkyEmitter": "sunsky", "DirectionalArea": "directionalarea"}


def _read_emitters(mi, ms, path: str, options: EmitterOptions, notes: list[str]
                   ) -> tuple[tuple, np.ndarray, EnvironmentMap | None]:
    """(lights, ambient I_AL (3,), environment map or None) of every emitter that is not a surface; what was
    approximated goes to `notes`."""
    lights: list = []
    ambient = _vec(0.0)
    environment = None
    for ei, em in enumerate(ms.emitters()):
        cls = em.class_name()
        if cls == "AreaLight":
            continue
        name = em.id() or f"emitter{ei}"
        reader = EMITTER_READERS.get(cls)
        if reader is None:
            raise SceneError(f"{path}: emitter {name!r} of type {_EMITTER_PLUGINS.get(cls, cls)} ({cls}) not "
                             f"supported; expected point, spot, directional, constant, envmap or area")
        reading = reader(mi, em, mi.traverse(em), name, options)
        lights.extend(reading.lights)
        notes.extend(reading.notes)
        if reading.ambient is not None:
            ambient = _vec(ambient + reading.ambient)
        environment = reading.environment if reading.environment is not None else environment
    return tuple(lights), ambient, environment


def load_scene(path: str, area_light_samples: int = DEFAULT_AREA_LIGHT_SAMPLES, spot_falloff: str = "mitsuba",
               resolution: tuple[int, int] | None = None, parameters=None, env_lights: int = DEFAULT_ENV_LIGHTS
               ) -> Scene:
    """Load a Mitsuba 3 XML scene into phongval's scene model.

    area_light_samples : patches per area emitter; spot_falloff : falloff model for Mitsuba spot lights
    ("mitsuba" reproduces Mitsuba exactly, "seed" uses (D.L)^sd); resolution : (width, height) override;
    parameters : {name: value} for the scene's `$name` parameters (else each `<default>`); env_lights : directional
    lights standing for an envmap emitter (median cut, phongval.envmap)."""
    if not os.path.isfile(path):
        raise SceneError(f"{path}: scene file not found")
    if area_light_samples < 1:
        raise InputError(f"area light samples: expected >= 1, got {area_light_samples}")
    if spot_falloff not in SPOT_FALLOFFS:
        raise InputError(f"spot falloff: expected one of {', '.join(SPOT_FALLOFFS)}, got {spot_falloff!r}")
    _check_sizes(path)
    params = _parameters(parameters)
    mi = mitsuba("scalar_rgb")
    try:
        with isolated_file_resolver(mi):
            ms = mi.load_file(path, optimize=False, **dict(params))
        parsed = _parse_scene(mi, path, params)
    except RuntimeError as exc:  # Mitsuba raises RuntimeError for every load failure
        msg = clean_mitsuba_message(exc)
        raise SceneError(msg if path in msg else f"{path}: {msg}") from None
    notes: list[str] = []
    cam, sample_count, rfilter = _read_camera(mi, ms, path, resolution, notes)
    integ_name, integ_params = _read_integrator(mi, parsed[0])
    shapes = _read_shapes(mi, ms, path, area_light_samples, integ_params["hide_emitters"], notes, parsed[0])
    lights, ambient, environment = _read_emitters(
        mi, ms, path, EmitterOptions(spot_falloff, area_light_samples, env_lights, path), notes)
    if integ_params["hide_emitters"]:
        notes.append("integrator hide_emitters: the camera sees no emitter; emitting surfaces get K_E = 0 (the "
                     "caster still shows a constant emitter's radiance where camera rays miss, but not an envmap's)")
    if not shapes.meshes and not shapes.quadrics:
        notes.append("scene has no shapes")
    for n in notes:
        warnings.warn(f"{path}: {n}", RuntimeWarning, stacklevel=2)
    return Scene(camera=cam, lights=shapes.area_lights + lights, meshes=shapes.meshes, quadrics=shapes.quadrics,
                 materials=shapes.materials, ambient=ambient, path=os.path.abspath(path), integrator=integ_name,
                 integrator_params=integ_params, source_files=_files_of(mi, path, parsed, params), warnings=tuple(notes),
                 sample_count=sample_count, parameters=params, film_filter=rfilter,
                 environment=None if integ_params["hide_emitters"] else environment)
