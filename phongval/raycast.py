"""Camera rays and intersection: Embree (embreex) for triangles, exact float64 intersection for analytic shapes.

Embree works in float32; every triangle hit it reports is refined in float64 against the same triangle (plane
distance and barycentrics), so positions agree with Mitsuba's to ~1e-7 of the scene's size. Misses are a boolean
mask plus t = inf. Shadow-ray origins are offset along the geometric normal by an amount that scales with the
scene (`ray_offset`), and the offset never exceeds half the distance to the light.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .scene import Camera, Scene

__all__ = ["GBuffer", "RayCaster", "camera_rays", "pixel_samples", "ray_offset", "OFFSET_RELATIVE"]

OFFSET_RELATIVE = 1e-5  # shadow-ray offset, relative to max(|p|_inf, scene extent): ~100x float32 rounding
_THREADS = max(1, min(2, os.cpu_count() or 1))


def pixel_samples(camera: Camera, supersample: int, rows: slice | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                                        np.ndarray]:
    """Film sample positions for a stratified k x k supersample of each pixel (k = 1: the pixel centre).

    Returns (pixel index into the (H*W) image, film x, film y), each shape (N,), samples of a pixel contiguous.
    Film coordinates are in pixels of the full film, the crop offset included."""
    k = int(supersample)
    rows = rows or slice(0, camera.height)
    ys = np.arange(camera.height)[rows]
    xs = np.arange(camera.width)
    off = (np.arange(k) + 0.5) / k
    # order: pixel-major (y, x), then sub-sample (j, i)
    py, px, sj, si = np.meshgrid(ys, xs, off, off, indexing="ij")
    pix = (py * camera.width + px).reshape(-1)
    fx = (px + si + camera.crop_offset[0]).reshape(-1)
    fy = (py + sj + camera.crop_offset[1]).reshape(-1)
    return pix, fx, fy


def camera_rays(camera: Camera, fx: np.ndarray, fy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                         np.ndarray]:
    """Rays of Mitsuba's perspective camera through film positions (fx, fy) in pixels.

    With u = fx / W, v = fy / H: d ~ (1 - 2u) tan(x_fov/2) left + (1 - 2v) tan(x_fov/2) H/W up + dir.
    Returns origins (N, 3), unit directions (N, 3), tnear (N,) and tfar (N,) from the near and far clip planes
    (Mitsuba starts rays on the near plane: t = near_clip / cos)."""
    tx = math.tan(math.radians(camera.x_fov) / 2)
    ty = tx * camera.full_height / camera.full_width
    u = fx / camera.full_width
    v = fy / camera.full_height
    local = np.stack([(1 - 2 * u) * tx, (1 - 2 * v) * ty, np.ones_like(u)], axis=-1)
    norm = np.sqrt(np.einsum("ij,ij->i", local, local))
    d = (local @ camera.to_world[:3, :3].T) / norm[:, None]
    o = np.broadcast_to(camera.origin, d.shape)
    return o, d, camera.near_clip * norm, camera.far_clip * norm


def ray_offset(p: np.ndarray, extent: float) -> np.ndarray:
    """Shadow-ray origin offset for hit points p (N, 3): OFFSET_RELATIVE * max(|p|_inf, extent)."""
    return OFFSET_RELATIVE * np.maximum(np.abs(p).max(axis=1), extent)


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


class RayCaster:
    """Intersection against a Scene. Built once (Embree BVH over all meshes); thread-safe for queries."""

    def __init__(self, scene: Scene):
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh as EmbreeMesh

        self.scene = scene
        self.extent = scene.extent
        verts, faces, normals, shape_of, mat_of, local = [], [], [], [], [], []
        base = 0
        for si, m in enumerate(scene.meshes):
            F = m.faces
            if len(F) == 0:
                continue
            verts.append(m.vertices)
            faces.append(F + base)
            nrm = m.normals if m.normals is not None else np.full_like(m.vertices, np.nan)
            normals.append(nrm)
            shape_of.append(np.full(len(F), si))
            mat_of.append(np.full(len(F), m.material))
            local.append(np.arange(len(F)))
            base += len(m.vertices)
        self.n_meshes = len(scene.meshes)
        if verts:
            V = np.concatenate(verts)
            F = np.concatenate(faces)
            self._N = np.concatenate(normals)
            self._tri_shape = np.concatenate(shape_of)
            self._tri_mat = np.concatenate(mat_of)
            self._tri_local = np.concatenate(local)
            self._F = F
            self._v0 = V[F[:, 0]]
            self._e1 = V[F[:, 1]] - self._v0
            self._e2 = V[F[:, 2]] - self._v0
            cr = np.cross(self._e1, self._e2)
            ln = np.linalg.norm(cr, axis=1)
            self._area2 = ln
            with np.errstate(invalid="ignore", divide="ignore"):
                self._ng = np.where(ln[:, None] > 0, cr / ln[:, None], 0.0)
            # vertex normals: NaN or zero-length ones fall back to the face normal
            self._has_vn = np.all(np.isfinite(self._N[F]), axis=(1, 2)) & np.all(
                np.linalg.norm(self._N[F], axis=2) > 0, axis=1)
            self._embree = rtcs.EmbreeScene()
            EmbreeMesh(self._embree, V.astype(np.float32), F.astype(np.int32))
        else:
            self._embree = None
            self._F = np.zeros((0, 3), np.int64)
        self._quadrics = scene.quadrics
        self._q_from = [q.from_world for q in scene.quadrics]
        self._pool = ThreadPoolExecutor(_THREADS) if _THREADS > 1 else None

    # ------------------------------------------------------------------------------------------- embree queries
    def _embree_run(self, o32, d32, dists, query):
        n = len(o32)
        if self._pool is None or n < 20000:
            return self._embree.run(o32, d32, dists=dists, query=query)
        cuts = np.linspace(0, n, _THREADS + 1).astype(int)
        futs = [self._pool.submit(self._embree.run, o32[a:b], d32[a:b], dists[a:b], query)
                for a, b in zip(cuts[:-1], cuts[1:])]
        return np.concatenate([f.result() for f in futs])

    def _triangles_first(self, o, d, tnear, tfar):
        """Nearest triangle hit: (t, global triangle index or -1), refined in float64."""
        n = len(o)
        t = np.full(n, np.inf)
        tri = np.full(n, -1, np.int64)
        if self._embree is None or n == 0:
            return t, tri
        # Embree's tnear is not exposed by embreex: start rays at the near plane instead
        o_near = o + d * tnear[:, None]
        o32 = np.ascontiguousarray(o_near, dtype=np.float32)
        d32 = np.ascontiguousarray(d, dtype=np.float32)
        dist = np.ascontiguousarray(np.minimum(tfar - tnear, np.finfo(np.float32).max), dtype=np.float32)
        prim = self._embree_run(o32, d32, dist, "INTERSECT").astype(np.int64)
        hit = prim >= 0
        idx = np.nonzero(hit)[0]
        pr = prim[idx]
        # float64 refinement: distance to the triangle's plane along the ray
        ng = self._ng[pr]
        denom = np.einsum("ij,ij->i", d[idx], ng)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = np.einsum("ij,ij->i", self._v0[pr] - o[idx], ng) / denom
        ok = np.isfinite(tt) & (tt > 0)
        t[idx[ok]] = tt[ok]
        tri[idx[ok]] = pr[ok]
        return t, tri

    # ----------------------------------------------------------------------------------------- analytic shapes
    def _quadric_t(self, qi, o, d, tmin, tmax):
        """Nearest t in (tmin, tmax) where the ray meets quadric qi (inf if none), float64."""
        q = self._quadrics[qi]
        A = self._q_from[qi]
        ol = o @ A[:3, :3].T + A[:3, 3]
        dl = d @ A[:3, :3].T
        t = np.full(len(o), np.inf)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            if q.kind == "disk":
                tt = -ol[:, 2] / dl[:, 2]
                pl = ol + tt[:, None] * dl
                ok = (pl[:, 0] ** 2 + pl[:, 1] ** 2 <= 1) & (tt > tmin) & (tt < tmax)
                t[ok] = tt[ok]
                return t
            if q.kind == "sphere":
                a = np.einsum("ij,ij->i", dl, dl)
                tc = -np.einsum("ij,ij->i", ol, dl) / a
                c = ol + tc[:, None] * dl
                h2 = 1 - np.einsum("ij,ij->i", c, c)
                dt = np.sqrt(h2 / a)
                roots = (tc - dt, tc + dt)
                valid = lambda tt: (h2 >= 0) & (tt > tmin) & (tt < tmax)  # noqa: E731
            else:  # cylinder x^2 + y^2 = 1, 0 <= z <= 1
                o2, d2 = ol[:, :2], dl[:, :2]
                a = np.einsum("ij,ij->i", d2, d2)
                tc = -np.einsum("ij,ij->i", o2, d2) / a
                c = o2 + tc[:, None] * d2
                h2 = 1 - np.einsum("ij,ij->i", c, c)
                dt = np.sqrt(h2 / a)
                roots = (tc - dt, tc + dt)

                def valid(tt):
                    z = ol[:, 2] + tt * dl[:, 2]
                    return (h2 >= 0) & (tt > tmin) & (tt < tmax) & (z >= 0) & (z <= 1)
            for tt in roots[::-1]:  # the nearer root wins
                ok = valid(tt)
                t[ok] = tt[ok]
        return t

    def _quadric_geometry(self, qi, p):
        """Outward unit normals (N, 3) and local (theta, phi) at points p on quadric qi."""
        q = self._quadrics[qi]
        A = self._q_from[qi]
        pl = p @ A[:3, :3].T + A[:3, 3]
        if q.kind == "sphere":
            nl = pl
        elif q.kind == "disk":
            nl = np.tile([0.0, 0.0, 1.0], (len(p), 1))
        else:
            nl = np.stack([pl[:, 0], pl[:, 1], np.zeros(len(p))], -1)
        n = nl @ A[:3, :3]  # inverse transpose of to_world's linear part
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        if q.flip_normals:
            n = -n
        r = np.linalg.norm(pl, axis=1)
        theta = np.arccos(np.clip(pl[:, 2] / np.maximum(r, 1e-300), -1, 1))
        phi = np.arctan2(pl[:, 1], pl[:, 0])
        return n, np.stack([theta, phi], -1)

    # ------------------------------------------------------------------------------------------------- public
    def intersect(self, o: np.ndarray, d: np.ndarray, tnear: np.ndarray, tfar: np.ndarray,
                  pixel: np.ndarray | None = None) -> GBuffer:
        """Nearest hits of rays (o (N,3), unit d (N,3)) in (tnear, tfar) as a GBuffer."""
        n = len(d)
        o = np.ascontiguousarray(np.broadcast_to(o, d.shape), dtype=np.float64)
        t, tri = self._triangles_first(o, d, tnear, tfar)
        shape = np.where(tri >= 0, self._tri_shape[tri] if len(self._F) else -1, -1)
        qhit = np.full(n, -1)
        for qi in range(len(self._quadrics)):
            tq = self._quadric_t(qi, o, d, tnear, np.minimum(t, tfar))
            closer = tq < t
            t[closer] = tq[closer]
            qhit[closer] = qi
            tri[closer] = -1
        hit = np.isfinite(t)
        shape = np.where(qhit >= 0, self.n_meshes + qhit, np.where(tri >= 0, shape, -1))
        p = o + d * np.where(hit, t, 0.0)[:, None]
        n_geo = np.zeros((n, 3))
        n_sh = np.zeros((n, 3))
        bary = np.zeros((n, 2))
        edge = np.full(n, np.inf)  # distance to the nearest triangle edge (or grid line), world units
        material = np.full(n, -1, np.int64)
        ti = np.nonzero(tri >= 0)[0]
        if len(ti):
            pr = tri[ti]
            material[ti] = self._tri_mat[pr]
            n_geo[ti] = self._ng[pr]
            # barycentrics of the refined point (float64)
            w = p[ti] - self._v0[pr]
            e1, e2 = self._e1[pr], self._e2[pr]
            d11 = np.einsum("ij,ij->i", e1, e1)
            d12 = np.einsum("ij,ij->i", e1, e2)
            d22 = np.einsum("ij,ij->i", e2, e2)
            w1 = np.einsum("ij,ij->i", w, e1)
            w2 = np.einsum("ij,ij->i", w, e2)
            det = d11 * d22 - d12 * d12
            with np.errstate(invalid="ignore", divide="ignore"):
                b1 = (d22 * w1 - d12 * w2) / det
                b2 = (d11 * w2 - d12 * w1) / det
            b1 = np.clip(np.nan_to_num(b1), 0, 1)
            b2 = np.clip(np.nan_to_num(b2), 0, 1 - b1)
            b0 = 1 - b1 - b2
            bary[ti] = np.stack([b1, b2], -1)
            Fi = self._F[pr]
            vn = (b0[:, None] * self._N[Fi[:, 0]] + b1[:, None] * self._N[Fi[:, 1]] + b2[:, None] * self._N[Fi[:, 2]])
            ln = np.linalg.norm(vn, axis=1)
            good = self._has_vn[pr] & (ln > 0) & np.isfinite(ln)
            with np.errstate(invalid="ignore", divide="ignore"):
                n_sh[ti] = np.where(good[:, None], vn / ln[:, None], n_geo[ti])
            # heights of the triangle over each edge: 2 area / |edge|
            area2 = self._area2[pr]
            e0 = np.linalg.norm(e2 - e1, axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                hts = np.stack([area2 / e0, area2 / np.linalg.norm(e2, axis=1),
                                area2 / np.linalg.norm(e1, axis=1)], -1)
            edge[ti] = np.min(np.stack([b0, b1, b2], -1) * hts, axis=1)
        for qi, q in enumerate(self._quadrics):
            sel = np.nonzero(qhit == qi)[0]
            if len(sel) == 0:
                continue
            ng, tp = self._quadric_geometry(qi, p[sel])
            n_geo[sel] = ng
            n_sh[sel] = ng
            bary[sel] = tp
            material[sel] = q.material
            # wireframe of an analytic shape: parameter lines every 15 degrees
            step = math.radians(15)
            scale = np.linalg.norm(q.to_world[:3, :3], axis=0).mean()
            dist_ang = np.minimum(np.abs((tp[:, 0] + step / 2) % step - step / 2),
                                  np.abs((tp[:, 1] + step / 2) % step - step / 2))
            edge[sel] = dist_ang * scale
        view = -d
        return GBuffer(pixel=np.arange(n) if pixel is None else pixel, hit=hit, t=t, p=p, n_geo=n_geo, n_sh=n_sh,
                       view=view, shape=shape, material=material,
                       prim=np.where(tri >= 0, self._tri_local[tri] if len(self._F) else -1, -1), bary=bary,
                       edge=edge)

    def occluded(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray) -> np.ndarray:
        """True where a ray from o along unit d meets any surface in (0, tmax)."""
        n = len(o)
        occ = np.zeros(n, bool)
        if n == 0:
            return occ
        if self._embree is not None:
            o32 = np.ascontiguousarray(o, dtype=np.float32)
            d32 = np.ascontiguousarray(d, dtype=np.float32)
            dist = np.ascontiguousarray(np.minimum(tmax, np.finfo(np.float32).max), dtype=np.float32)
            occ |= self._embree_run(o32, d32, dist, "OCCLUDED") >= 0
        rest = ~occ
        if len(self._quadrics) and rest.any():
            idx = np.nonzero(rest)[0]
            for qi in range(len(self._quadrics)):
                tq = self._quadric_t(qi, o[idx], d[idx], 0.0, tmax[idx])
                occ[idx[np.isfinite(tq)]] = True
        return occ

    def primary(self, supersample: int = 1, rows: slice | None = None) -> GBuffer:
        """The G-buffer of the camera's k x k stratified samples for the given pixel rows."""
        pix, fx, fy = pixel_samples(self.scene.camera, supersample, rows)
        o, d, tn, tf = camera_rays(self.scene.camera, fx, fy)
        return self.intersect(o, d, tn, tf, pixel=pix)

    def footprint(self, g: GBuffer) -> np.ndarray:
        """The width of one pixel at each hit, world units (for wireframe lines)."""
        cam = self.scene.camera
        ang = 2 * math.tan(math.radians(cam.x_fov) / 2) / cam.full_width
        return np.where(g.hit, g.t, 0.0) * ang
