"""The Phong basis of a scene: per pixel and material the terms the fit is linear in.

For material m: the ambient coverage, D = mean over the pixel's samples of sum_i (N.L_i) I_i v_i, and the specular
samples (h = 1 - V.R and the weights I_i v_i) from which S(n) = mean of sum_i (V.R_i)^n I_i v_i is evaluated at any
n; with a TextureEvaluator, each sample's D is multiplied by its texture value (K_D(x) = k_d T(x))."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scene.model import PhongParams, Scene
from .lights import specular_power
from .raycast import RayCaster
from .render import tiles
from .shading import DEFAULT_TILE_SAMPLES, SampleTerms, sample_terms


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
        (K_D(x) = k_d T(x), phongval.reference.textures), or None for T = 1."""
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
    GBuffer -> (N, 3) T(x) per sample (phongval.reference.textures.TextureEvaluator), multiplying each sample's diffuse term
    before it is accumulated; None: T = 1. texture(g) is called before the tile's Phong terms are computed and its
    result read (np.asarray) after them, so an evaluator may work meanwhile (TextureEvaluator's Mitsuba kernel does).
    half: also store each specular sample's 1 - N.H and V.H (float32) for the model family (phongval.fitting.family)."""
    caster = caster or RayCaster(scene)
    acc = BasisAccumulator(scene)
    w = 1.0 / supersample ** 2
    for rows in tiles(scene, supersample, tile_samples):
        g = caster.primary(supersample, rows)
        tex = None if texture is None else texture(g)  # started first: Mitsuba evaluates it while the terms run
        t = sample_terms(caster, g, shadows, half)
        acc.add(t, np.full(len(g), w), None if tex is None else np.asarray(tex))
    return acc.basis()
