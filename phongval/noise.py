"""The noise model of a Mitsuba reference: what variance a pixel has, beyond the one its batches measure.

Used by the fit (the likelihood's weights), by the departure analysis (residuals in sigma units), by adaptive
supersampling (the noise it refines to) and by the regression harness (its z-tests). One place, so that all four
see the same sigma.
"""

from __future__ import annotations

import numpy as np

__all__ = ["F32_FLOOR", "noise_variance", "footprint_variance"]

F32_FLOOR = 1e-6  # relative rounding of Mitsuba's float32 film accumulation: a floor under the measured noise


def footprint_variance(k_d: np.ndarray, d_mean: np.ndarray, d_sq: np.ndarray, samples: np.ndarray,
                       varies: np.ndarray, spp: float) -> tuple[np.ndarray, np.ndarray]:
    """What a shadow or terminator edge inside a pixel adds to its noise: (caster, reference floor), each (P, 3).

    k_d (3,): the diffuse coefficient the integrand is weighted with (the BSDF-derived K_D, so that the weights do not
    depend on the fitted parameters); d_mean, d_sq (P, 3): the mean over the pixel's caster samples of the diffuse
    basis term and of its square (shading.Basis.diffuse / diffuse_sq); samples (P,): caster samples per pixel;
    varies (P,) bool: the samples do not all see the same lights (Basis.light_set_varies); spp: the reference's
    samples per pixel (None: not known, no floor). Zero where `varies` is False.

    Where an edge crosses a pixel, the integrand is discontinuous there and both renderers estimate its box integral
    from samples: the spread s^2 = k_d^2 (E[d^2] - E[d]^2) of the integrand over the pixel gives
    - the caster's error, at most s^2 / samples (an iid bound; its stratified samples do no worse);
    - a floor under the reference's measured variance of the mean, s^2 / spp: a reference whose few samples all
      missed a small shadowed part of the pixel measures a variance of ~0 while its mean is off by that part's
      share (seen: one floor pixel of conductor_copper_directional at 64 spp, 5.5% shadowed, all 64 samples lit, z =
      45,000, which alone made the floor's noise-only reduced chi-square 2.2e5)."""
    k_d = np.asarray(k_d, dtype=np.float64).reshape(1, 3)
    spread = np.where(varies[:, None], k_d ** 2 * np.maximum(d_sq - d_mean ** 2, 0.0), 0.0)
    floor = spread / max(float(spp), 1.0) if spp else np.zeros_like(spread)
    return spread / np.maximum(samples, 1)[:, None], floor


def noise_variance(mean: np.ndarray, variance: np.ndarray, footprint=None) -> np.ndarray:
    """The variance the fit assumes for reference pixels.

    mean, variance : ndarray, same shape (..., 3), float64: the reference's mean and the variance of that mean.
    footprint: None, or (caster, floor) from `footprint_variance` for the same pixels.
    Returns the measurement (at least the footprint floor) plus the caster's footprint error plus float32
    rounding, relative to each pixel and to the pixels' rms signal: a pixel whose batches agree exactly (a constant
    or black pixel) still has the noise of Mitsuba's float32 film."""
    rms = float(np.sqrt(np.mean(mean ** 2))) if mean.size else 0.0
    measured = np.maximum(variance, 0)
    if footprint is not None:
        caster, floor = footprint
        measured = np.maximum(measured, floor) + caster
    return measured + (F32_FLOOR * mean) ** 2 + (F32_FLOOR * (rms or 1.0)) ** 2
