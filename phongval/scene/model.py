"""The scene model: camera, lights, shapes and materials as frozen values, float64 arrays.

Units (the correspondence the fits rely on):
- point and spot lights: the seed's I_0 is Mitsuba's intensity (W/sr); attenuation 1/(c_a + l_a d + q_a d^2) with
  the physical default (0, 0, 1), so K_D (N.L) I_L equals a diffuse BSDF's radiance when K_D = rho/pi;
- directional: I_L = Mitsuba's irradiance (W/m^2), L = -direction;
- constant emitter of radiance L: the ambient I_AL = pi L, the irradiance an unoccluded surface receives, so a
  diffuse surface has K_A = rho/pi as well (exact only where nothing occludes the sky);
- envmap emitter: N shadowed directional lights, one per median-cut region of the map (phongval.scene.envmap), and
  the map itself on Scene.environment for camera rays that miss;
- area emitter of radiance L_e on a surface of area A: the surface gets I_E = L_e (seen from its front) and lights
  the scene as N patches, each the seed's spot light with sd = 1, a 90 degree cutoff and I_0 = L_e A / N.

How Mitsuba XML becomes this model is phongval.scene.reader's (and its helpers')."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .envmap import EnvironmentMap

DEFAULT_AREA_LIGHT_SAMPLES = 16


PHYSICAL_ATTENUATION = (0.0, 0.0, 1.0)


SPOT_FALLOFFS = ("mitsuba", "seed")


QUADRIC_KINDS = ("sphere", "disk", "cylinder")


def vector(a, n=3) -> np.ndarray:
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
    """A directional light: no attenuation. direction : unit vector the light travels along; L = -direction.
    samples : for a region of an environment map (phongval.scene.envmap.region_samples), (directions (K, 3) the
    light travels along, irradiance (K, 3)): the caster's sample takes one of them, a pixel's samples a run of them
    (phongval.caster.lights.table_index), instead of (direction, irradiance), which stay the region's centroid and
    moment for what reads the light as one; None for a plain directional light."""
    name: str
    direction: np.ndarray
    irradiance: np.ndarray
    samples: tuple | None = None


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
    k_e: np.ndarray = field(default_factory=lambda: vector(0.0))
    k_a: np.ndarray = field(default_factory=lambda: vector(0.0))
    k_d: np.ndarray = field(default_factory=lambda: vector(0.0))
    k_s: np.ndarray = field(default_factory=lambda: vector(0.0))
    shininess: float = 1.0

    def __post_init__(self):
        for name in ("k_e", "k_a", "k_d", "k_s"):
            object.__setattr__(self, name, vector(getattr(self, name)))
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
    texture_notes: tuple[str, ...] = ()  # one per textured value whose mean stands in for it (see TEXTURE_FATE)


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
    environment: EnvironmentMap | None = None  # an envmap emitter: what camera rays that miss see (phongval.scene.envmap)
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
