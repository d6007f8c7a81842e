"""Adaptive supersampling of the Phong basis: refine only the pixels whose integrand varies inside the pixel.

Every pixel starts with one sample at its centre. A pixel is refined when one of three tests says the centre is not
its box average to within `tolerance` x the reference's sigma there:

- discontinuity: a neighbour's centre (8-neighbourhood) sees another shape, or another set of lights (a shadow or
  terminator edge, a silhouette, a material boundary);
- curvature: for a smooth integrand the box average is L + (L_xx + L_yy) / 24 in pixel units, so the centre is
  off by |discrete Laplacian| / 24;
- a lobe narrower than the pixel: with h = 1 - V.R at the centre and its gradient from the neighbours, the lowest h
  inside the pixel is h_min ~ h - (|h_x| + |h_y|) / 2; the highlight it could hold, K_S I (1 - h_min)^n, minus the
  centre's value is the error a sub-pixel highlight missed by the centre would leave.

A refined pixel takes k x k stratified samples, k = 3, 9, 27, ... (the levels' strata nest, but each level casts all
of its k^2 samples: reusing the previous level's would save 1/9 of the rays). It stops when |mean_k - mean_(k/3)| <= tolerance x sigma and, where the lobe test fired,
when k is large enough that the lobe varies at most e-fold within a stratum (n (|h_x| + |h_y|) / k <= 1), or at
`max_supersample`. The result is an ordinary Basis whose pixels have different sample counts.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..scene.model import PhongParams, Scene
from .basis import Basis, BasisAccumulator
from .camera import camera_rays, pixel_samples_of
from .lights import specular_power
from .raycast import RayCaster
from .shading import DEFAULT_TILE_SAMPLES, sample_terms, shade_samples

__all__ = ["AdaptiveStats", "adaptive_basis", "LEVELS"]

LEVELS = (1, 3, 9, 27, 81)
SAFETY = 0.5


@dataclass(frozen=True)
class AdaptiveStats:
    """What the refinement did: pixels per final level, camera and shadow rays cast, pixels left unresolved at
    the cap (their estimated error still above tolerance x sigma)."""
    pixels_per_level: dict
    camera_rays: int
    shadow_rays: int
    unresolved: int
    flagged: dict

    def to_dict(self) -> dict:
        return {"pixels_per_level": {str(k): v for k, v in self.pixels_per_level.items()},
                "camera_rays": self.camera_rays, "shadow_rays": self.shadow_rays, "unresolved": self.unresolved,
                "flagged": self.flagged}


def _shadow_rays(t) -> int:
    """Shadow rays traced for these samples: one per light that faces the point (an upper bound when shadows are
    off)."""
    return int(np.isfinite(t.spec_h).sum())


def _cast(caster: RayCaster, pixels: np.ndarray, k: int, shadows: bool):
    """The k x k samples of `pixels`: their G-buffer and Phong terms."""
    fpix, fx, fy = pixel_samples_of(caster.scene.camera, pixels, k)
    o, d, tn, tf = camera_rays(caster.scene.camera, fx, fy)
    g = caster.intersect(o, d, tn, tf, pixel=fpix)
    return g, sample_terms(caster, g, shadows)


def _neighbours(a: np.ndarray):
    """The 8 neighbours of every pixel of a (H, W, ...) array, edges replicated."""
    pad = [(1, 1), (1, 1)] + [(0, 0)] * (a.ndim - 2)
    p = np.pad(a, pad, mode="edge")
    H, W = a.shape[:2]
    return [p[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx]


def _discontinuities(img: np.ndarray, shape_id: np.ndarray, lit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(disc (H, W) bool, contrast (H, W, 3)): pixels whose neighbour sees another shape or other lights, and the
    largest contrast across such an edge. That contrast bounds the error an edge the samples have not seen leaves:
    it lies within half a stratum of the pixel's border, an error of at most contrast / (2k) at level k."""
    disc = np.zeros(shape_id.shape, bool)
    contrast = np.zeros(img.shape)
    for nb_s, nb_l, nb_v in zip(_neighbours(shape_id), _neighbours(lit), _neighbours(img)):
        differs = (nb_s != shape_id) | np.any(nb_l != lit, axis=-1)
        disc |= differs
        contrast = np.maximum(contrast, np.where(differs[..., None], np.abs(nb_v - img), 0.0))
    return disc, contrast


def _sub_pixel_lobes(g1, t1, plist: list[PhongParams], sig: np.ndarray, H: int, W: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(lobe (P,) bool, need_k (P,)): pixels whose highlight is narrower than the pixel, from the h gradient to the
    4-neighbours (same state only; the others are flagged as discontinuities), and the k such a lobe needs."""
    nl = t1.spec_h.shape[1]
    n_of = np.array([p.shininess for p in plist])[g1.material]  # (npx,); material -1 (a miss) is plist[-1]
    ks = np.stack([p.k_s for p in plist])[g1.material]  # (npx, 3)
    h = np.where(np.isfinite(t1.spec_h), t1.spec_h, np.nan).reshape(H, W, nl)
    nbs = _neighbours(h)
    hx = 0.5 * (nbs[4] - nbs[3])
    hy = 0.5 * (nbs[6] - nbs[1])
    spread = np.nan_to_num(0.5 * (np.abs(hx) + np.abs(hy)), nan=0.0).reshape(H * W, nl)
    hc = np.nan_to_num(h.reshape(H * W, nl), nan=np.inf)
    hmin = np.maximum(hc - spread, 0.0)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        gain = specular_power(hmin, n_of[:, None]) - specular_power(hc, n_of[:, None])  # (npx, nl)
        miss_err = np.einsum("pl,plc->pc", np.nan_to_num(gain), t1.spec_w) * ks
    lobe = np.any(miss_err > sig, axis=1)
    need_k = np.where(lobe, np.max(np.where(np.isfinite(hc), 2 * spread * n_of[:, None], 0.0), axis=1), 0.0)
    return lobe, need_k


def _level(caster: RayCaster, scene: Scene, pmap: dict, active: np.ndarray, k: int, shadows: bool, per: int):
    """Cast the k x k strata of the `active` pixels in chunks of `per`: (means (A, 3), edge_err (A, 3), chunks,
    camera rays, shadow rays). A pixel whose samples see different shapes or lights holds an edge: k x k strata
    place it to within one stratum row, an error up to (its contrast) / k."""
    nl = len(scene.lights)
    means = np.zeros((len(active), 3))
    edge_err = np.zeros((len(active), 3))
    chunks, rays_cam, rays_sh = [], 0, 0
    for s0 in range(0, len(active), per):
        pix = active[s0:s0 + per]
        g, t = _cast(caster, pix, k, shadows)
        rays_cam += len(g)
        rays_sh += _shadow_rays(t)
        L = shade_samples(scene, t, pmap).reshape(len(pix), k * k, 3)
        means[s0:s0 + len(pix)] = L.mean(axis=1)
        sid = g.shape.reshape(len(pix), k * k)
        lt = np.isfinite(t.spec_h).reshape(len(pix), k * k, nl)
        mixed = np.any(sid != sid[:, :1], axis=1) | np.any(lt != lt[:, :1], axis=(1, 2))
        edge_err[s0:s0 + len(pix)] = np.where(mixed[:, None], (L.max(axis=1) - L.min(axis=1)) / k, 0.0)
        chunks.append((s0, pix, t))
    return means, edge_err, chunks, rays_cam, rays_sh


def adaptive_basis(scene: Scene, sigma: np.ndarray, params: list[PhongParams] | None = None, tolerance: float = 1.0,
                   max_supersample: int = 27, shadows: bool = True, caster: RayCaster | None = None,
                   tile_samples: int = DEFAULT_TILE_SAMPLES) -> tuple[Basis, AdaptiveStats]:
    """The Phong basis with per-pixel sample counts: refine until the estimated aliasing error of the Phong image
    (with `params`, default the materials' own) is below tolerance x sigma (H, W) or (H, W, 3) at each pixel."""
    caster = caster or RayCaster(scene)
    H, W = scene.camera.height, scene.camera.width
    npx = H * W
    levels = [k for k in LEVELS if k <= max_supersample]
    if levels[-1] != max_supersample and max_supersample > 1:
        raise ValueError(f"max_supersample must be one of {LEVELS}, got {max_supersample}")
    sig = np.asarray(sigma, np.float64)
    if sig.ndim == 2:
        sig = np.repeat(sig[..., None], 3, axis=-1)
    # SAFETY: the error estimates below are estimates; refining at half the tolerance keeps the realised error
    # under it (measured in benchmarks/bench_adaptive.py)
    sig = np.maximum(np.nan_to_num(sig, nan=0.0), 1e-300).reshape(npx, 3) * tolerance * SAFETY
    pmap = {m.name: (params[i] if params is not None else m.phong) for i, m in enumerate(scene.materials)}
    plist = [pmap[m.name] for m in scene.materials] + [PhongParams()]

    # level 1: the pixel centres, and the tests that flag a pixel for refinement
    g1, t1 = _cast(caster, np.arange(npx), 1, shadows)
    rays_cam, rays_sh = npx, _shadow_rays(t1)
    L1 = shade_samples(scene, t1, pmap)  # (npx, 3)
    img = L1.reshape(H, W, 3)
    nl = len(scene.lights)
    disc, contrast = _discontinuities(img, g1.shape.reshape(H, W), np.isfinite(t1.spec_h).reshape(H, W, nl))
    contrast = contrast.reshape(npx, 3)
    lap = sum(_neighbours(img)[i] for i in (1, 3, 4, 6)) - 4 * img  # 4-neighbour discrete Laplacian
    curv = np.any(np.abs(lap).reshape(npx, 3) / 24.0 > sig, axis=1)
    lobe, need_k = _sub_pixel_lobes(g1, t1, plist, sig, H, W) if nl else (np.zeros(npx, bool), np.zeros(npx))
    flagged = disc.reshape(-1) | curv | lobe
    flags = {"discontinuity": int(disc.sum()), "curvature": int(curv.sum()), "lobe": int(lobe.sum()),
             "any": int(flagged.sum())}

    acc = BasisAccumulator(scene)
    final_level = np.ones(npx, np.int64)
    keep1 = ~flagged if len(levels) > 1 else np.ones(npx, bool)
    _add_subset(acc, t1, keep1[t1.pixel], 1.0)
    prev_mean = L1.copy()  # each pixel's mean at its latest level
    active = np.nonzero(~keep1)[0]
    unresolved = 0
    for li, k in enumerate(levels[1:], start=1):
        if len(active) == 0:
            break
        last = li == len(levels) - 1
        per = max(1, tile_samples // (k * k * max(1, nl)))
        means, edge_err, chunks, rc, rs = _level(caster, scene, pmap, active, k, shadows, per)
        rays_cam, rays_sh = rays_cam + rc, rays_sh + rs
        err = np.maximum(np.maximum(np.abs(means - prev_mean[active]), edge_err), contrast[active] / (2 * k))
        ok = np.all(err <= sig[active], axis=1) & (need_k[active] <= k)
        done_mask = ok | last
        if last:
            unresolved = int((~ok).sum())
        for s0, pix, t in chunks:
            _add_subset(acc, t, np.repeat(done_mask[s0:s0 + len(pix)], k * k), 1.0 / (k * k))
        final_level[active[done_mask]] = k
        prev_mean[active] = means
        active = active[~done_mask]
    per_level = {k: int((final_level == k).sum()) for k in levels}
    return acc.basis(), AdaptiveStats(pixels_per_level=per_level, camera_rays=int(rays_cam),
                                      shadow_rays=int(rays_sh), unresolved=unresolved, flagged=flags)


def _add_subset(acc: BasisAccumulator, t, sel: np.ndarray, weight: float) -> None:
    """Add the samples `sel` of terms t, each with weight 1 / (samples of its pixel)."""
    if sel.any():
        acc.add(replace(t, **{f: getattr(t, f)[sel] for f in ("pixel", "material", "hit", "reflect", "emit",
                                                               "diffuse", "spec_h", "spec_w", "background",
                                                               "spec_hb", "spec_vh") if getattr(t, f) is not None}),
                np.full(int(sel.sum()), weight))
