"""Intersection: Embree (embreex's library) for triangles, exact float64 intersection for analytic shapes, into a
GBuffer.

Embree works in float32; every triangle hit it reports is refined in float64 against the same triangle (plane
distance and barycentrics), so positions agree with Mitsuba's to ~1e-7 of the scene's size. Misses are a boolean
mask plus t = inf. Shadow-ray origins are offset along the geometric normal by an amount that scales with the
scene (OFFSET_RELATIVE x max(|p|_inf, scene size), applied in shading's light kernels), and the offset never
exceeds half the distance to the light.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..scene.model import Scene
from ..threads import over_range
from ._embree import EmbreeTriangles, trace_first, trace_occluded
from .camera import row_range, tile_rays

OFFSET_RELATIVE = 1e-5  # shadow-ray offset, relative to max(|p|_inf, scene extent): ~100x float32 rounding


_SPHERE, _DISK, _CYLINDER = 0, 1, 2


_KIND_CODE = {"sphere": _SPHERE, "disk": _DISK, "cylinder": _CYLINDER}


@nb.njit(cache=True, inline="always")
def quadric_t(kind, A, ox, oy, oz, dx, dy, dz, tmin, tmax):
    """Nearest t in (tmin, tmax) where the ray meets the unit quadric of `kind` in the frame A (3, 4) = from_world."""
    olx = A[0, 0] * ox + A[0, 1] * oy + A[0, 2] * oz + A[0, 3]
    oly = A[1, 0] * ox + A[1, 1] * oy + A[1, 2] * oz + A[1, 3]
    olz = A[2, 0] * ox + A[2, 1] * oy + A[2, 2] * oz + A[2, 3]
    dlx = A[0, 0] * dx + A[0, 1] * dy + A[0, 2] * dz
    dly = A[1, 0] * dx + A[1, 1] * dy + A[1, 2] * dz
    dlz = A[2, 0] * dx + A[2, 1] * dy + A[2, 2] * dz
    inf = np.inf
    if kind == _DISK:
        if dlz == 0.0:
            return inf
        tt = -olz / dlz
        x = olx + tt * dlx
        y = oly + tt * dly
        if x * x + y * y <= 1.0 and tt > tmin and tt < tmax:
            return tt
        return inf
    if kind == _SPHERE:
        a = dlx * dlx + dly * dly + dlz * dlz
        tc = -(olx * dlx + oly * dly + olz * dlz) / a
        cx = olx + tc * dlx
        cy = oly + tc * dly
        cz = olz + tc * dlz
        h2 = 1.0 - (cx * cx + cy * cy + cz * cz)
        if h2 < 0.0:
            return inf
        dt = math.sqrt(h2 / a)
        if tc - dt > tmin and tc - dt < tmax:
            return tc - dt
        if tc + dt > tmin and tc + dt < tmax:
            return tc + dt
        return inf
    # cylinder x^2 + y^2 = 1, 0 <= z <= 1
    a = dlx * dlx + dly * dly
    if a == 0.0:
        return inf
    tc = -(olx * dlx + oly * dly) / a
    cx = olx + tc * dlx
    cy = oly + tc * dly
    h2 = 1.0 - (cx * cx + cy * cy)
    if h2 < 0.0:
        return inf
    dt = math.sqrt(h2 / a)
    for tt in (tc - dt, tc + dt):
        z = olz + tt * dlz
        if tt > tmin and tt < tmax and z >= 0.0 and z <= 1.0:
            return tt
    return inf


@nb.njit(cache=True, inline="always")
def nearest_hit(ox, oy, oz, dx, dy, dz, tnear, tfar, tri, v0, ng, q_kind, q_from):
    """Refine Embree's triangle hit in float64 and test the analytic shapes: (t, triangle or -1, quadric or -1)."""
    best = np.inf
    if tri >= 0:
        den = dx * ng[tri, 0] + dy * ng[tri, 1] + dz * ng[tri, 2]
        num = (v0[tri, 0] - ox) * ng[tri, 0] + (v0[tri, 1] - oy) * ng[tri, 1] + (v0[tri, 2] - oz) * ng[tri, 2]
        if den != 0.0 and num / den > 0.0:
            best = num / den
        else:
            tri = -1
    qhit = -1
    for qi in range(q_kind.shape[0]):
        tq = quadric_t(q_kind[qi], q_from[qi], ox, oy, oz, dx, dy, dz, tnear, min(best, tfar))
        if tq < best:
            best = tq
            qhit = qi
    if qhit >= 0:
        tri = -1
    return best, tri, qhit


@nb.njit(cache=True, inline="always")
def _barycentrics(tri, px, py, pz, v0, e1, e2):
    wx, wy, wz = px - v0[tri, 0], py - v0[tri, 1], pz - v0[tri, 2]
    d11 = e1[tri, 0] ** 2 + e1[tri, 1] ** 2 + e1[tri, 2] ** 2
    d22 = e2[tri, 0] ** 2 + e2[tri, 1] ** 2 + e2[tri, 2] ** 2
    d12 = e1[tri, 0] * e2[tri, 0] + e1[tri, 1] * e2[tri, 1] + e1[tri, 2] * e2[tri, 2]
    w1 = wx * e1[tri, 0] + wy * e1[tri, 1] + wz * e1[tri, 2]
    w2 = wx * e2[tri, 0] + wy * e2[tri, 1] + wz * e2[tri, 2]
    det = d11 * d22 - d12 * d12
    b1 = (d22 * w1 - d12 * w2) / det if det > 0 else 0.0
    b2 = (d11 * w2 - d12 * w1) / det if det > 0 else 0.0
    b1 = min(max(b1, 0.0), 1.0)
    b2 = min(max(b2, 0.0), 1.0 - b1)
    return b1, b2, d11, d22


@nb.njit(cache=True, inline="always")
def hit_normals(tri, qhit, px, py, pz, v0, e1, e2, ng, F, VN, has_vn, q_kind, q_from, q_flip):
    """Geometric and shading normals at a hit (float64), and the barycentrics (b1, b2) when computed."""
    b1 = b2 = 0.0
    if qhit < 0:
        gx, gy, gz = ng[tri, 0], ng[tri, 1], ng[tri, 2]
        sx, sy, sz = gx, gy, gz
        if has_vn[tri]:
            b1, b2, _, _ = _barycentrics(tri, px, py, pz, v0, e1, e2)
            b0 = 1.0 - b1 - b2
            f0, f1, f2 = F[tri, 0], F[tri, 1], F[tri, 2]
            nx = b0 * VN[f0, 0] + b1 * VN[f1, 0] + b2 * VN[f2, 0]
            ny = b0 * VN[f0, 1] + b1 * VN[f1, 1] + b2 * VN[f2, 1]
            nz = b0 * VN[f0, 2] + b1 * VN[f1, 2] + b2 * VN[f2, 2]
            ln = math.sqrt(nx * nx + ny * ny + nz * nz)
            if ln > 0.0 and ln < np.inf:
                sx, sy, sz = nx / ln, ny / ln, nz / ln
        return gx, gy, gz, sx, sy, sz, b1, b2
    A = q_from[qhit]
    lx = A[0, 0] * px + A[0, 1] * py + A[0, 2] * pz + A[0, 3]
    ly = A[1, 0] * px + A[1, 1] * py + A[1, 2] * pz + A[1, 3]
    lz = A[2, 0] * px + A[2, 1] * py + A[2, 2] * pz + A[2, 3]
    kind = q_kind[qhit]
    if kind == _SPHERE:
        nlx, nly, nlz = lx, ly, lz
    elif kind == _DISK:
        nlx, nly, nlz = 0.0, 0.0, 1.0
    else:
        nlx, nly, nlz = lx, ly, 0.0
    # normals transform with the inverse transpose of to_world's linear part: A[:3, :3]^T
    nx = A[0, 0] * nlx + A[1, 0] * nly + A[2, 0] * nlz
    ny = A[0, 1] * nlx + A[1, 1] * nly + A[2, 1] * nlz
    nz = A[0, 2] * nlx + A[1, 2] * nly + A[2, 2] * nlz
    ln = math.sqrt(nx * nx + ny * ny + nz * nz)
    sgn = -1.0 if q_flip[qhit] else 1.0
    gx, gy, gz = sgn * nx / ln, sgn * ny / ln, sgn * nz / ln
    return gx, gy, gz, gx, gy, gz, b1, b2


@nb.njit(nogil=True, cache=True)
def _surface(o, d, tnear, tfar, prim, v0, e1, e2, ng, area2, F, VN, has_vn, tri_mat, tri_shape, tri_local,
             q_kind, q_from, q_mat, q_flip, q_scale, n_meshes, want_edges, t, p, n_geo, n_sh, shape, material,
             prim_out, bary, edge, lo, hi):
    step = math.radians(15.0)
    ostep = np.int64(1) if o.shape[0] > 1 else np.int64(0)
    for ii in range(lo, hi):  # rays lo .. hi - 1 (phongval.threads.over_range)
        i = np.int64(ii)
        oi = i * ostep
        ox, oy, oz = o[oi, 0], o[oi, 1], o[oi, 2]
        dx, dy, dz = d[i, 0], d[i, 1], d[i, 2]
        best, tri, qhit = nearest_hit(ox, oy, oz, dx, dy, dz, tnear[i], tfar[i], prim[i], v0, ng, q_kind, q_from)
        t[i] = best
        shape[i] = -1
        material[i] = -1
        prim_out[i] = -1
        edge[i] = np.inf
        bary[i, 0] = 0.0
        bary[i, 1] = 0.0
        if best == np.inf:
            for c in range(3):
                p[i, c] = 0.0
                n_geo[i, c] = 0.0
                n_sh[i, c] = 0.0
            continue
        px, py, pz = ox + best * dx, oy + best * dy, oz + best * dz
        p[i, 0], p[i, 1], p[i, 2] = px, py, pz
        (n_geo[i, 0], n_geo[i, 1], n_geo[i, 2], n_sh[i, 0], n_sh[i, 1], n_sh[i, 2], b1, b2) = hit_normals(
            tri, qhit, px, py, pz, v0, e1, e2, ng, F, VN, has_vn, q_kind, q_from, q_flip)
        if qhit < 0:
            material[i] = tri_mat[tri]
            shape[i] = tri_shape[tri]
            prim_out[i] = tri_local[tri]
            if want_edges or has_vn[tri]:
                b1, b2, d11, d22 = _barycentrics(tri, px, py, pz, v0, e1, e2)
                bary[i, 0] = b1
                bary[i, 1] = b2
                if want_edges:
                    # distance to the nearest edge: barycentric times the triangle's height over that edge
                    b0 = 1.0 - b1 - b2
                    l0 = math.sqrt((e2[tri, 0] - e1[tri, 0]) ** 2 + (e2[tri, 1] - e1[tri, 1]) ** 2
                                   + (e2[tri, 2] - e1[tri, 2]) ** 2)
                    ar = area2[tri]
                    edge[i] = min(b0 * ar / l0 if l0 > 0 else 0.0, b1 * ar / math.sqrt(d22) if d22 > 0 else 0.0,
                                  b2 * ar / math.sqrt(d11) if d11 > 0 else 0.0)
        else:
            material[i] = q_mat[qhit]
            shape[i] = n_meshes + qhit
            A = q_from[qhit]
            lx = A[0, 0] * px + A[0, 1] * py + A[0, 2] * pz + A[0, 3]
            ly = A[1, 0] * px + A[1, 1] * py + A[1, 2] * pz + A[1, 3]
            lz = A[2, 0] * px + A[2, 1] * py + A[2, 2] * pz + A[2, 3]
            r = math.sqrt(lx * lx + ly * ly + lz * lz)
            theta = math.acos(min(max(lz / r, -1.0), 1.0)) if r > 0 else 0.0
            phi = math.atan2(ly, lx)
            bary[i, 0] = theta
            bary[i, 1] = phi
            if want_edges:
                da = min(abs((theta + step / 2) % step - step / 2), abs((phi + step / 2) % step - step / 2))
                edge[i] = da * q_scale[qhit]


@nb.njit(nogil=True, cache=True)
def _quadrics_occluded(o, d, tmax, q_kind, q_from, occ, lo, hi):
    ostep = np.int64(1) if o.shape[0] > 1 else np.int64(0)
    for ii in range(lo, hi):
        i = np.int64(ii)
        if occ[i]:
            continue
        oi = i * ostep
        for qi in range(q_kind.shape[0]):
            if quadric_t(q_kind[qi], q_from[qi], o[oi, 0], o[oi, 1], o[oi, 2], d[i, 0], d[i, 1], d[i, 2], 0.0,
                          tmax[i]) < np.inf:
                occ[i] = True
                break


@dataclass(frozen=True)
class GBuffer:
    """Per camera sample (N of them): what the primary ray hit.

    pixel (N,) int64 index into the image (row-major); hit (N,) bool; t (N,) float64 (inf where missed);
    p, n_geo, n_sh, view (N, 3) float64 (view = unit vector from the point towards the camera; n_geo and n_sh
    as the shape defines them, not flipped towards the viewer); shape, material, prim (N,) int64 (-1 where
    missed; prim is the triangle index within its mesh, -1 for analytic shapes); bary (N, 2) barycentrics (b1, b2)
    for triangles, local (theta, phi) for analytic shapes; footprint (N,) the width of one pixel at the hit."""
    pixel: np.ndarray
    hit: np.ndarray
    t: np.ndarray
    p: np.ndarray
    n_geo: np.ndarray
    n_sh: np.ndarray
    view: np.ndarray
    shape: np.ndarray
    material: np.ndarray
    prim: np.ndarray
    bary: np.ndarray
    edge: np.ndarray

    def __len__(self):
        return len(self.pixel)


def _origins(o: np.ndarray) -> np.ndarray:
    """Ray origins as a contiguous (N, 3) array, or (1, 3) when every ray shares one (a broadcast view)."""
    o = np.atleast_2d(o)
    if o.shape[0] > 1 and o.strides[0] == 0:
        o = o[:1]
    return np.ascontiguousarray(o, dtype=np.float64)


@dataclass(frozen=True)
class CasterArrays:
    """A caster's geometry as the numba kernels take it (shading's fused lit kernel traces with these).

    Triangles, T of them (zero-area ones included, never hit): v0, e1, e2 : (T, 3) float64, the first vertex and
    the two edges; ng : (T, 3) unit face normals (0 for zero area); area2 : (T,) twice the area; F : (T, 3) int64
    vertex indices into VN : (V, 3) vertex normals (NaN where a mesh has none); has_vn : (T,) bool, all three
    vertex normals usable; tri_mat, tri_shape, tri_local : (T,) int64 material, mesh index and index within the
    mesh; embree_rows : (E,) int64, the triangle of each primitive Embree holds. Quadrics, Q of them: q_kind :
    (Q,) int64 shape code; q_from : (Q, 3, 4) world-to-object; q_mat : (Q,) int64; q_flip : (Q,) bool, flipped
    normals; q_scale : (Q,) float64 mean axis scale."""
    v0: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    ng: np.ndarray
    area2: np.ndarray
    F: np.ndarray
    VN: np.ndarray
    has_vn: np.ndarray
    tri_mat: np.ndarray
    tri_shape: np.ndarray
    tri_local: np.ndarray
    embree_rows: np.ndarray
    q_kind: np.ndarray
    q_from: np.ndarray
    q_mat: np.ndarray
    q_flip: np.ndarray
    q_scale: np.ndarray


class RayCaster:
    """Intersection against a Scene: one Embree BVH over all meshes (float32, refined in float64) plus the
    analytic shapes. Built once; queries are thread-safe."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.extent = scene.extent
        self.n_meshes = len(scene.meshes)
        verts, faces, normals, shape_of, mat_of, local = [], [], [], [], [], []
        base = 0
        for si, m in enumerate(scene.meshes):
            if len(m.faces) == 0:
                continue
            verts.append(m.vertices)
            faces.append(m.faces + base)
            normals.append(m.normals if m.normals is not None else np.full_like(m.vertices, np.nan))
            shape_of.append(np.full(len(m.faces), si))
            mat_of.append(np.full(len(m.faces), m.material))
            local.append(np.arange(len(m.faces)))
            base += len(m.vertices)
        if verts:
            V = np.concatenate(verts)
            F = np.concatenate(faces).astype(np.int64)
            self._VN = np.ascontiguousarray(np.concatenate(normals))
            self._tri_shape = np.concatenate(shape_of).astype(np.int64)
            self._tri_mat = np.concatenate(mat_of).astype(np.int64)
            self._tri_local = np.concatenate(local).astype(np.int64)
        else:
            V = np.zeros((0, 3))
            F = np.zeros((0, 3), np.int64)
            self._VN = np.zeros((0, 3))
            self._tri_shape = self._tri_mat = self._tri_local = np.zeros(0, np.int64)
        self._F = F
        self._v0 = V[F[:, 0]]
        self._e1 = V[F[:, 1]] - self._v0
        self._e2 = V[F[:, 2]] - self._v0
        cr = np.cross(self._e1, self._e2)
        self._area2 = np.linalg.norm(cr, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            self._ng = np.where(self._area2[:, None] > 0, cr / self._area2[:, None], 0.0)
        vn = self._VN[F] if len(F) else np.zeros((0, 3, 3))
        self._has_vn = (np.all(np.isfinite(vn), axis=(1, 2)) & np.all(np.linalg.norm(vn, axis=2) > 0, axis=1)
                        if len(F) else np.zeros(0, bool))
        # zero-area triangles can never be hit (Embree skips them as well); keep them out of the BVH
        self._embree = EmbreeTriangles(V, F[self._area2 > 0]) if np.any(self._area2 > 0) else None
        self._embree_rows = np.nonzero(self._area2 > 0)[0]
        qs = scene.quadrics
        self._q_kind = np.array([_KIND_CODE[q.kind] for q in qs], np.int64)
        self._q_from = np.ascontiguousarray(np.array([q.from_world[:3, :] for q in qs]).reshape(len(qs), 3, 4))
        self._q_mat = np.array([q.material for q in qs], np.int64)
        self._q_flip = np.array([q.flip_normals for q in qs], np.bool_)
        self._q_scale = np.array([np.linalg.norm(q.to_world[:3, :3], axis=0).mean() for q in qs], np.float64)

    @property
    def arrays(self) -> CasterArrays:
        """The geometry arrays the numba kernels take (views of the caster's own, not copies)."""
        return CasterArrays(v0=self._v0, e1=self._e1, e2=self._e2, ng=self._ng, area2=self._area2, F=self._F,
                            VN=self._VN, has_vn=self._has_vn, tri_mat=self._tri_mat, tri_shape=self._tri_shape,
                            tri_local=self._tri_local, embree_rows=self._embree_rows, q_kind=self._q_kind,
                            q_from=self._q_from, q_mat=self._q_mat, q_flip=self._q_flip, q_scale=self._q_scale)

    @property
    def embree(self):
        """The Embree scene of the triangles (phongval.caster._embree.EmbreeTriangles), None when there are none."""
        return self._embree

    def nearest_triangles(self, o, d, tnear, tfar) -> np.ndarray:
        """The nearest triangle hit by each ray (its row in `arrays`), -1 for a miss: Embree alone, no refinement
        and no quadrics (the primary-ray cost the benchmarks measure)."""
        return self._triangles(o, d, tnear, tfar)

    def _triangles(self, o, d, tnear, tfar) -> np.ndarray:
        if self._embree is None:
            return np.full(len(d), -1, np.int64)
        prim = trace_first(self._embree, o, d, tnear, tfar)
        hit = prim >= 0
        prim[hit] = self._embree_rows[prim[hit]]
        return prim

    def intersect(self, o: np.ndarray, d: np.ndarray, tnear: np.ndarray, tfar: np.ndarray,
                  pixel: np.ndarray | None = None, want_edges: bool = False) -> GBuffer:
        """Nearest hits of rays (o (N,3) or (1,3), unit d (N,3)) in (tnear, tfar) as a GBuffer (with distances to
        the nearest triangle edge, for wireframes, when want_edges)."""
        d = np.ascontiguousarray(d, dtype=np.float64)
        o = _origins(o)
        n = len(d)
        tnear = np.ascontiguousarray(np.broadcast_to(tnear, (n,)), dtype=np.float64)
        tfar = np.ascontiguousarray(np.broadcast_to(tfar, (n,)), dtype=np.float64)
        prim = self._triangles(o, d, tnear, tfar)
        t = np.empty(n)
        p = np.empty((n, 3))
        n_geo = np.empty((n, 3))
        n_sh = np.empty((n, 3))
        shape = np.empty(n, np.int64)
        material = np.empty(n, np.int64)
        prim_out = np.empty(n, np.int64)
        bary = np.empty((n, 2))
        edge = np.empty(n)
        over_range(_surface, n, o, d, tnear, tfar, prim, self._v0, self._e1, self._e2, self._ng, self._area2, self._F,
                 self._VN, self._has_vn, self._tri_mat, self._tri_shape, self._tri_local, self._q_kind, self._q_from,
                 self._q_mat, self._q_flip, self._q_scale, self.n_meshes, want_edges, t, p, n_geo, n_sh, shape,
                 material, prim_out, bary, edge)
        return GBuffer(pixel=np.arange(n) if pixel is None else pixel, hit=np.isfinite(t), t=t, p=p, n_geo=n_geo,
                       n_sh=n_sh, view=-d, shape=shape, material=material, prim=prim_out, bary=bary, edge=edge)

    def occluded(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray, mask: np.ndarray | None = None
                 ) -> np.ndarray:
        """True where a ray from o (N,3) along unit d (N,3) meets any surface in (0, tmax); rays where `mask` is
        False are not traced (reported unoccluded)."""
        d = np.ascontiguousarray(d, dtype=np.float64)
        o = _origins(o)
        tmax = np.ascontiguousarray(np.broadcast_to(tmax, (len(d),)), dtype=np.float64)
        if self._embree is not None:
            occ = trace_occluded(self._embree, o, d, tmax, mask)
        else:
            occ = np.zeros(len(d), np.bool_)
        if len(self._q_kind):
            skip = occ.copy() if mask is None else occ | ~np.asarray(mask, np.bool_)
            over_range(_quadrics_occluded, len(d), o, d, tmax, self._q_kind, self._q_from, skip)
            occ |= skip if mask is None else (skip & np.asarray(mask, np.bool_))
        return occ

    def primary(self, supersample: int = 1, rows: slice | None = None, want_edges: bool = False) -> GBuffer:
        """The G-buffer of the camera's k x k stratified samples for the given pixel rows."""
        cam = self.scene.camera
        o, d, tn, tf = tile_rays(cam, supersample, rows)
        y0, _ = row_range(cam, rows)
        pix = y0 * cam.width + np.arange(len(d)) // (supersample * supersample)
        return self.intersect(o, d, tn, tf, pixel=pix, want_edges=want_edges)

    def footprint(self, g: GBuffer) -> np.ndarray:
        """The width of one pixel at each hit, world units (for wireframe lines)."""
        cam = self.scene.camera
        ang = 2 * math.tan(math.radians(cam.x_fov) / 2) / cam.full_width
        return np.where(g.hit, g.t, 0.0) * ang
