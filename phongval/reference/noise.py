"""The noise model of a Mitsuba reference: what variance a pixel has, beyond the one its batches measure.

Used by the fit (the likelihood's weights), by the departure analysis (residuals in sigma units), by adaptive
supersampling (the noise it refines to) and by the regression harness (its z-tests). One place, so that all four
see the same sigma.

A pixel's batch variance is estimated from the same samples as its mean, and for Monte Carlo pixels the two are
correlated (a realisation that caught more rare bright paths has both a higher mean and a higher variance). Weights
1 / var_p then favour the low realisations and bias every fitted scale low, by far more than its standard error
(issue 16: the walls of the default scene, K_D 0.319 at 64 spp against 0.357 at 2048). `model_variance` gives the
fit weights that do not depend on the pixel's own realisation: each channel's measured variances regressed on the
fitted model's prediction of the pixel, var ~ c0 + a m + b m^2.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

__all__ = ["F32_FLOOR", "GLM_ITERATIONS", "OWN_REALISATION_CORR", "noise_variance", "footprint_variance",
           "model_variance", "own_realisation_correlation"]

F32_FLOOR = 1e-6  # relative rounding of Mitsuba's float32 film accumulation: a floor under the measured noise
GLM_ITERATIONS = 8  # iteratively reweighted least squares steps of model_variance's gamma regression
# model_variance replaces the measured variances when their rank correlation with the pixels' own deviations exceeds
# this: on the default scene's path-traced materials 0.69-0.79 at 64 spp, 0.19-0.39 at 2048 (the skew falls with the
# samples, the bias with it); |r| < 0.08 on the Phong-exact direct-lit ones (tests/test_phong_exact.py), whose
# footprint noise the model's value does not predict (model weights made BIC keep a bias-absorbing term there)
OWN_REALISATION_CORR = 0.1
GLM_MU_FLOOR = 1e-3  # the regression's weights 1 / mu^2 use mu >= this x the mean measured variance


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


def _gamma_regression(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """mu = c0 + a m + b m^2 (c0, a, b >= 0) fitted to v by a gamma GLM with identity link (IRLS: weighted least
    squares with weights 1 / mu^2). At its solution sum_p (v_p / mu_p - 1) = 0: the measured variances are, on
    average over the pixels, what the prediction says (a noise-only chi-square with these weights is ~1)."""
    X = np.stack([np.ones_like(m), m, m * m], 1)
    scale = np.maximum(np.abs(X).max(0), 1e-300)
    Xs = X / scale
    mean_v = float(v.mean())
    if not mean_v > 0:
        return np.zeros_like(m)
    mu = np.full_like(m, mean_v)
    for _ in range(GLM_ITERATIONS):
        sw = 1.0 / np.maximum(mu, GLM_MU_FLOOR * mean_v)
        coef, _ = nnls(Xs * sw[:, None], v * sw)
        mu = Xs @ coef
    return mu


def model_variance(model: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """The variance of the mean that pixels with these model values have, independent of each pixel's own
    realisation: per channel, the measured variances regressed on the model, var ~ c0 + a m + b m^2 (c0, a, b >= 0;
    a gamma regression, `_gamma_regression`), plus noise_variance's float32 floors of the model.

    model, measured : ndarray (P, 3) float64: a fitted model's value of each pixel and the variance of the pixel's
    mean its batches measured (noise_variance of the reference). Returns (P, 3) float64."""
    m = np.maximum(np.asarray(model, np.float64), 0.0)
    v = np.maximum(np.asarray(measured, np.float64), 0.0)
    pred = np.stack([_gamma_regression(m[:, c], v[:, c]) for c in range(m.shape[1])], 1)
    return noise_variance(m, pred)


def own_realisation_correlation(y: np.ndarray, model: np.ndarray, measured: np.ndarray,
                                predicted: np.ndarray) -> float:
    """Spearman's rank correlation, over pixels and channels, of each pixel's deviation from the model (y - model)
    / sqrt(predicted) with its measured batch variance (less noise_variance's float32 floors, which follow the
    pixel's own mean by construction) over the predicted one: ~0 when the batch variances are independent of the
    realisation, high for Monte Carlo pixels whose rare bright samples raise mean and variance together.
    All (P, 3) float64; 0 when either is constant (no Monte Carlo noise)."""
    from scipy.stats import spearmanr

    raw = np.maximum(measured - noise_variance(y, np.zeros_like(y)), 0.0)
    z, q = ((y - model) / np.sqrt(predicted)).ravel(), (raw / predicted).ravel()
    if np.ptp(z) == 0 or np.ptp(q) == 0:
        return 0.0
    return float(spearmanr(z, q)[0])
