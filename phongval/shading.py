"""The seed lecture's Phong model, evaluated on the ray caster's G-buffer.

    I = I_E + K_A I_AL + sum_i [ K_D (N.L_i) I_i + K_S (V.R_i)^n I_i ],   R_i = 2 (N.L_i) N - L_i

with I_i the light's intensity after attenuation 1/(c_a + l_a d + q_a d^2) (point and spot), the spot falloff, and
visibility (shadow rays). A light contributes only where N.L_i > 0. (V.R)^n is evaluated as
exp(n log1p(-h)) with h = 1 - V.R = |V - R|^2 / 2 computed from the vectors, not from the rounded dot product, so it
stays exact for n up to 1e6 and beyond near the mirror direction; (V.R)^n = 0 where V.R <= 0 (also at n = 0).

Orientation: N is the shading normal. A one-sided material reflects only where N.V > 0 (Mitsuba's convention);
a two-sided one uses N flipped towards the viewer. Emission (K_E, from an area emitter) is seen only from the front.

Render modes of the seed's slides: ``lit``, ``unlit`` (each material's flat colour, no lighting) and ``wireframe``
(triangle edges; parameter lines every 15 degrees on analytic shapes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from ._embree import (INTERSECT16, OCCLUDED16, PACKET, call_packet, packet_buffers, packet_occluded, packet_prim,
                      set_ray)
from .scene.envmap import env_lookup, miss_radiance
from .errors import InputError
from .raycast import (OFFSET_RELATIVE, GBuffer, RayCaster, camera_dir, camera_frame, hit_normals, nearest_hit,
                      quadric_t)
from .scene.model import DirectionalLight, PhongParams, Scene, SpotLight

__all__ = ["specular_power", "SampleTerms", "sample_terms", "shade_samples", "orient", "light_geometry", "LightSample",
           "render", "Basis", "compute_basis", "RENDER_MODES", "DEFAULT_TILE_SAMPLES"]

RENDER_MODES = ("lit", "unlit", "wireframe")
DEFAULT_TILE_SAMPLES = 1 << 16  # camera samples x lights per tile: bounds memory, keeps a tile in cache
WIREFRAME_WIDTH = 1.0  # line width in pixels


_BLOCK = 64  # pixels per work item of the fused lit kernel
_POINT, _SPOT, _DIRECTIONAL = 0, 1, 2
_FALLOFF_MITSUBA, _FALLOFF_SEED = 0, 1


@nb.njit(cache=True, inline="always")
def _pow1m(h, n):
    """(1 - h)^n for h = 1 - cos, as exp(n log1p(-h)); 0 where cos <= 0 (h >= 1)."""
    if h >= 1.0:
        return 0.0
    return math.exp(n * math.log1p(-h))


@nb.njit(cache=True, inline="always")
def _falloff(model, cutoff, beam, sd, cos_t, omc):
    """Spot falloff at angle theta from the axis, from cos(theta) and 1 - cos(theta) (computed stably)."""
    theta = 2.0 * math.asin(math.sqrt(min(max(0.5 * omc, 0.0), 1.0)))
    if model == _FALLOFF_MITSUBA:
        # Mitsuba (src/emitters/spot.cpp): 1 inside the beam, linear in the angle down to 0 at the cutoff
        if not cos_t > math.cos(cutoff):
            return 0.0
        if cos_t >= math.cos(beam) or cutoff <= beam:
            return 1.0
        return (cutoff - theta) / (cutoff - beam)
    if theta > cutoff or cos_t <= 0.0:
        return 0.0
    return _pow1m(omc, sd)


@nb.vectorize(["float64(float64, float64)"], cache=True)
def specular_power(h, n):
    """(V.R)^n from h = 1 - V.R (NumPy ufunc), stable for h -> 0 and n up to 1e6+; 0 where V.R <= 0."""
    return _pow1m(h, n)


def _light_code(light):
    """(kind, position, direction, intensity, attenuation, cutoff, beam, falloff model, sd) for the kernels."""
    if isinstance(light, DirectionalLight):
        return (_DIRECTIONAL, np.zeros(3), np.asarray(light.direction, float), np.asarray(light.irradiance, float),
                np.zeros(3), 0.0, 0.0, 0, 0.0)
    att = np.asarray(light.attenuation, float)
    if isinstance(light, SpotLight):
        model = _FALLOFF_MITSUBA if light.falloff == "mitsuba" else _FALLOFF_SEED
        return (_SPOT, np.asarray(light.position, float), np.asarray(light.direction, float),
                np.asarray(light.intensity, float), att, float(light.cutoff), float(light.beam_width), model,
                float(light.sd))
    return (_POINT, np.asarray(light.position, float), np.zeros(3), np.asarray(light.intensity, float), att,
            0.0, 0.0, 0, 0.0)


@nb.njit(cache=True, inline="always")
def _light_sample(kind, pos, dirn, inten, att, cutoff, beam, model, sd, px, py, pz, Nx, Ny, Nz, Vx, Vy, Vz,
                  gx, gy, gz, extent, offset_rel):
    """One light at one point: unit L towards the light, distance, the seed's I_L (attenuation, falloff), N.L,
    h = 1 - V.R, the shadow ray (origin offset along the geometric normal towards the light, tmax short of the
    light) and whether the light contributes (N.L > 0 and I_L > 0)."""
    if kind == _DIRECTIONAL:
        lx, ly, lz = -dirn[0], -dirn[1], -dirn[2]
        dd = np.inf
        scale = 1.0
    else:
        vx, vy, vz = pos[0] - px, pos[1] - py, pos[2] - pz
        dd = math.sqrt(vx * vx + vy * vy + vz * vz)
        if dd > 0.0:
            inv = 1.0 / dd
            lx, ly, lz = vx * inv, vy * inv, vz * inv
            a = att[0] + dd * (att[1] + att[2] * dd)
            scale = 1.0 / a if a > 0.0 else 0.0
        else:  # a light exactly at the point: direction undefined, no contribution
            lx = ly = lz = 0.0
            scale = 0.0
        if kind == _SPOT and scale > 0.0:
            cos_t = -(lx * dirn[0] + ly * dirn[1] + lz * dirn[2])
            wx, wy, wz = dirn[0] + lx, dirn[1] + ly, dirn[2] + lz  # |D + L|^2 = 2 (1 - cos theta)
            scale *= _falloff(model, cutoff, beam, sd, cos_t, 0.5 * (wx * wx + wy * wy + wz * wz))
    ir, ig, ib = scale * inten[0], scale * inten[1], scale * inten[2]
    nl = Nx * lx + Ny * ly + Nz * lz
    if not (nl > 0.0) or not (ir > 0.0 or ig > 0.0 or ib > 0.0):
        return lx, ly, lz, dd, ir, ig, ib, 0.0, np.inf, px, py, pz, 0.0, False
    rx, ry, rz = 2 * nl * Nx - lx, 2 * nl * Ny - ly, 2 * nl * Nz - lz
    ex, ey, ez = Vx - rx, Vy - ry, Vz - rz
    h = 0.5 * (ex * ex + ey * ey + ez * ez)  # 1 - V.R for unit V and R, without cancellation
    eps = min(offset_rel * max(abs(px), abs(py), abs(pz), extent), 0.5 * dd)
    sgn = -1.0 if gx * lx + gy * ly + gz * lz < 0.0 else 1.0
    tmax = dd - 2.0 * eps if dd < np.inf else np.inf
    return (lx, ly, lz, dd, ir, ig, ib, nl, h, px + sgn * eps * gx, py + sgn * eps * gy, pz + sgn * eps * gz,
            tmax, True)


@nb.njit(cache=True, inline="always")
def _half_terms(lx, ly, lz, Vx, Vy, Vz, Nx, Ny, Nz):
    """(1 - N.H, V.H) with H = (L + V) / |L + V|: 1 - N.H = |H - N|^2 / 2 from the vectors (no cancellation near the
    half-vector peak, as h = 1 - V.R) and V.H = L.H = |L + V| / 2 = cos(theta_d); (1, 0) where L = -V."""
    sx, sy, sz = lx + Vx, ly + Vy, lz + Vz
    s = math.sqrt(sx * sx + sy * sy + sz * sz)
    if not s > 0.0:
        return 1.0, 0.0
    inv = 1.0 / s
    dx, dy, dz = sx * inv - Nx, sy * inv - Ny, sz * inv - Nz
    return 0.5 * (dx * dx + dy * dy + dz * dz), 0.5 * s


@nb.njit(parallel=True, cache=True)
def _light_kernel(kind, pos, dirn, inten, att, cutoff, beam, model, sd, p, N, V, ng, active, extent, offset_rel,
                  L, dist, I, ndl, h, origin, tmax, lit, half, hb, vh):
    for ii in nb.prange(p.shape[0]):
        i = np.int64(ii)
        (L[i, 0], L[i, 1], L[i, 2], dist[i], I[i, 0], I[i, 1], I[i, 2], ndl[i], h[i], origin[i, 0], origin[i, 1],
         origin[i, 2], tmax[i], lit[i]) = _light_sample(
            kind, pos, dirn, inten, att, cutoff, beam, model, sd, p[i, 0], p[i, 1], p[i, 2], N[i, 0], N[i, 1],
            N[i, 2], V[i, 0], V[i, 1], V[i, 2], ng[i, 0], ng[i, 1], ng[i, 2], extent, offset_rel)
        if not active[i]:
            lit[i] = False
            ndl[i] = 0.0
            h[i] = np.inf
        if half:  # the model family's lobes (phongval.fitting.family): N.H for Blinn-Phong, V.H for Schlick's Fresnel
            if lit[i]:
                hb[i], vh[i] = _half_terms(L[i, 0], L[i, 1], L[i, 2], V[i, 0], V[i, 1], V[i, 2], N[i, 0], N[i, 1],
                                           N[i, 2])
            else:
                hb[i], vh[i] = np.inf, 0.0


@nb.njit(parallel=True, cache=True)
def _accumulate_light(li, ndl, I, h, lit, occ, diffuse, spec_h, spec_w, half, hb, vh, spec_hb, spec_vh):
    for ii in nb.prange(ndl.shape[0]):
        i = np.int64(ii)
        if lit[i] and not occ[i]:
            for c in range(3):
                diffuse[i, c] += ndl[i] * I[i, c]
                spec_w[i, li, c] = I[i, c]
            spec_h[i, li] = h[i]
            if half:
                spec_hb[i, li] = hb[i]
                spec_vh[i, li] = vh[i]


def _light_buffers(n, half: bool = False):
    """The light kernel's outputs for n samples; the half-vector pair (1 - N.H, V.H) in float32, or empty arrays
    when not wanted."""
    m = n if half else 0
    return (np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n), np.empty(n), np.empty((n, 3)),
            np.empty(n), np.empty(n, np.bool_), half, np.empty(m, np.float32), np.empty(m, np.float32))


@dataclass(frozen=True)
class SampleTerms:
    """The Phong basis of each camera sample (N samples, n_l lights).

    reflect (N,) bool: the material reflects towards the camera here; emit (N,) bool: the front of a surface;
    diffuse (N, 3) = sum_i (N.L_i) I_i v_i; spec_h (N, n_l) = 1 - V.R_i (inf where light i does not contribute);
    spec_w (N, n_l, 3) = I_i v_i where light i contributes (N.L_i > 0), else 0; background (N, 3) the radiance a
    sample that hits nothing shows (the constant emitter's and the environment map's, envmap.miss_radiance), 0 on
    hits (None: the constant emitter's alone). For the model family (phongval.fitting.family), float32 (N, n_l):
    spec_hb = 1 - N.H_i (inf where light i does not contribute) and spec_vh = V.H_i (0 there), H_i the half
    vector of V and L_i; None when not computed (sample_terms(half=False))."""
    pixel: np.ndarray
    material: np.ndarray
    hit: np.ndarray
    reflect: np.ndarray
    emit: np.ndarray
    diffuse: np.ndarray
    spec_h: np.ndarray
    spec_w: np.ndarray
    background: np.ndarray | None = None
    spec_hb: np.ndarray | None = None
    spec_vh: np.ndarray | None = None

    def specular(self, shininess: np.ndarray | float) -> np.ndarray:
        """sum_i (V.R_i)^n I_i v_i, shape (N, 3); shininess scalar or per sample (N,)."""
        n = np.asarray(shininess, dtype=np.float64)
        if n.ndim == 1:
            n = n[:, None]
        pw = specular_power(self.spec_h, n)
        return np.einsum("nl,nlc->nc", pw, self.spec_w)


def orient(scene: Scene, g: GBuffer):
    """(N, reflect, emit) at the samples of g: the shading normal N (N, 3), flipped towards the viewer for
    two-sided materials; reflect (N,) bool, the material reflects towards the camera; emit (N,) bool, the front."""
    twosided = np.array([m.twosided for m in scene.materials] + [False])
    cos_v = np.einsum("ij,ij->i", g.n_sh, g.view)
    ts = twosided[g.material] & g.hit
    back = ts & (cos_v < 0)
    N = np.where(back[:, None], -g.n_sh, g.n_sh)
    reflect = g.hit & ((cos_v > 0) | back)
    emit = g.hit & (cos_v > 0)
    return N, reflect, emit


class LightSample(NamedTuple):
    """One light at the samples of a G-buffer, without shadows (see `light_geometry`). L (N, 3) unit direction to
    the light; dist (N,) distance to it (inf for directional); I (N, 3) the irradiance it brings along L (the seed's
    I_i with falloff and attenuation); ndl (N,) N.L; h (N,) 1 - V.R; origin (N, 3), tmax (N,) its shadow ray;
    lit (N,) bool where it contributes; half, h_half (1 - N.H), v_dot_h (V.H): see `sample_terms` (empty here)."""
    L: np.ndarray
    dist: np.ndarray
    I: np.ndarray
    ndl: np.ndarray
    h: np.ndarray
    origin: np.ndarray
    tmax: np.ndarray
    lit: np.ndarray
    half: bool
    h_half: np.ndarray
    v_dot_h: np.ndarray


def light_geometry(caster: RayCaster, g: GBuffer, N: np.ndarray, reflect: np.ndarray):
    """For each light of the scene in turn, a LightSample at the samples of g. N and reflect come from `orient`.
    The arrays are reused: each light's overwrite the previous one's."""
    p = np.ascontiguousarray(g.p)
    V = np.ascontiguousarray(g.view)
    buf = _light_buffers(len(g))
    for light in caster.scene.lights:
        _light_kernel(*_light_code(light), p, N, V, g.n_geo, reflect, caster.extent, OFFSET_RELATIVE, *buf)
        yield LightSample(*buf)


def sample_terms(caster: RayCaster, g: GBuffer, shadows: bool = True, half: bool = True) -> SampleTerms:
    """The per-light Phong basis at each sample of G-buffer g (shadow rays cast to every light); half: also the
    half-vector terms 1 - N.H and V.H of the model family (SampleTerms.spec_hb, spec_vh)."""
    scene = caster.scene
    n = len(g)
    N, reflect, emit = orient(scene, g)
    nl = len(scene.lights)
    diffuse = np.zeros((n, 3))
    spec_h = np.full((n, nl), np.inf)
    spec_w = np.zeros((n, nl, 3))
    m = n if half else 0
    spec_hb, spec_vh = np.full((m, nl), np.inf, np.float32), np.zeros((m, nl), np.float32)
    buf = _light_buffers(n, half)
    p = np.ascontiguousarray(g.p)
    V = np.ascontiguousarray(g.view)
    for li, light in enumerate(scene.lights):
        _light_kernel(*_light_code(light), p, N, V, g.n_geo, reflect, caster.extent, OFFSET_RELATIVE, *buf)
        L, dist, I, ndl, h, origin, tmax, lit, _, hb, vh = buf
        occ = caster.occluded(origin, L, tmax, mask=lit) if shadows else np.zeros(n, np.bool_)
        _accumulate_light(li, ndl, I, h, lit, occ, diffuse, spec_h, spec_w, half, hb, vh, spec_hb, spec_vh)
    background = np.where(g.hit[:, None], 0.0, miss_radiance(scene.ambient, scene.environment, -g.view))
    return SampleTerms(pixel=g.pixel, material=g.material, hit=g.hit, reflect=reflect, emit=emit, diffuse=diffuse,
                       spec_h=spec_h, spec_w=spec_w, background=background, spec_hb=spec_hb if half else None,
                       spec_vh=spec_vh if half else None)


@nb.njit(parallel=True, cache=True)
def _shade_kernel(material, hit, reflect, emit, diffuse, spec_h, spec_w, k_e, k_a, k_d, k_s, k_n, ambient,
                  background, out):
    for ii in nb.prange(material.shape[0]):
        i = np.int64(ii)
        if not hit[i]:
            for c in range(3):
                out[i, c] = background[i, c]
            continue
        m = material[i]
        n = k_n[m]
        for c in range(3):
            v = k_d[m, c] * diffuse[i, c]
            if emit[i]:
                v += k_e[m, c]
            if reflect[i]:
                v += k_a[m, c] * ambient[c]
            if k_s[m, c] != 0.0:
                s = 0.0
                for li in range(spec_h.shape[1]):
                    if spec_w[i, li, c] != 0.0:
                        s += _pow1m(spec_h[i, li], n) * spec_w[i, li, c]
                v += k_s[m, c] * s
            out[i, c] = v


def _param_table(scene: Scene, params: dict[str, PhongParams] | None):
    mats = [params.get(m.name, m.phong) if params else m.phong for m in scene.materials]
    mats.append(PhongParams())  # index -1: misses
    k = {name: np.stack([getattr(p, name) for p in mats]) for name in ("k_e", "k_a", "k_d", "k_s")}
    k["n"] = np.array([p.shininess for p in mats])
    return k


def shade_samples(scene: Scene, terms: SampleTerms, params: dict[str, PhongParams] | None = None) -> np.ndarray:
    """The seed's radiance at each sample, shape (N, 3); misses show terms.background."""
    k = _param_table(scene, params)
    out = np.empty((len(terms.material), 3))
    bg = terms.background if terms.background is not None else np.tile(np.asarray(scene.ambient, float) / math.pi,
                                                                        (len(out), 1))
    _shade_kernel(terms.material, terms.hit, terms.reflect, terms.emit, terms.diffuse, terms.spec_h, terms.spec_w,
                  k["k_e"], k["k_a"], k["k_d"], k["k_s"], k["n"], np.asarray(scene.ambient, float), bg, out)
    return out


def _pack_lights(lights):
    codes = [_light_code(light) for light in lights]
    nl = len(codes)
    kind = np.array([c[0] for c in codes], np.int64)
    vec = lambda j: np.array([c[j] for c in codes], np.float64).reshape(nl, 3)  # noqa: E731
    sca = lambda j: np.array([c[j] for c in codes], np.float64)  # noqa: E731
    return (kind, vec(1), vec(2), vec(3), vec(4), sca(5), sca(6), np.array([c[7] for c in codes], np.int64), sca(8))


# one fused kernel by design (its length is the point): camera rays, float64 refinement, shading and shadow
# packets per block of 64 pixels, so that no per-sample array exists at any k (README "Measured figures")
@nb.njit(parallel=True, cache=True)
def _lit_rows(fn_isect, fn_occl, tris, args, has_tris, R, tx, ty, full_w, full_h, origin, near, far, y0, y1, width, k,
              offx, offy, embree_rows, v0, e1, e2, ng, F, VN, has_vn, tri_mat, q_kind, q_from, q_mat, q_flip,
              twosided, k_e, k_a, k_d, k_s, k_n, ambient, background, env_data, env_inv, l_kind, l_pos, l_dir, l_int,
              l_att, l_cut, l_beam, l_model, l_sd, extent, offset_rel, shadows, nthreads, out):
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
                        (lx, ly, lz, dd, ir, ig, ib, ndl, h, sx, sy, sz, tmax, lit) = _light_sample(
                            l_kind[li], l_pos[li], l_dir[li], l_int[li], l_att[li], l_cut[li], l_beam[li], l_model[li],
                            l_sd[li], P[j, 0], P[j, 1], P[j, 2], NN[j, 0], NN[j, 1], NN[j, 2], -D[j, 0], -D[j, 1],
                            -D[j, 2], G[j, 0], G[j, 1], G[j, 2], extent, offset_rel)
                        if not lit:
                            continue
                        spec = 0.0
                        if k_s[mm, 0] != 0.0 or k_s[mm, 1] != 0.0 or k_s[mm, 2] != 0.0:
                            spec = _pow1m(h, k_n[mm])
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


def _tiles(scene: Scene, supersample: int, tile_samples: int):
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
    k = _param_table(scene, params)
    if mode == "lit":
        k["lights"] = _pack_lights(scene.lights)
        k["twosided"] = np.array([m.twosided for m in scene.materials] + [False])
        k["ambient"] = np.asarray(scene.ambient, float)
        k["background"] = k["ambient"] / math.pi
        env = scene.environment
        k["env_data"] = env.scaled if env is not None else np.zeros((0, 1, 3))
        k["env_inv"] = env.from_world if env is not None else np.eye(3)
    # the fused lit path needs no per-tile memory: its bands only pace the progress reports
    band = max(tile_samples, 1 << 18) if mode == "lit" else tile_samples
    for rows in _tiles(scene, supersample, band):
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


@dataclass(frozen=True)
class Basis:
    """Per-pixel Phong basis images per material m (M materials), for fitting and for re-shading without ray casts.

    coverage (M, H, W): fraction of the pixel's samples on m that reflect; emission (M, H, W): fraction seeing
    m's front; diffuse (M, H, W, 3): mean of sum_i (N.L_i) I_i v_i over the pixel's samples (0 off m);
    specular(m, n) -> (H, W, 3) the same mean of sum_i (V.R_i)^n I_i v_i; pure (M, H, W) bool: every sample of the
    pixel is on m (no silhouette or material boundary inside the pixel); miss (H, W): the fraction of samples that
    hit nothing; background (H, W, 3): the mean over the pixel's samples of what its misses show (the constant
    emitter's I_AL / pi and the environment map along each ray; None: miss x I_AL / pi)."""
    shape: tuple[int, int]
    coverage: np.ndarray
    emission: np.ndarray
    diffuse: np.ndarray
    pure: np.ndarray
    ambient: np.ndarray
    miss: np.ndarray  # (H, W) fraction of the pixel's samples that hit nothing (they show the background)
    # per material, of its reflecting samples: (pixel (S,), h (S, n_l), w (S, n_l, 3) / samples of the pixel,
    # h_half = 1 - N.H (S, n_l) float32, v_dot_h = V.H (S, n_l) float32), the last two None without half vectors
    specular_samples: tuple
    samples: np.ndarray  # (H, W) camera samples per pixel (k^2, or per pixel when adaptive)
    background: np.ndarray | None = None  # (H, W, 3) what the misses show, averaged over the pixel's samples
    # (M, H, W, 3) the weighted mean over the pixel's samples of the squared diffuse term: with `diffuse`, the spread
    # of the diffuse integrand inside the pixel (noise.footprint_variance)
    diffuse_sq: np.ndarray | None = None
    # (H, W) bool: the pixel's samples do not all see the same set of lights (a shadow or terminator edge crosses it)
    light_set_varies: np.ndarray | None = None

    def specular(self, m: int, shininess: float) -> np.ndarray:
        pix, h, w = self.specular_samples[m][:3]
        H, W = self.shape
        vals = np.einsum("sl,slc->sc", specular_power(h, shininess), w)
        out = np.zeros((H * W, 3))
        for c in range(3):
            out[:, c] = np.bincount(pix, weights=vals[:, c], minlength=H * W)
        return out.reshape(H, W, 3)

    def radiance(self, params: list[PhongParams], ambient: np.ndarray | None = None) -> np.ndarray:
        """Re-shade from the basis: sum over materials of K_E E + K_A I_AL A + K_D D + K_S S(n), (H, W, 3).
        ambient overrides I_AL in the K_A term (a fit to a path reference without ambient light uses 1)."""
        amb = self.ambient if ambient is None else np.asarray(ambient, float)
        out = (self.background.copy() if self.background is not None  # what the misses show
               else self.miss[..., None] * (self.ambient / math.pi))
        for m, p in enumerate(params):
            out += (p.k_e * self.emission[m][..., None] + p.k_a * amb * self.coverage[m][..., None]
                    + p.k_d * self.diffuse[m])
            if np.any(p.k_s > 0):
                out += p.k_s * self.specular(m, p.shininess)
        return out


class BasisAccumulator:
    """Sums camera samples into a Basis; every sample carries the weight 1 / (samples of its pixel), so pixels may
    have different sample counts (adaptive supersampling)."""

    def __init__(self, scene: Scene):
        cam = scene.camera
        self.scene = scene
        self.H, self.W, self.M = cam.height, cam.width, len(scene.materials)
        npx = self.H * self.W
        self.npx = npx
        self.cov = np.zeros((self.M, npx))
        self.emi = np.zeros((self.M, npx))
        self.cnt = np.zeros((self.M, npx))
        self.dif = np.zeros((self.M, npx, 3))
        self.miss = np.zeros(npx)
        self.bg = np.zeros((npx, 3))
        self.total = np.zeros(npx)
        self.spec = [[] for _ in range(self.M)]
        self.dif_sq = np.zeros((self.M, npx, 3))
        # each sample's set of contributing lights, hashed to a float (random weights per light, fixed seed): a pixel
        # whose samples' hashes differ has a shadow or terminator edge inside it
        self.light_keys = 1.0 + np.random.default_rng(0).random(len(self.scene.lights))
        self.set_lo = np.full(npx, np.inf)
        self.set_hi = np.full(npx, -np.inf)

    def add(self, t: SampleTerms, weight: np.ndarray, texture: np.ndarray | None = None) -> None:
        """Add samples t with weights (N,); texture (N, 3) float64, each sample's T(x) multiplying its diffuse term
        (K_D(x) = k_d T(x), phongval.textures), or None for T = 1."""
        npx = self.npx
        diffuse = t.diffuse if texture is None else t.diffuse * texture
        self.total += np.bincount(t.pixel, minlength=npx)
        self.miss += np.bincount(t.pixel, weights=(~t.hit) * weight, minlength=npx)
        key = np.isfinite(t.spec_h).astype(np.float64) @ self.light_keys if len(self.light_keys) else \
            np.zeros(len(t.pixel))
        np.minimum.at(self.set_lo, t.pixel, key)
        np.maximum.at(self.set_hi, t.pixel, key)
        bg = t.background if t.background is not None else np.where(t.hit[:, None], 0.0, self.scene.ambient / math.pi)
        for c in range(3):
            self.bg[:, c] += np.bincount(t.pixel, weights=bg[:, c] * weight, minlength=npx)
        for m in range(self.M):
            on = t.material == m
            if not on.any():
                continue
            pix = t.pixel[on]
            wt = weight[on]
            self.cnt[m] += np.bincount(pix, minlength=npx)
            self.cov[m] += np.bincount(pix, weights=t.reflect[on] * wt, minlength=npx)
            self.emi[m] += np.bincount(pix, weights=t.emit[on] * wt, minlength=npx)
            for c in range(3):
                self.dif[m, :, c] += np.bincount(pix, weights=diffuse[on, c] * wt, minlength=npx)
                self.dif_sq[m, :, c] += np.bincount(pix, weights=diffuse[on, c] ** 2 * wt, minlength=npx)
            r = on & t.reflect
            half = (t.spec_hb[r], t.spec_vh[r]) if t.spec_hb is not None else (None, None)
            self.spec[m].append((t.pixel[r], t.spec_h[r], t.spec_w[r] * weight[r][:, None, None], *half))

    def basis(self) -> Basis:
        H, W, M = self.H, self.W, self.M
        nl = len(self.scene.lights)
        packed = []
        for m in range(M):
            parts = self.spec[m]
            if parts:
                half = all(s[3] is not None for s in parts)
                packed.append(tuple(np.concatenate([s[i] for s in parts]) if i < 3 or half else None
                                    for i in range(5)))
            else:
                packed.append((np.zeros(0, np.int64), np.zeros((0, nl)), np.zeros((0, nl, 3)),
                               np.zeros((0, nl), np.float32), np.zeros((0, nl), np.float32)))
        return Basis(shape=(H, W), coverage=self.cov.reshape(M, H, W),
                     emission=self.emi.reshape(M, H, W), diffuse=self.dif.reshape(M, H, W, 3),
                     pure=(self.cnt == self.total[None, :]).reshape(M, H, W), ambient=self.scene.ambient,
                     miss=self.miss.reshape(H, W), specular_samples=tuple(packed), samples=self.total.reshape(H, W),
                     background=self.bg.reshape(H, W, 3), diffuse_sq=self.dif_sq.reshape(M, H, W, 3),
                     light_set_varies=(self.set_hi > self.set_lo).reshape(H, W))


def compute_basis(scene: Scene, supersample: int = 1, shadows: bool = True, caster: RayCaster | None = None,
                  tile_samples: int = DEFAULT_TILE_SAMPLES, texture=None, half: bool = True) -> Basis:
    """The per-pixel, per-material Phong basis of the whole image (tiled like `render`). texture : a callable
    GBuffer -> (N, 3) T(x) per sample (phongval.textures.TextureEvaluator), multiplying each sample's diffuse term
    before it is accumulated; None: T = 1. texture(g) is called before the tile's Phong terms are computed and its
    result read (np.asarray) after them, so an evaluator may work meanwhile (TextureEvaluator's Mitsuba kernel does).
    half: also store each specular sample's 1 - N.H and V.H (float32) for the model family (phongval.fitting.family)."""
    caster = caster or RayCaster(scene)
    acc = BasisAccumulator(scene)
    w = 1.0 / supersample ** 2
    for rows in _tiles(scene, supersample, tile_samples):
        g = caster.primary(supersample, rows)
        tex = None if texture is None else texture(g)  # started first: Mitsuba evaluates it while the terms run
        t = sample_terms(caster, g, shadows, half)
        acc.add(t, np.full(len(g), w), None if tex is None else np.asarray(tex))
    return acc.basis()
