"""The seed's lights as numba kernels: attenuation, the spot falloffs, N.L, (V.R)^n, shadow rays.

(V.R)^n is evaluated as exp(n log1p(-h)) with h = 1 - V.R = |V - R|^2 / 2 computed from the vectors (`pow1m`), so it
stays exact for n up to 1e6 and beyond near the mirror direction; (V.R)^n = 0 where V.R <= 0, and a light
contributes only where N.L > 0. Shadow-ray origins are offset along the geometric normal by OFFSET_RELATIVE x
max(|p|_inf, scene size), never more than half the distance to the light."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..scene.model import DirectionalLight, SpotLight
from ..threads import over_range

POINT, SPOT, DIRECTIONAL = 0, 1, 2


FALLOFF_MITSUBA, FALLOFF_SEED = 0, 1


@nb.njit(cache=True, inline="always")
def pow1m(h, n):
    """(1 - h)^n for h = 1 - cos, as exp(n log1p(-h)); 0 where cos <= 0 (h >= 1)."""
    if h >= 1.0:
        return 0.0
    return math.exp(n * math.log1p(-h))


@nb.njit(cache=True, inline="always")
def falloff(model, cutoff, beam, sd, cos_t, omc):
    """Spot falloff at angle theta from the axis, from cos(theta) and 1 - cos(theta) (computed stably)."""
    theta = 2.0 * math.asin(math.sqrt(min(max(0.5 * omc, 0.0), 1.0)))
    if model == FALLOFF_MITSUBA:
        # Mitsuba (src/emitters/spot.cpp): 1 inside the beam, linear in the angle down to 0 at the cutoff
        if not cos_t > math.cos(cutoff):
            return 0.0
        if cos_t >= math.cos(beam) or cutoff <= beam:
            return 1.0
        return (cutoff - theta) / (cutoff - beam)
    if theta > cutoff or cos_t <= 0.0:
        return 0.0
    return pow1m(omc, sd)


@nb.vectorize(["float64(float64, float64)"], cache=True)
def specular_power(h, n):
    """(V.R)^n from h = 1 - V.R (NumPy ufunc), stable for h -> 0 and n up to 1e6+; 0 where V.R <= 0."""
    return pow1m(h, n)


NO_TABLE = np.zeros((0, 3))


def light_table(light) -> tuple[np.ndarray, np.ndarray]:
    """(directions (K, 3), irradiance (K, 3)) a sample takes one of (DirectionalLight.samples), or (0, 3) twice."""
    samples = light.samples if isinstance(light, DirectionalLight) else None  # only directional lights carry one
    if samples is None:
        return NO_TABLE, NO_TABLE
    return np.ascontiguousarray(samples[0], float), np.ascontiguousarray(samples[1], float)


@nb.njit(cache=True, inline="always")
def table_index(pixel, sub, li, k):
    """The entry of light li's table of k that sample `sub` (0-based, within its pixel) of image pixel `pixel`
    takes: a run of consecutive entries from a start hashed from (pixel, light), so that a pixel's k x k samples
    take distinct, spread entries (the table is in van der Corput order) and the pixels' starts are uniform."""
    h = (np.int64(pixel) * np.int64(2654435761) + np.int64(li) * np.int64(2246822519) + np.int64(374761393))
    h = (h ^ (h >> np.int64(15))) & np.int64(0xFFFFFFFF)
    return (h + np.int64(sub)) % np.int64(k)


def light_code(light):
    """(kind, position, direction, intensity, attenuation, cutoff, beam, falloff model, sd) for the kernels."""
    if isinstance(light, DirectionalLight):
        return (DIRECTIONAL, np.zeros(3), np.asarray(light.direction, float), np.asarray(light.irradiance, float),
                np.zeros(3), 0.0, 0.0, 0, 0.0)
    att = np.asarray(light.attenuation, float)
    if isinstance(light, SpotLight):
        model = FALLOFF_MITSUBA if light.falloff == "mitsuba" else FALLOFF_SEED
        return (SPOT, np.asarray(light.position, float), np.asarray(light.direction, float),
                np.asarray(light.intensity, float), att, float(light.cutoff), float(light.beam_width), model,
                float(light.sd))
    return (POINT, np.asarray(light.position, float), np.zeros(3), np.asarray(light.intensity, float), att,
            0.0, 0.0, 0, 0.0)


@nb.njit(cache=True, inline="always")
def light_sample(kind, pos, dirn, inten, att, cutoff, beam, model, sd, px, py, pz, Nx, Ny, Nz, Vx, Vy, Vz,
                  gx, gy, gz, extent, offset_rel):
    """One light at one point: unit L towards the light, distance, the seed's I_L (attenuation, falloff), N.L,
    h = 1 - V.R, the shadow ray (origin offset along the geometric normal towards the light, tmax short of the
    light) and whether the light contributes (N.L > 0 and I_L > 0)."""
    if kind == DIRECTIONAL:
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
        if kind == SPOT and scale > 0.0:
            cos_t = -(lx * dirn[0] + ly * dirn[1] + lz * dirn[2])
            wx, wy, wz = dirn[0] + lx, dirn[1] + ly, dirn[2] + lz  # |D + L|^2 = 2 (1 - cos theta)
            scale *= falloff(model, cutoff, beam, sd, cos_t, 0.5 * (wx * wx + wy * wy + wz * wz))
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
def half_terms(lx, ly, lz, Vx, Vy, Vz, Nx, Ny, Nz):
    """(1 - N.H, V.H) with H = (L + V) / |L + V|: 1 - N.H = |H - N|^2 / 2 from the vectors (no cancellation near the
    half-vector peak, as h = 1 - V.R) and V.H = L.H = |L + V| / 2 = cos(theta_d); (1, 0) where L = -V."""
    sx, sy, sz = lx + Vx, ly + Vy, lz + Vz
    s = math.sqrt(sx * sx + sy * sy + sz * sz)
    if not s > 0.0:
        return 1.0, 0.0
    inv = 1.0 / s
    dx, dy, dz = sx * inv - Nx, sy * inv - Ny, sz * inv - Nz
    return 0.5 * (dx * dx + dy * dy + dz * dz), 0.5 * s


@nb.njit(nogil=True, cache=True)
def _light_rows(kind, pos, dirn, inten, att, cutoff, beam, model, sd, t_dir, t_irr, li, pixel, sub, p, N, V, ng,
                active, extent, offset_rel, L, dist, I, ndl, h, origin, tmax, lit, half, hb, vh, lo, hi):
    nt = t_dir.shape[0]
    for ii in range(lo, hi):
        i = np.int64(ii)
        d, it = dirn, inten
        if nt > 0:  # an environment region: this sample's own direction from its table
            e = table_index(pixel[i], sub[i], li, nt)
            d, it = t_dir[e], t_irr[e]
        (L[i, 0], L[i, 1], L[i, 2], dist[i], I[i, 0], I[i, 1], I[i, 2], ndl[i], h[i], origin[i, 0], origin[i, 1],
         origin[i, 2], tmax[i], lit[i]) = light_sample(
            kind, pos, d, it, att, cutoff, beam, model, sd, p[i, 0], p[i, 1], p[i, 2], N[i, 0], N[i, 1],
            N[i, 2], V[i, 0], V[i, 1], V[i, 2], ng[i, 0], ng[i, 1], ng[i, 2], extent, offset_rel)
        if not active[i]:
            lit[i] = False
            ndl[i] = 0.0
            h[i] = np.inf
        if half:  # the model family's lobes (phongval.fitting.family): N.H for Blinn-Phong, V.H for Schlick's Fresnel
            if lit[i]:
                hb[i], vh[i] = half_terms(L[i, 0], L[i, 1], L[i, 2], V[i, 0], V[i, 1], V[i, 2], N[i, 0], N[i, 1],
                                           N[i, 2])
            else:
                hb[i], vh[i] = np.inf, 0.0


def light_kernel(light, li, pixel, sub, p, N, V, ng, active, extent, offset_rel, *out):
    """Light `light` (index li in the scene's lights) at every sample p (N, 3) of image pixels `pixel` (N,), `sub`
    (N,) the sample's index within its pixel, into the buffers `out` (light_buffers), both cores."""
    over_range(_light_rows, p.shape[0], *light_code(light), *light_table(light), np.int64(li), pixel, sub, p, N, V,
               ng, active, extent, offset_rel, *out)


@nb.njit(cache=True)
def accumulate_light(li, ndl, I, h, lit, occ, diffuse, spec_h, spec_w, half, hb, vh, spec_hb, spec_vh):
    for ii in range(ndl.shape[0]):
        i = np.int64(ii)
        if lit[i] and not occ[i]:
            for c in range(3):
                diffuse[i, c] += ndl[i] * I[i, c]
                spec_w[i, li, c] = I[i, c]
            spec_h[i, li] = h[i]
            if half:
                spec_hb[i, li] = hb[i]
                spec_vh[i, li] = vh[i]


def light_buffers(n, half: bool = False):
    """The light kernel's outputs for n samples; the half-vector pair (1 - N.H, V.H) in float32, or empty arrays
    when not wanted."""
    m = n if half else 0
    return (np.empty((n, 3)), np.empty(n), np.empty((n, 3)), np.empty(n), np.empty(n), np.empty((n, 3)),
            np.empty(n), np.empty(n, np.bool_), half, np.empty(m, np.float32), np.empty(m, np.float32))


def pack_lights(lights):
    """The lights as arrays for the fused kernel: light_code's fields, then the tables (light_table) padded to the
    longest, (nl, K, 3) each, and their lengths (nl,)."""
    codes = [light_code(light) for light in lights]
    nl = len(codes)
    kind = np.array([c[0] for c in codes], np.int64)
    vec = lambda j: np.array([c[j] for c in codes], np.float64).reshape(nl, 3)  # noqa: E731
    sca = lambda j: np.array([c[j] for c in codes], np.float64)  # noqa: E731
    tables = [light_table(light) for light in lights]
    kmax = max([len(t[0]) for t in tables], default=0)
    t_dir, t_irr = np.zeros((nl, kmax, 3)), np.zeros((nl, kmax, 3))
    t_len = np.zeros(nl, np.int64)
    for i, (d, e) in enumerate(tables):
        t_dir[i, :len(d)], t_irr[i, :len(e)], t_len[i] = d, e, len(d)
    return (kind, vec(1), vec(2), vec(3), vec(4), sca(5), sca(6), np.array([c[7] for c in codes], np.int64), sca(8),
            t_dir, t_irr, t_len)
