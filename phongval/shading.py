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

import numpy as np

from .raycast import GBuffer, RayCaster, ray_offset
from .scene import DirectionalLight, PhongParams, PointLight, Scene, SpotLight

__all__ = ["light_terms", "spot_falloff", "specular_power", "SampleTerms", "sample_terms", "shade_samples",
           "render", "Basis", "compute_basis", "RENDER_MODES", "DEFAULT_TILE_SAMPLES"]

RENDER_MODES = ("lit", "unlit", "wireframe")
DEFAULT_TILE_SAMPLES = 1 << 18  # camera samples per tile: bounds memory at any resolution and supersampling
WIREFRAME_WIDTH = 1.0  # line width in pixels


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def specular_power(h: np.ndarray, n: float) -> np.ndarray:
    """(V.R)^n from h = 1 - V.R, stable for h -> 0 and n up to 1e6+; 0 where V.R <= 0 (h >= 1)."""
    h = np.asarray(h, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.exp(n * np.log1p(-np.minimum(h, 1.0)))
    return np.where(h < 1.0, out, 0.0)


def spot_falloff(light: SpotLight, cos_theta: np.ndarray, one_minus_cos: np.ndarray) -> np.ndarray:
    """The spot falloff at angle theta from the axis, given cos(theta) and 1 - cos(theta) (computed stably)."""
    sin_half = np.sqrt(np.clip(one_minus_cos / 2, 0, 1))
    theta = 2 * np.arcsin(sin_half)
    inside = theta <= light.cutoff
    if light.falloff == "mitsuba":
        # Mitsuba (src/emitters/spot.cpp): 1 inside the beam, linear in the angle down to 0 at the cutoff
        width = light.cutoff - light.beam_width
        ramp = (light.cutoff - theta) / width if width > 0 else np.ones_like(theta)
        f = np.where(cos_theta >= math.cos(light.beam_width), 1.0, ramp)
        return np.where(cos_theta > math.cos(light.cutoff), f, 0.0)
    f = np.where(cos_theta > 0, np.exp(light.sd * np.log1p(-np.minimum(one_minus_cos, 1.0))), 0.0)
    return np.where(inside, f, 0.0)


def light_terms(light, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points p (N, 3): unit L towards the light (N, 3), distance (N,) (inf for directional), and the seed's
    I_L (N, 3) with attenuation and spot falloff (0 where undefined, e.g. a light exactly at the point)."""
    if isinstance(light, DirectionalLight):
        L = np.broadcast_to(-light.direction, p.shape)
        return L, np.full(len(p), np.inf), np.broadcast_to(light.irradiance, p.shape)
    vec = light.position - p
    dist = np.sqrt(_dot(vec, vec))
    with np.errstate(invalid="ignore", divide="ignore"):
        L = vec / dist[:, None]
        c, l, q = light.attenuation
        att = c + dist * (l + q * dist)
        scale = np.where((dist > 0) & (att > 0), 1.0 / att, 0.0)
    L = np.where(dist[:, None] > 0, L, 0.0)
    if isinstance(light, SpotLight):
        D = light.direction
        cos_t = -(L @ D)
        w = D + L  # D - (-L): |D + L|^2 = 2 (1 - cos theta)
        omc = 0.5 * _dot(w, w)
        scale = scale * spot_falloff(light, cos_t, omc)
    return L, dist, scale[:, None] * light.intensity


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


def sample_terms(caster: RayCaster, g: GBuffer, shadows: bool = True) -> SampleTerms:
    """The per-light Phong basis at each sample of G-buffer g (shadow rays cast to every light)."""
    scene = caster.scene
    n = len(g)
    twosided = np.array([m.twosided for m in scene.materials] + [False])
    mat = g.material
    cos_v = _dot(g.n_sh, g.view)
    ts = twosided[mat] & g.hit
    N = np.where((ts & (cos_v < 0))[:, None], -g.n_sh, g.n_sh)
    reflect = g.hit & ((cos_v > 0) | (ts & (cos_v < 0)))
    emit = g.hit & (cos_v > 0)
    nl = len(scene.lights)
    diffuse = np.zeros((n, 3))
    spec_h = np.full((n, nl), np.inf)
    spec_w = np.zeros((n, nl, 3))
    idx = np.nonzero(reflect)[0]
    if len(idx) and nl:
        p, Ni, V, ng = g.p[idx], N[idx], g.view[idx], g.n_geo[idx]
        off = ray_offset(p, caster.extent)
        for li, light in enumerate(scene.lights):
            L, dist, I = light_terms(light, p)
            ndl = _dot(Ni, L)
            lit = (ndl > 0) & np.any(I > 0, axis=1)
            if shadows and lit.any():
                s = np.nonzero(lit)[0]
                side = np.sign(_dot(ng[s], L[s]))
                side = np.where(side == 0, 1.0, side)
                eps = np.minimum(off[s], 0.5 * dist[s])
                origin = p[s] + ng[s] * (side * eps)[:, None]
                tmax = np.where(np.isfinite(dist[s]), dist[s] - 2 * eps, np.inf)
                blocked = caster.occluded(origin, np.ascontiguousarray(L[s]), tmax)
                lit[s[blocked]] = False
            s = np.nonzero(lit)[0]
            if len(s) == 0:
                continue
            Ls, Ns, Vs, Is = L[s], Ni[s], V[s], I[s]
            diffuse[idx[s]] += ndl[s][:, None] * Is
            R = 2 * ndl[s][:, None] * Ns - Ls
            w = Vs - R
            spec_h[idx[s], li] = 0.5 * _dot(w, w)
            spec_w[idx[s], li] = Is
    return SampleTerms(pixel=g.pixel, material=mat, hit=g.hit, reflect=reflect, emit=emit, diffuse=diffuse,
                       spec_h=spec_h, spec_w=spec_w)


def _param_table(scene: Scene, params: dict[str, PhongParams] | None):
    mats = [params.get(m.name, m.phong) if params else m.phong for m in scene.materials]
    mats.append(PhongParams())  # index -1: misses
    k = {name: np.stack([getattr(p, name) for p in mats]) for name in ("k_e", "k_a", "k_d", "k_s")}
    k["n"] = np.array([p.shininess for p in mats])
    return k


def shade_samples(scene: Scene, terms: SampleTerms, params: dict[str, PhongParams] | None = None) -> np.ndarray:
    """The seed's radiance at each sample, shape (N, 3); misses show the constant emitter's radiance."""
    k = _param_table(scene, params)
    m = terms.material
    out = (k["k_e"][m] * terms.emit[:, None]
           + k["k_a"][m] * scene.ambient * terms.reflect[:, None]
           + k["k_d"][m] * terms.diffuse
           + k["k_s"][m] * terms.specular(k["n"][m]))
    out[~terms.hit] = scene.ambient / math.pi
    return out


def _tiles(scene: Scene, supersample: int, tile_samples: int):
    cam = scene.camera
    rows_per_tile = max(1, tile_samples // max(1, cam.width * supersample * supersample))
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
    for rows in _tiles(scene, supersample, tile_samples):
        g = caster.primary(supersample, rows)
        if mode == "lit":
            vals = shade_samples(scene, sample_terms(caster, g, shadows), params)
        elif mode == "unlit":
            vals = colors[g.material] + k["k_e"][g.material]
            vals[~g.hit] = 0.0
        else:
            line = g.edge < 0.5 * WIREFRAME_WIDTH * caster.footprint(g)
            vals = np.where((g.hit & line)[:, None], np.maximum(colors[g.material], 0.25), 0.0)
        for c in range(3):
            img[:, c] += np.bincount(g.pixel, weights=vals[:, c], minlength=len(img))
        if progress:
            progress(rows.stop, cam.height)
    return (img / supersample ** 2).reshape(cam.height, cam.width, 3)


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
