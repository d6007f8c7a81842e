"""Area emitters as the seed's lights: stratified point patches over the emitting surface."""

from __future__ import annotations

import math

import numpy as np

from .model import SpotLight, vector


def tessellate_quadric(kind: str, to_world: np.ndarray, segments: int = 64) -> tuple[np.ndarray, np.ndarray]:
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
    return tuple(SpotLight(name=f"{name}#area{k}", position=vector(pts[k]), direction=vector(normals[tri[k]]),
                           intensity=vector(i0), cutoff=math.pi / 2, beam_width=math.pi / 2, falloff="seed", sd=1.0,
                           area_source=name)
                 for k in range(count))
