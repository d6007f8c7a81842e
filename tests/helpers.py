"""Small scene builders for phongval's tests: everything is constructed directly in Python (no XML, no Mitsuba)."""

from __future__ import annotations

import math

import numpy as np

from phongval.caster import RayCaster, sample_terms, shade_samples
from phongval.scene import Camera, Material, PhongParams, Quadric, Scene, TriangleMesh


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def tangent_frame(normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal (u, v, n) with u x v = n (right-handed), for a unit-izable normal."""
    n = unit(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = unit(np.cross(helper, n))
    v = np.cross(n, u)
    return u, v, n


def look_at(origin, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Mitsuba's look_at: a 4x4 to_world whose columns are left, up, view direction and position."""
    o = np.asarray(origin, dtype=np.float64)
    d = unit(np.asarray(target, dtype=np.float64) - o)
    left = unit(np.cross(np.asarray(up, dtype=np.float64), d))
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, o
    return m


def camera(origin=(0.0, 0.0, 5.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), x_fov=40.0, width=16,
           height=16) -> Camera:
    """A perspective camera at `origin` looking at `target` (the origin by default)."""
    return Camera(to_world=look_at(origin, target, up), x_fov=float(x_fov), width=width, height=height,
                  full_width=width, full_height=height)


def square_plane(center=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0), half_size=1.0, material=0,
                 name="plane") -> TriangleMesh:
    """A square of side 2 half_size centred at `center`, as two triangles whose face normal is `normal`."""
    u, v, _ = tangent_frame(normal)
    c = np.asarray(center, dtype=np.float64)
    s = float(half_size)
    verts = np.stack([c - s * u - s * v, c + s * u - s * v, c + s * u + s * v, c - s * u + s * v])
    # (v1 - v0) x (v2 - v0) = (2s u) x (2s u + 2s v) = 4 s^2 (u x v) = 4 s^2 n: the face normal is `normal`
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    return TriangleMesh(name=name, vertices=verts, faces=faces, normals=None, material=material)


def sphere(center=(0.0, 0.0, 0.0), radius=1.0, material=0, name="sphere", flip_normals=False) -> Quadric:
    """A sphere Quadric: to_world = translate(center) * scale(radius) applied to the unit sphere."""
    translate = np.eye(4)
    translate[:3, 3] = center
    scale = np.diag([radius, radius, radius, 1.0])
    return Quadric(name=name, kind="sphere", to_world=translate @ scale, material=material,
                   flip_normals=flip_normals)


def material(name="mat", k_e=0.0, k_a=0.0, k_d=0.0, k_s=0.0, n=1.0, twosided=False, color=(0.5, 0.5, 0.5),
             bsdf="diffuse") -> Material:
    return Material(name=name, bsdf=bsdf, bsdf_params={},
                    phong=PhongParams(k_e=k_e, k_a=k_a, k_d=k_d, k_s=k_s, shininess=n),
                    color=np.array(color, dtype=np.float64), twosided=twosided)


def scene(lights=(), meshes=(), quadrics=(), materials=None, ambient=0.0, cam: Camera | None = None) -> Scene:
    """A Scene from its parts; ambient (the seed's I_AL) is a number or (3,) RGB."""
    if materials is None:
        materials = (material(),)
    amb = np.array(ambient, dtype=np.float64).reshape(-1)
    if amb.size == 1:
        amb = np.repeat(amb, 3)
    return Scene(camera=cam or camera(), lights=tuple(lights), meshes=tuple(meshes), quadrics=tuple(quadrics),
                 materials=tuple(materials), ambient=amb)


def cast(scene_: Scene, origins, targets, caster: RayCaster | None = None):
    """G-buffer of rays from origins (N, 3) (or one (3,)) towards targets (N, 3), tnear = 0, tfar = inf."""
    targets = np.atleast_2d(np.asarray(targets, dtype=np.float64))
    origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), targets.shape)
    d = np.ascontiguousarray(unit(targets - origins))
    caster = caster or RayCaster(scene_)
    n = len(d)
    return caster, caster.intersect(np.ascontiguousarray(origins), d, np.zeros(n), np.full(n, np.inf))


def radiance(scene_: Scene, origins, targets, shadows=True, params=None, caster: RayCaster | None = None):
    """The Phong radiance (N, 3) seen along rays from origins towards targets, and the G-buffer."""
    caster, g = cast(scene_, origins, targets, caster)
    terms = sample_terms(caster, g, shadows)
    return shade_samples(scene_, terms, params), g


def spherical(theta, phi=0.0) -> np.ndarray:
    """Unit vector at polar angle theta from +z and azimuth phi (radians)."""
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
