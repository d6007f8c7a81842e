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

import numba as nb
import numpy as np

from .raycast import GBuffer, RayCaster, _nearest, _normals
from .scene import DirectionalLight, PhongParams, PointLight, Scene, SpotLight

__all__ = ["light_terms", "spot_falloff", "specular_power", "SampleTerms", "sample_terms", "shade_samples",
           "render", "Basis", "compute_basis", "RENDER_MODES", "DEFAULT_TILE_SAMPLES"]

RENDER_MODES = ("lit", "unlit", "wireframe")
DEFAULT_TILE_SAMPLES = 1 << 16  # camera samples x lights per tile: bounds memory, keeps a tile in cache
WIREFRAME_WIDTH = 1.0  # line width in pixels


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


def spot_falloff(light: SpotLight, cos_theta: np.ndarray, one_minus_cos: np.ndarray) -> np.ndarray:
    """The spot falloff of `light` at angle theta from its axis, given cos(theta) and 1 - cos(theta)."""
    model = _FALLOFF_MITSUBA if light.falloff == "mitsuba" else _FALLOFF_SEED
    c = np.asarray(cos_theta, np.float64).reshape(-1)
    h = np.asarray(one_minus_cos, np.float64).reshape(-1)
    return np.array([_falloff(model, light.cutoff, light.beam_width, light.sd, ci, hi) for ci, hi in zip(c, h)])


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
            lx, ly, lz = vx / dd, vy / dd, vz / dd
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


@nb.njit(parallel=True, cache=True)
def _light_kernel(kind, pos, dirn, inten, att, cutoff, beam, model, sd, p, N, V, ng, active, extent, offset_rel,
                  L, dist, I, ndl, h, origin, tmax, lit):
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


@nb.njit(parallel=True, cache=True)
def _accumulate_light(li, ndl, I, h, lit, occ, diffuse, spec_h, spec_w):
    for ii in nb.prange(ndl.shape[0]):
        i = np.int64(ii)
        if lit[i] and not occ[i]:
            for c in range(3):
                diffuse[i, c] += ndl[i] * I[i, c]
                spec_w[i, li, c] = I[i, c]
            spec_h[i, li] = h[i]


def light_terms(light, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points p (N, 3): unit L towards the light (N, 3), distance (N,) (inf for directional), and the seed's
    I_L (N, 3) with attenuation and spot falloff (0 where undefined, e.g. a light exactly at the point)."""
    p = np.ascontiguousarray(p, np.float64)
    n = len(p)
    out = _light_buffers(n)
    zeros = np.zeros((n, 3))
    _light_kernel(*_light_code(light), p, zeros, zeros, zeros, np.zeros(n, np.bool_), 1.0, 0.0, *out)
    return out[0], out[1], out[2]


def _light_buffers(n):
    return (np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n), np.empty(n), np.empty((n, 3)),
            np.empty(n), np.empty(n, np.bool_))


@dataclass(frozen=True)
class SampleTerms:
    """The Phong basis of each camera sample (N samples, n_l lights).

    reflect (N,) bool: the material reflects towards the camera here; emit (N,) bool: the front of a surface;
    diffuse (N, 3) = sum_i (N.L_i) I_i v_i; spec_h (N, n_l) = 1 - V.R_i (inf where light i does not contribute);
    spec_w (N, n_l, 3) = I_i v_i where light i contributes (N.L_i > 0), else 0."""
    pixel: np.ndarray
    material: np.ndarray
    hit: np.ndarray
    reflect: np.ndarray
    emit: np.ndarray
    diffuse: np.ndarray
    spec_h: np.ndarray
    spec_w: np.ndarray

    def specular(self, shininess: np.ndarray | float) -> np.ndarray:
        """sum_i (V.R_i)^n I_i v_i, shape (N, 3); shininess scalar or per sample (N,)."""
        n = np.asarray(shininess, dtype=np.float64)
        if n.ndim == 1:
            n = n[:, None]
        pw = specular_power(self.spec_h, n)
        return np.einsum("nl,nlc->nc", pw, self.spec_w)


def _orient(scene: Scene, g: GBuffer):
    """Shading normal N (flipped towards the viewer for two-sided materials), reflect and emit masks."""
    twosided = np.array([m.twosided for m in scene.materials] + [False])
    cos_v = np.einsum("ij,ij->i", g.n_sh, g.view)
    ts = twosided[g.material] & g.hit
    back = ts & (cos_v < 0)
    N = np.where(back[:, None], -g.n_sh, g.n_sh)
    reflect = g.hit & ((cos_v > 0) | back)
    emit = g.hit & (cos_v > 0)
    return N, reflect, emit


def sample_terms(caster: RayCaster, g: GBuffer, shadows: bool = True) -> SampleTerms:
    """The per-light Phong basis at each sample of G-buffer g (shadow rays cast to every light)."""
    from .raycast import OFFSET_RELATIVE

    scene = caster.scene
    n = len(g)
    N, reflect, emit = _orient(scene, g)
    nl = len(scene.lights)
    diffuse = np.zeros((n, 3))
    spec_h = np.full((n, nl), np.inf)
    spec_w = np.zeros((n, nl, 3))
    buf = _light_buffers(n)
    p = np.ascontiguousarray(g.p)
    V = np.ascontiguousarray(g.view)
    for li, light in enumerate(scene.lights):
        _light_kernel(*_light_code(light), p, N, V, g.n_geo, reflect, caster.extent, OFFSET_RELATIVE, *buf)
        L, dist, I, ndl, h, origin, tmax, lit = buf
        occ = caster.occluded(origin, L, tmax, mask=lit) if shadows else np.zeros(n, np.bool_)
        _accumulate_light(li, ndl, I, h, lit, occ, diffuse, spec_h, spec_w)
    return SampleTerms(pixel=g.pixel, material=g.material, hit=g.hit, reflect=reflect, emit=emit, diffuse=diffuse,
                       spec_h=spec_h, spec_w=spec_w)


@nb.njit(parallel=True, cache=True)
def _shade_kernel(material, hit, reflect, emit, diffuse, spec_h, spec_w, k_e, k_a, k_d, k_s, k_n, ambient,
                  background, out):
    for ii in nb.prange(material.shape[0]):
        i = np.int64(ii)
        if not hit[i]:
            for c in range(3):
                out[i, c] = background[c]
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
    """The seed's radiance at each sample, shape (N, 3); misses show the constant emitter's radiance."""
    k = _param_table(scene, params)
    out = np.empty((len(terms.material), 3))
    _shade_kernel(terms.material, terms.hit, terms.reflect, terms.emit, terms.diffuse, terms.spec_h, terms.spec_w,
                  k["k_e"], k["k_a"], k["k_d"], k["k_s"], k["n"], np.asarray(scene.ambient, float),
                  np.asarray(scene.ambient, float) / math.pi, out)
    return out


def _pack_lights(lights):
    codes = [_light_code(light) for light in lights]
    nl = len(codes)
    kind = np.array([c[0] for c in codes], np.int64)
    vec = lambda j: np.array([c[j] for c in codes], np.float64).reshape(nl, 3)  # noqa: E731
    sca = lambda j: np.array([c[j] for c in codes], np.float64)  # noqa: E731
    return (kind, vec(1), vec(2), vec(3), vec(4), sca(5), sca(6), np.array([c[7] for c in codes], np.int64), sca(8))


@nb.njit(parallel=True, cache=True)
def _lit_tile(o, d, tnear, tfar, prim, v0, e1, e2, ng, F, VN, has_vn, tri_mat, q_kind, q_from, q_mat, q_flip,
              twosided, k_e, k_a, k_d, k_s, k_n, ambient, background, l_kind, l_pos, l_dir, l_int, l_att, l_cut,
              l_beam, l_model, l_sd, extent, offset_rel, shadows, base, contrib, s_orig, s_dir, s_tmax, s_mask):
    """The lit render of one tile, fused: nearest hit, orientation, and per light the unshadowed Phong term
    (K_D (N.L) + K_S (V.R)^n) I_L and its shadow ray; `base` gets K_E and K_A I_AL (or the background)."""
    nl = l_kind.shape[0]
    for ii in nb.prange(d.shape[0]):
        i = np.int64(ii)
        ox, oy, oz = o[0, 0], o[0, 1], o[0, 2]
        dx, dy, dz = d[i, 0], d[i, 1], d[i, 2]
        for li in range(nl):
            s_mask[i * nl + li] = False
            for c in range(3):
                contrib[i, li, c] = 0.0
        best, tri, qhit = _nearest(ox, oy, oz, dx, dy, dz, tnear[i], tfar[i], prim[i], v0, ng, q_kind, q_from)
        if best == np.inf:
            for c in range(3):
                base[i, c] = background[c]
            continue
        px, py, pz = ox + best * dx, oy + best * dy, oz + best * dz
        gx, gy, gz, nx, ny, nz, _, _ = _normals(tri, qhit, px, py, pz, v0, e1, e2, ng, F, VN, has_vn, q_kind,
                                                q_from, q_flip)
        m = tri_mat[tri] if qhit < 0 else q_mat[qhit]
        cos_v = -(nx * dx + ny * dy + nz * dz)
        emit = cos_v > 0.0
        reflect = emit
        if twosided[m] and cos_v < 0.0:
            nx, ny, nz = -nx, -ny, -nz
            reflect = True
        for c in range(3):
            base[i, c] = (k_e[m, c] if emit else 0.0) + (k_a[m, c] * ambient[c] if reflect else 0.0)
        if not reflect:
            continue
        n = k_n[m]
        has_spec = k_s[m, 0] != 0.0 or k_s[m, 1] != 0.0 or k_s[m, 2] != 0.0
        for li in range(nl):
            (lx, ly, lz, dd, ir, ig, ib, ndl, h, sx, sy, sz, tmax, lit) = _light_sample(
                l_kind[li], l_pos[li], l_dir[li], l_int[li], l_att[li], l_cut[li], l_beam[li], l_model[li],
                l_sd[li], px, py, pz, nx, ny, nz, -dx, -dy, -dz, gx, gy, gz, extent, offset_rel)
            if not lit:
                continue
            spec = _pow1m(h, n) if has_spec else 0.0
            cr = (k_d[m, 0] * ndl + k_s[m, 0] * spec) * ir
            cg = (k_d[m, 1] * ndl + k_s[m, 1] * spec) * ig
            cb = (k_d[m, 2] * ndl + k_s[m, 2] * spec) * ib
            if shadows:
                contrib[i, li, 0], contrib[i, li, 1], contrib[i, li, 2] = cr, cg, cb
                j = i * nl + li
                s_orig[j, 0], s_orig[j, 1], s_orig[j, 2] = sx, sy, sz
                s_dir[j, 0], s_dir[j, 1], s_dir[j, 2] = lx, ly, lz
                s_tmax[j] = tmax
                s_mask[j] = True
            else:
                base[i, 0] += cr
                base[i, 1] += cg
                base[i, 2] += cb


@nb.njit(parallel=True, cache=True)
def _combine(base, contrib, occ, k2, out):
    """Pixel = mean over its k2 contiguous samples of base + sum of the unoccluded light terms."""
    nl = contrib.shape[1]
    for pp in nb.prange(out.shape[0]):
        p = np.int64(pp)
        for c in range(3):
            acc = 0.0
            for s in range(p * k2, (p + 1) * k2):
                v = base[s, c]
                for li in range(nl):
                    if not occ[s * nl + li]:
                        v += contrib[s, li, c]
                acc += v
            out[p, c] = acc / k2


class _LitBuffers:
    """Work arrays of the fused lit path, allocated once per render and reused by every tile."""

    def __init__(self, n: int, nl: int):
        self.base = np.empty((n, 3))
        self.contrib = np.empty((n, nl, 3))
        self.s_orig = np.empty((n * nl, 3))
        self.s_dir = np.empty((n * nl, 3))
        self.s_tmax = np.empty(n * nl)
        self.s_mask = np.empty(n * nl, np.bool_)

    def view(self, n: int, nl: int):
        return (self.base[:n], self.contrib[:n], self.s_orig[:n * nl], self.s_dir[:n * nl], self.s_tmax[:n * nl],
                self.s_mask[:n * nl])


def _render_lit_tile(caster: RayCaster, k: dict, supersample: int, rows: slice, shadows: bool, out: np.ndarray,
                     buffers: _LitBuffers):
    from .raycast import OFFSET_RELATIVE, tile_rays

    scene = caster.scene
    o, d, tn, tf = tile_rays(scene.camera, supersample, rows)
    prim = caster._triangles(o, d, tn, tf)
    n = len(d)
    lights = k["lights"]
    nl = len(lights[0])
    base, contrib, s_orig, s_dir, s_tmax, s_mask = buffers.view(n, nl)
    c = caster
    _lit_tile(o, d, tn, tf, prim, c._v0, c._e1, c._e2, c._ng, c._F, c._VN, c._has_vn, c._tri_mat, c._q_kind,
              c._q_from, c._q_mat, c._q_flip, k["twosided"], k["k_e"], k["k_a"], k["k_d"], k["k_s"], k["n"],
              k["ambient"], k["background"], *lights, c.extent, OFFSET_RELATIVE, shadows, base, contrib, s_orig,
              s_dir, s_tmax, s_mask)
    occ = caster.occluded(s_orig, s_dir, s_tmax, mask=s_mask) if shadows and nl else np.zeros(n * nl, np.bool_)
    _combine(base, contrib, occ, supersample * supersample, out)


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
    from .errors import InputError

    if mode not in RENDER_MODES:
        raise InputError(f"--mode: expected one of {', '.join(RENDER_MODES)}, got {mode!r}")
    if supersample < 1:
        raise InputError(f"--supersample: expected an integer >= 1, got {supersample}")
    caster = caster or RayCaster(scene)
    cam = scene.camera
    img = np.zeros((cam.height * cam.width, 3))
    colors = np.stack([m.color for m in scene.materials] + [np.zeros(3)])
    k = _param_table(scene, params)
    if mode == "lit":
        k["lights"] = _pack_lights(scene.lights)
        k["twosided"] = np.array([m.twosided for m in scene.materials] + [False])
        k["ambient"] = np.asarray(scene.ambient, float)
        k["background"] = k["ambient"] / math.pi
    tiles = list(_tiles(scene, supersample, tile_samples))
    if mode == "lit":
        most = max(t.stop - t.start for t in tiles) * cam.width * supersample ** 2
        buffers = _LitBuffers(most, len(scene.lights))
    for rows in tiles:
        if mode == "lit":
            _render_lit_tile(caster, k, supersample, rows, shadows, img[rows.start * cam.width:rows.stop * cam.width],
                             buffers)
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
    pixel is on m (no silhouette or material boundary inside the pixel)."""
    shape: tuple[int, int]
    supersample: int
    coverage: np.ndarray
    emission: np.ndarray
    diffuse: np.ndarray
    pure: np.ndarray
    ambient: np.ndarray
    _spec: tuple  # per material: (pixel (S,), h (S, n_l), w (S, n_l, 3)) of its reflecting samples

    def specular(self, m: int, shininess: float) -> np.ndarray:
        pix, h, w = self._spec[m]
        H, W = self.shape
        vals = np.einsum("sl,slc->sc", specular_power(h, shininess), w)
        out = np.zeros((H * W, 3))
        for c in range(3):
            out[:, c] = np.bincount(pix, weights=vals[:, c], minlength=H * W)
        return (out / self.supersample ** 2).reshape(H, W, 3)

    def radiance(self, params: list[PhongParams]) -> np.ndarray:
        """Re-shade from the basis: sum over materials of K_E E + K_A I_AL A + K_D D + K_S S(n), (H, W, 3)."""
        out = np.zeros(self.shape + (3,))
        for m, p in enumerate(params):
            out += (p.k_e * self.emission[m][..., None] + p.k_a * self.ambient * self.coverage[m][..., None]
                    + p.k_d * self.diffuse[m])
            if np.any(p.k_s > 0):
                out += p.k_s * self.specular(m, p.shininess)
        return out


def compute_basis(scene: Scene, supersample: int = 1, shadows: bool = True, caster: RayCaster | None = None,
                  tile_samples: int = DEFAULT_TILE_SAMPLES) -> Basis:
    """The per-pixel, per-material Phong basis of the whole image (tiled like `render`)."""
    caster = caster or RayCaster(scene)
    cam = scene.camera
    H, W, M = cam.height, cam.width, len(scene.materials)
    npx = H * W
    k2 = supersample ** 2
    cov = np.zeros((M, npx))
    emi = np.zeros((M, npx))
    cnt = np.zeros((M, npx))
    dif = np.zeros((M, npx, 3))
    spec = [[] for _ in range(M)]
    for rows in _tiles(scene, supersample, tile_samples):
        g = caster.primary(supersample, rows)
        t = sample_terms(caster, g, shadows)
        for m in range(M):
            on = t.material == m
            if not on.any():
                continue
            pix = t.pixel[on]
            cnt[m] += np.bincount(pix, minlength=npx)
            cov[m] += np.bincount(pix, weights=t.reflect[on].astype(float), minlength=npx)
            emi[m] += np.bincount(pix, weights=t.emit[on].astype(float), minlength=npx)
            for c in range(3):
                dif[m, :, c] += np.bincount(pix, weights=t.diffuse[on, c], minlength=npx)
            r = on & t.reflect
            spec[m].append((t.pixel[r], t.spec_h[r], t.spec_w[r]))
    nl = len(scene.lights)
    packed = []
    for m in range(M):
        if spec[m]:
            packed.append(tuple(np.concatenate([s[i] for s in spec[m]]) for i in range(3)))
        else:
            packed.append((np.zeros(0, np.int64), np.zeros((0, nl)), np.zeros((0, nl, 3))))
    return Basis(shape=(H, W), supersample=supersample, coverage=(cov / k2).reshape(M, H, W),
                 emission=(emi / k2).reshape(M, H, W), diffuse=(dif / k2).reshape(M, H, W, 3),
                 pure=(cnt == k2).reshape(M, H, W), ambient=scene.ambient, _spec=tuple(packed))
