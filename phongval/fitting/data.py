"""The fit's data for one material: its pixels, the reference there and the caster's basis terms."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numba as nb
import numpy as np

from ..errors import InputError, PhongvalError
from ..reference.noise import footprint_variance, noise_variance
from .model import FULL_MODEL_PARAMETERS, MIN_PIXELS


# ---------------------------------------------------------------------------------------------------- data
@dataclass(frozen=True)
class MaterialData:
    """The fit's data for one material. y (P, 3); var (P, 3) the noise of each pixel: the reference's as its
    batches measure it, with its floors and the caster's footprint error (material_variance); A (3,) ambient
    basis per channel; D (P, 3); the specular samples: spix (S,) index into the P pixels, h (S, n_l) = 1 - V.R,
    w (S, n_l, 3) = I_L v / (samples of the pixel). caster_var (P, 3): the caster's footprint error alone (the part
    of var that does not fall with the reference's samples; None: 0). caster_bound (P, 3): a bound on the caster's
    quadrature error at every pixel, not only where an edge crosses it: the integrand's spread over the pixel / its
    caster samples (noise.footprint_variance without its edge gate; None: caster_var). weight_var (P, 3): the
    likelihood's variance of each pixel before sigma_model, where FitConfig.weights makes it other than var
    (phongval.fitting.weights; None: var); `lik_var` is the one the likelihood uses."""
    material: str
    pixels: np.ndarray
    y: np.ndarray
    var: np.ndarray
    A: np.ndarray
    D: np.ndarray
    spix: np.ndarray
    h: np.ndarray
    w: np.ndarray
    ambient_kind: str  # "I_AL", "unit" or "none"
    n_bsdf: float | None = None  # the shininess its BSDF converts to (the lobe the reference holds), if glossy
    samples: np.ndarray | None = None  # (P,) camera samples per pixel
    start: np.ndarray | None = None  # (3, 3) float64 [channel, K_A K_D K_S]: the BSDF-derived starting values
    n_start: float = 1.0  # the BSDF-derived starting shininess
    footprint: np.ndarray | None = None  # (P, 3) the part of var shadow edges inside pixels add (material_variance)
    caster_var: np.ndarray | None = None  # (P, 3); None: 0
    caster_bound: np.ndarray | None = None  # (P, 3); None: caster_var
    weight_var: np.ndarray | None = None  # (P, 3); None: var
    h_half: np.ndarray | None = None  # (S, n_l) float32 1 - N.H of the specular samples (the model family's Blinn)
    v_dot_h: np.ndarray | None = None  # (S, n_l) float32 V.H (the model family's Schlick); None without half vectors

    def __post_init__(self):
        if self.caster_var is None:
            object.__setattr__(self, "caster_var", np.zeros_like(self.var))
        if self.caster_bound is None:
            object.__setattr__(self, "caster_bound", self.caster_var)

    def every(self, step: int) -> "MaterialData":
        """The same material on every `step`-th of its pixels (in their order) and their specular samples: what
        --spp auto's checkpoints fit (phongval.pipeline.spp_auto). step 1: self."""
        if step <= 1:
            return self
        keep = np.arange(0, self.n_pixels, step)
        lut = np.full(self.n_pixels, -1, np.int64)
        lut[keep] = np.arange(len(keep))
        s = lut[self.spix] >= 0
        per_pixel = {k: getattr(self, k)[keep] for k in ("pixels", "y", "var", "D", "samples", "footprint",
                                                        "caster_var", "caster_bound", "weight_var")
                     if getattr(self, k) is not None}
        per_sample = {k: np.ascontiguousarray(getattr(self, k)[s]) for k in ("h", "w", "h_half", "v_dot_h")
                      if getattr(self, k) is not None}
        return replace(self, spix=lut[self.spix][s], **per_pixel, **per_sample)

    @property
    def n_pixels(self) -> int:
        return len(self.pixels)

    @property
    def lik_var(self) -> np.ndarray:
        """(P, 3) the likelihood's variance of each pixel before sigma_model: weight_var, else var."""
        return self.var if self.weight_var is None else self.weight_var

    @property
    def mc_var(self) -> np.ndarray:
        """(P, 3) the reference's Monte Carlo noise per pixel (var less the caster's footprint error)."""
        return np.maximum(self.var - self.caster_var, 0.0)

    @property
    def log_cos(self) -> np.ndarray:
        """log(V.R) per specular sample and light, (S, n_l); -inf where V.R <= 0."""
        with np.errstate(divide="ignore"):
            return np.where(self.h < 1.0, np.log1p(-np.minimum(self.h, 1.0)), -np.inf)

    def specular(self, n: float) -> np.ndarray:
        """S_pc(n) = mean over the pixel's samples of sum_l (V.R_l)^n I_l v_l, shape (P, 3)."""
        out = np.zeros((self.n_pixels, 3))
        _accumulate_specular(self.spix, self.log_cos, self.w, float(n), out)
        return out


@nb.njit(cache=True)
def _accumulate_specular(spix, logc, w, n, out):
    """out[p] += sum over p's samples and lights of exp(n log(V.R)) I v (the only evaluation of S(n))."""
    for s in range(spix.shape[0]):
        p = spix[s]
        for li in range(logc.shape[1]):
            lc = logc[s, li]
            if lc > -np.inf:
                f = math.exp(n * lc)
                for c in range(3):
                    out[p, c] += f * w[s, li, c]


def _footprint(basis, reference, m: int, k_d, flat: np.ndarray, every_pixel: bool = False):
    """(caster, floor) of noise.footprint_variance at pixels `flat` of material index m, or None without the
    basis terms it needs; every_pixel: without the edge gate (light_set_varies taken True everywhere)."""
    if basis.diffuse_sq is None or basis.light_set_varies is None:
        return None
    varies = basis.light_set_varies.reshape(-1)[flat]
    return footprint_variance(k_d, basis.diffuse[m].reshape(-1, 3)[flat], basis.diffuse_sq[m].reshape(-1, 3)[flat],
                              basis.samples.reshape(-1)[flat], np.ones_like(varies) if every_pixel else varies,
                              reference.meta.get("spp"))


def _gated(ungated, basis, flat: np.ndarray):
    """_footprint's (caster, floor) with the edge gate, from the ungated pair: zero where the pixel's samples all
    see the same lights (footprint_variance's `varies`), the same values elsewhere."""
    if ungated is None:
        return None
    varies = basis.light_set_varies.reshape(-1)[flat, None]
    return tuple(np.where(varies, v, 0.0) for v in ungated)


def material_variance(basis, reference, m: int, k_d, flat: np.ndarray) -> np.ndarray:
    """(P, 3) the reference's noise at pixels `flat` (flattened indices) of material index m: as its batches
    measure it (noise.noise_variance) with the footprint terms of shadow and terminator edges inside a pixel
    (noise.footprint_variance), weighted by k_d (the BSDF-derived K_D)."""
    mean = reference.mean.reshape(-1, 3)[flat]
    return noise_variance(mean, reference.variance.reshape(-1, 3)[flat], _footprint(basis, reference, m, k_d, flat))


def material_data(scene, basis, reference, material: str, integrator: str, exclude: np.ndarray | None = None
                  ) -> MaterialData:
    """Collect the pixels fully covered by `material`, its basis and the reference there; `exclude` (H, W) bool
    marks pixels to leave out (where Mitsuba and the caster disagree)."""
    m = scene.material_index(material)
    mat = scene.materials[m]
    if not mat.fittable:
        raise InputError(f"material {material!r}: not fittable ({mat.reason})")
    H, W = basis.shape
    if reference.mean.shape[:2] != (H, W):
        raise InputError(f"reference is {reference.mean.shape[1]}x{reference.mean.shape[0]}, the scene renders "
                         f"{W}x{H}; expected the same size")
    reference.check_finite("reference")
    sel = basis.pure[m] & (basis.coverage[m] >= 1.0 - 1e-12)
    left_out = 0
    if exclude is not None:
        left_out = int((sel & np.asarray(exclude, bool)).sum())
        sel = sel & ~np.asarray(exclude, bool)
    flat = np.nonzero(sel.reshape(-1))[0]
    if len(flat) == 0 and left_out:
        raise PhongvalError(f"material {material!r}: all {left_out} of its pixels are left out, because Mitsuba and "
                            f"the caster disagree there (see the correspondence check); nothing to fit")
    if len(flat) == 0:
        raise PhongvalError(f"material {material!r}: no pixel is fully covered by it; nothing to fit")
    if len(flat) < MIN_PIXELS:
        raise PhongvalError(f"material {material!r}: only {len(flat)} fully covered pixel(s), {3 * len(flat)} values; "
                            f"expected at least {MIN_PIXELS} pixels, more values than the {FULL_MODEL_PARAMETERS} "
                            f"parameters of the full model A+D+S; render it larger (--resolution)")
    y = reference.mean.reshape(-1, 3)[flat] - mat.phong.k_e * basis.emission[m].reshape(-1)[flat, None]
    mean, measured = reference.mean.reshape(-1, 3)[flat], reference.variance.reshape(-1, 3)[flat]
    bound = _footprint(basis, reference, m, mat.phong.k_d, flat, every_pixel=True)  # the spread, computed once
    fp = _gated(bound, basis, flat)
    var = noise_variance(mean, measured, fp)  # = material_variance
    footprint = var - noise_variance(mean, measured)
    caster_var = fp[0] if fp is not None else np.zeros_like(var)
    caster_bound = bound[0] if bound is not None else caster_var  # >= caster_var: the gate only zeroes
    if np.any(basis.ambient > 0):
        A, kind = np.asarray(basis.ambient, float), "I_AL"
    elif integrator == "path":
        A, kind = np.ones(3), "unit"
    else:
        A, kind = np.zeros(3), "none"
    D = basis.diffuse[m].reshape(-1, 3)[flat]
    pix, h, w, h_half, v_dot_h = (tuple(basis.specular_samples[m]) + (None, None))[:5]
    lut = np.full(H * W, -1, np.int64)
    lut[flat] = np.arange(len(flat))
    keep = lut[pix] >= 0
    glossy = np.any(np.asarray(mat.phong.k_s) > 0) and mat.phong.shininess > 1
    nsamp = basis.samples.reshape(-1)[flat]
    start = np.stack([mat.phong.k_a, mat.phong.k_d, mat.phong.k_s], 1).astype(np.float64)
    return MaterialData(n_bsdf=float(mat.phong.shininess) if glossy else None, samples=nsamp, start=start,
                        n_start=float(mat.phong.shininess),
                        material=material, pixels=flat, y=y, var=var, footprint=footprint, caster_var=caster_var,
                        caster_bound=caster_bound,
                        A=A, D=D,
                        spix=lut[pix][keep],
                        h=np.ascontiguousarray(h[keep]),
                        w=np.ascontiguousarray(w[keep]), ambient_kind=kind,
                        h_half=None if h_half is None else np.ascontiguousarray(h_half[keep]),
                        v_dot_h=None if v_dot_h is None else np.ascontiguousarray(v_dot_h[keep]))


def model_image(data: MaterialData, thetas: np.ndarray, n: float | None):
    """(S(n) or None, specular part, whole model), each (P, 3) float64, of the linear parameters thetas (3, 3) and
    n (None: no S)."""
    S = data.specular(n) if n is not None else None
    spec = thetas[:, 2] * S if n is not None else np.zeros_like(data.y)
    return S, spec, thetas[:, 0] * data.A + thetas[:, 1] * data.D + spec
