"""The seed's Phong model on the caster's samples: per-sample basis terms and their shading.

    I = I_E + K_A I_AL + sum_i [ K_D (N.L_i) I_i + K_S (V.R_i)^n I_i ]

`sample_terms` computes, per camera sample and light, N.L I v (v the shadow ray's visibility) and what (V.R)^n I v
needs (h = 1 - V.R); `shade_samples` applies per-material parameters. A one-sided material reflects only where the
shading normal faces the viewer, as in Mitsuba; a two-sided one uses the normal flipped towards the viewer
(`orient`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from ..scene.envmap import miss_radiance
from ..scene.model import PhongParams, Scene
from .lights import accumulate_light, light_buffers, light_kernel, pow1m, specular_power
from .raycast import OFFSET_RELATIVE, GBuffer, RayCaster

RENDER_MODES = ("lit", "unlit", "wireframe")


DEFAULT_TILE_SAMPLES = 1 << 16  # camera samples x lights per tile: bounds memory, keeps a tile in cache


WIREFRAME_WIDTH = 1.0  # line width in pixels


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
    buf = light_buffers(len(g))
    pixel, sub = np.ascontiguousarray(g.pixel, np.int64), sub_index(g.pixel)
    for li, light in enumerate(caster.scene.lights):
        light_kernel(light, li, pixel, sub, p, N, V, g.n_geo, reflect, caster.extent, OFFSET_RELATIVE, *buf)
        yield LightSample(*buf)


def sub_index(pixel: np.ndarray) -> np.ndarray:
    """(N,) int64: each sample's index within the run of samples of its pixel (a G-buffer keeps a pixel's k x k
    samples contiguous, in the order the fused lit kernel walks them): what picks its direction from an
    environment region's table (lights.table_index)."""
    pixel = np.asarray(pixel)
    n = len(pixel)
    if n == 0:
        return np.zeros(0, np.int64)
    starts = np.flatnonzero(np.r_[True, pixel[1:] != pixel[:-1]])
    return np.arange(n, dtype=np.int64) - np.repeat(starts, np.diff(np.r_[starts, n]))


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
    buf = light_buffers(n, half)
    p = np.ascontiguousarray(g.p)
    V = np.ascontiguousarray(g.view)
    pixel, sub = np.ascontiguousarray(g.pixel, np.int64), sub_index(g.pixel)
    for li, light in enumerate(scene.lights):
        light_kernel(light, li, pixel, sub, p, N, V, g.n_geo, reflect, caster.extent, OFFSET_RELATIVE, *buf)
        L, dist, I, ndl, h, origin, tmax, lit, _, hb, vh = buf
        occ = caster.occluded(origin, L, tmax, mask=lit) if shadows else np.zeros(n, np.bool_)
        accumulate_light(li, ndl, I, h, lit, occ, diffuse, spec_h, spec_w, half, hb, vh, spec_hb, spec_vh)
    background = np.where(g.hit[:, None], 0.0, miss_radiance(scene.ambient, scene.environment, -g.view))
    return SampleTerms(pixel=g.pixel, material=g.material, hit=g.hit, reflect=reflect, emit=emit, diffuse=diffuse,
                       spec_h=spec_h, spec_w=spec_w, background=background, spec_hb=spec_hb if half else None,
                       spec_vh=spec_vh if half else None)


@nb.njit(parallel=True, cache=True)
def shade_kernel(material, hit, reflect, emit, diffuse, spec_h, spec_w, k_e, k_a, k_d, k_s, k_n, ambient,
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
                        s += pow1m(spec_h[i, li], n) * spec_w[i, li, c]
                v += k_s[m, c] * s
            out[i, c] = v


def param_table(scene: Scene, params: dict[str, PhongParams] | None):
    mats = [params.get(m.name, m.phong) if params else m.phong for m in scene.materials]
    mats.append(PhongParams())  # index -1: misses
    k = {name: np.stack([getattr(p, name) for p in mats]) for name in ("k_e", "k_a", "k_d", "k_s")}
    k["n"] = np.array([p.shininess for p in mats])
    return k


def shade_samples(scene: Scene, terms: SampleTerms, params: dict[str, PhongParams] | None = None) -> np.ndarray:
    """The seed's radiance at each sample, shape (N, 3); misses show terms.background."""
    k = param_table(scene, params)
    out = np.empty((len(terms.material), 3))
    bg = terms.background if terms.background is not None else np.tile(np.asarray(scene.ambient, float) / math.pi,
                                                                        (len(out), 1))
    shade_kernel(terms.material, terms.hit, terms.reflect, terms.emit, terms.diffuse, terms.spec_h, terms.spec_w,
                  k["k_e"], k["k_a"], k["k_d"], k["k_s"], k["n"], np.asarray(scene.ambient, float), bg, out)
    return out
