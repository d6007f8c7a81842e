"""Rendering an image with the caster: the render modes lit, unlit and wireframe.

The lit mode runs one fused kernel per block of _BLOCK pixels: camera rays, float64 refinement, shading and shadow
packets (Embree 4's rtcIntersect16 / rtcOccluded16 from numba, on both cores), with no per-sample arrays kept."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..errors import InputError
from ..scene.envmap import env_lookup
from ..scene.model import PhongParams, Scene
from ._embree import INTERSECT16, OCCLUDED16, PACKET, call_packet, packet_buffers, packet_occluded, packet_prim, set_ray
from .camera import camera_dir, camera_frame
from .lights import light_sample, pack_lights, pow1m, table_index
from .raycast import OFFSET_RELATIVE, RayCaster, hit_normals, nearest_hit, quadric_t
from .shading import DEFAULT_TILE_SAMPLES, RENDER_MODES, WIREFRAME_WIDTH, param_table

_BLOCK = 64  # pixels per work item of the fused lit kernel


# one fused kernel by design (its length is the point): camera rays, float64 refinement, shading and shadow
# packets per block of 64 pixels, so that no per-sample array exists at any k (README "Measured figures")
@nb.njit(parallel=True, cache=True)
def _lit_rows(fn_isect, fn_occl, tris, args, has_tris, R, tx, ty, full_w, full_h, origin, near, far, y0, y1, width, k,
              offx, offy, embree_rows, v0, e1, e2, ng, F, VN, has_vn, tri_mat, q_kind, q_from, q_mat, q_flip,
              twosided, k_e, k_a, k_d, k_s, k_n, ambient, background, env_data, env_inv, l_kind, l_pos, l_dir, l_int,
              l_att, l_cut, l_beam, l_model, l_sd, t_dir, t_irr, t_len, extent, offset_rel, shadows, nthreads, out):
    """The lit image of pixel rows y0..y1, fused: each thread takes whole pixels and, 16 camera samples at a time,
    traces a primary packet, refines the hits in float64, shades them, traces one shadow packet per light, and
    writes the mean of each pixel's k*k samples into `out` (row-major pixels of the band)."""
    npix = (y1 - y0) * width
    k2 = k * k
    inv_k = 1.0 / k
    inv_k2 = 1.0 / k2
    nl = l_kind.shape[0]
    nblocks = (npix + _BLOCK - 1) // _BLOCK
    ox, oy, oz = origin[0], origin[1], origin[2]
    # blocks of _BLOCK pixels are dealt to the threads in turn (block b to thread b mod T): balanced whatever the
    # scene, with a static schedule
    for cc in nb.prange(nthreads):
        c = np.int64(cc)
        rb, valid = packet_buffers()
        rbi = rb.view(np.uint32)
        sb, svalid = packet_buffers()
        sbi = sb.view(np.uint32)
        D = np.empty((PACKET, 3))
        P = np.empty((PACKET, 3))
        NN = np.empty((PACKET, 3))
        G = np.empty((PACKET, 3))
        SO = np.empty((PACKET, 3))
        SD = np.empty((PACKET, 3))
        ST = np.empty(PACKET)
        TN = np.empty(PACKET)
        TF = np.empty(PACKET)
        acc = np.empty((PACKET, 3))
        con = np.empty((PACKET, 3))
        pix = np.empty(PACKET, np.int64)
        gpix = np.empty(PACKET, np.int64)  # the image pixel and the sample's index within it (lights.table_index)
        gsub = np.empty(PACKET, np.int64)
        mat = np.empty(PACKET, np.int64)
        live = np.zeros(PACKET, np.bool_)
        for blk in range(c, nblocks, nthreads):
            s0 = blk * _BLOCK * k2
            s1 = min(npix, (blk + 1) * _BLOCK) * k2
            for q in range(blk * _BLOCK, min(npix, (blk + 1) * _BLOCK)):
                out[q, 0] = 0.0
                out[q, 1] = 0.0
                out[q, 2] = 0.0
            # walk (pixel, sub-sample) with counters: no integer division per sample
            pp = blk * _BLOCK
            col = pp % width
            row = y0 + pp // width
            si = 0
            sj = 0
            for s in range(s0, s1, PACKET):
                m = min(PACKET, s1 - s)
                for j in range(PACKET):
                    valid[j] = 0
                    if j < m:
                        pix[j] = pp
                        gpix[j] = row * width + col
                        gsub[j] = sj * k + si
                        fx = col + (si + 0.5) * inv_k + offx
                        fy = row + (sj + 0.5) * inv_k + offy
                        si += 1
                        if si == k:
                            si = 0
                            sj += 1
                            if sj == k:
                                sj = 0
                                pp += 1
                                col += 1
                                if col == width:
                                    col = 0
                                    row += 1
                        D[j, 0], D[j, 1], D[j, 2], norm = camera_dir(R, tx, ty, full_w, full_h, fx, fy)
                        TN[j] = near * norm
                        TF[j] = far * norm
                        if has_tris:
                            set_ray(rb, rbi, j, ox, oy, oz, D[j, 0], D[j, 1], D[j, 2], TN[j], TF[j])
                            valid[j] = -1
                if has_tris:
                    call_packet(fn_isect, valid.ctypes.data, tris, rb.ctypes.data, args)
                for j in range(m):
                    tri = packet_prim(rbi, j) if has_tris else np.int64(-1)
                    if tri >= 0:
                        tri = embree_rows[tri]
                    dx, dy, dz = D[j, 0], D[j, 1], D[j, 2]
                    best, tri, qhit = nearest_hit(ox, oy, oz, dx, dy, dz, TN[j], TF[j], tri, v0, ng, q_kind, q_from)
                    live[j] = False
                    if best == np.inf:
                        for ch in range(3):
                            acc[j, ch] = background[ch]
                        if env_data.shape[0] > 0:  # an environment map (phongval.scene.envmap): Mitsuba's lookup
                            er, eg, eb = env_lookup(env_data, env_inv, dx, dy, dz)
                            acc[j, 0] += er
                            acc[j, 1] += eg
                            acc[j, 2] += eb
                        continue
                    px, py, pz = ox + best * dx, oy + best * dy, oz + best * dz
                    gx, gy, gz, nx, ny, nz, _, _ = hit_normals(tri, qhit, px, py, pz, v0, e1, e2, ng, F, VN, has_vn,
                                                            q_kind, q_from, q_flip)
                    mm = tri_mat[tri] if qhit < 0 else q_mat[qhit]
                    cos_v = -(nx * dx + ny * dy + nz * dz)
                    emit = cos_v > 0.0
                    reflect = emit
                    if twosided[mm] and cos_v < 0.0:
                        nx, ny, nz = -nx, -ny, -nz
                        reflect = True
                    for ch in range(3):
                        acc[j, ch] = (k_e[mm, ch] if emit else 0.0) + (k_a[mm, ch] * ambient[ch] if reflect else 0.0)
                    live[j] = reflect
                    mat[j] = mm
                    P[j, 0], P[j, 1], P[j, 2] = px, py, pz
                    NN[j, 0], NN[j, 1], NN[j, 2] = nx, ny, nz
                    G[j, 0], G[j, 1], G[j, 2] = gx, gy, gz
                for li in range(nl):
                    traced = False
                    for j in range(PACKET):
                        svalid[j] = 0
                        if j >= m or not live[j]:
                            continue
                        mm = mat[j]
                        ldir, lint = l_dir[li], l_int[li]
                        if t_len[li] > 0:  # an environment region: this sample's own direction from its table
                            e = table_index(gpix[j], gsub[j], li, t_len[li])
                            ldir, lint = t_dir[li, e], t_irr[li, e]
                        (lx, ly, lz, dd, ir, ig, ib, ndl, h, sx, sy, sz, tmax, lit) = light_sample(
                            l_kind[li], l_pos[li], ldir, lint, l_att[li], l_cut[li], l_beam[li], l_model[li],
                            l_sd[li], P[j, 0], P[j, 1], P[j, 2], NN[j, 0], NN[j, 1], NN[j, 2], -D[j, 0], -D[j, 1],
                            -D[j, 2], G[j, 0], G[j, 1], G[j, 2], extent, offset_rel)
                        if not lit:
                            continue
                        spec = 0.0
                        if k_s[mm, 0] != 0.0 or k_s[mm, 1] != 0.0 or k_s[mm, 2] != 0.0:
                            spec = pow1m(h, k_n[mm])
                        con[j, 0] = (k_d[mm, 0] * ndl + k_s[mm, 0] * spec) * ir
                        con[j, 1] = (k_d[mm, 1] * ndl + k_s[mm, 1] * spec) * ig
                        con[j, 2] = (k_d[mm, 2] * ndl + k_s[mm, 2] * spec) * ib
                        if not shadows:
                            for ch in range(3):
                                acc[j, ch] += con[j, ch]
                            continue
                        SO[j, 0], SO[j, 1], SO[j, 2] = sx, sy, sz
                        SD[j, 0], SD[j, 1], SD[j, 2] = lx, ly, lz
                        ST[j] = tmax
                        svalid[j] = -1
                        traced = True
                        if has_tris:
                            set_ray(sb, sbi, j, sx, sy, sz, lx, ly, lz, 0.0, tmax)
                    if not traced:
                        continue
                    if has_tris:
                        call_packet(fn_occl, svalid.ctypes.data, tris, sb.ctypes.data, args)
                    for j in range(m):
                        if svalid[j] == 0:
                            continue
                        blocked = has_tris and packet_occluded(sb, j)
                        qi = 0
                        while not blocked and qi < q_kind.shape[0]:
                            blocked = quadric_t(q_kind[qi], q_from[qi], SO[j, 0], SO[j, 1], SO[j, 2], SD[j, 0],
                                                 SD[j, 1], SD[j, 2], 0.0, ST[j]) < np.inf
                            qi += 1
                        if not blocked:
                            for ch in range(3):
                                acc[j, ch] += con[j, ch]
                for j in range(m):
                    for ch in range(3):
                        out[pix[j], ch] += acc[j, ch] * inv_k2


def _render_lit_rows(caster: RayCaster, k: dict, supersample: int, rows: slice, shadows: bool, out: np.ndarray):
    cam = caster.scene.camera
    a = caster.arrays
    tris = caster.embree
    R, tx, ty, fw, fh = camera_frame(cam)
    _lit_rows(INTERSECT16, OCCLUDED16, tris.handle if tris else 0, tris.args if tris else 0, tris is not None,
              R, tx, ty, fw, fh, np.asarray(cam.origin, np.float64), cam.near_clip, cam.far_clip, rows.start,
              rows.stop, cam.width, supersample, float(cam.crop_offset[0]), float(cam.crop_offset[1]),
              a.embree_rows, a.v0, a.e1, a.e2, a.ng, a.F, a.VN, a.has_vn, a.tri_mat, a.q_kind, a.q_from,
              a.q_mat, a.q_flip, k["twosided"], k["k_e"], k["k_a"], k["k_d"], k["k_s"], k["n"], k["ambient"],
              k["background"], k["env_data"], k["env_inv"], *k["lights"], caster.extent, OFFSET_RELATIVE, shadows,
              nb.get_num_threads(), out)


def tiles(scene: Scene, supersample: int, tile_samples: int):
    """Row ranges holding about tile_samples camera samples (divided among the lights: memory per tile is
    ~ samples x lights)."""
    cam = scene.camera
    per_row = cam.width * supersample * supersample * max(1, len(scene.lights))
    rows_per_tile = max(1, tile_samples // per_row)
    for y0 in range(0, cam.height, rows_per_tile):
        yield slice(y0, min(cam.height, y0 + rows_per_tile))


def render(scene: Scene, mode: str = "lit", params: dict[str, PhongParams] | None = None, supersample: int = 1,
           shadows: bool = True, caster: RayCaster | None = None, tile_samples: int = DEFAULT_TILE_SAMPLES,
           progress=None) -> np.ndarray:
    """Render the scene with the ray caster: (H, W, 3) float64 linear radiance, each pixel the mean of its
    k x k stratified samples (the box integral Mitsuba's box filter gives). progress(done_rows, rows) is called per
    tile."""

    if mode not in RENDER_MODES:
        raise InputError(f"--mode: expected one of {', '.join(RENDER_MODES)}, got {mode!r}")
    if supersample < 1:
        raise InputError(f"--supersample: expected an integer >= 1, got {supersample}")
    caster = caster or RayCaster(scene)
    cam = scene.camera
    img = np.empty((cam.height * cam.width, 3))  # every pixel is written by its band
    colors = np.stack([m.color for m in scene.materials] + [np.zeros(3)])
    k = param_table(scene, params)
    if mode == "lit":
        k["lights"] = pack_lights(scene.lights)
        k["twosided"] = np.array([m.twosided for m in scene.materials] + [False])
        k["ambient"] = np.asarray(scene.ambient, float)
        k["background"] = k["ambient"] / math.pi
        env = scene.environment
        k["env_data"] = env.scaled if env is not None else np.zeros((0, 1, 3))
        k["env_inv"] = env.from_world if env is not None else np.eye(3)
    # the fused lit path needs no per-tile memory: its bands only pace the progress reports
    band = max(tile_samples, 1 << 18) if mode == "lit" else tile_samples
    for rows in tiles(scene, supersample, band):
        if mode == "lit":
            _render_lit_rows(caster, k, supersample, rows, shadows, img[rows.start * cam.width:rows.stop * cam.width])
            if progress:
                progress(rows.stop, cam.height)
            continue
        g = caster.primary(supersample, rows, want_edges=(mode == "wireframe"))
        if mode == "unlit":
            vals = colors[g.material] + k["k_e"][g.material]
            vals[~g.hit] = 0.0
        else:
            line = g.edge < 0.5 * WIREFRAME_WIDTH * caster.footprint(g)
            vals = np.where((g.hit & line)[:, None], np.maximum(colors[g.material], 0.25), 0.0)
        # the k*k samples of a pixel are contiguous and tiles hold whole rows (pixel_samples)
        img[rows.start * cam.width:rows.stop * cam.width] = vals.reshape(-1, supersample ** 2, 3).mean(axis=1)
        if progress:
            progress(rows.stop, cam.height)
    return img.reshape(cam.height, cam.width, 3)
