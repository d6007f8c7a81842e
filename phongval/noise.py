"""The noise model of a Mitsuba reference: what variance a pixel has, beyond the one its batches measure.

Used by the fit (the likelihood's weights), by the departure analysis (residuals in sigma units), by adaptive
supersampling (the noise it refines to) and by the regression harness (its z-tests). One place, so that all four
see the same sigma.
"""

from __future__ import annotations

import numpy as np

__all__ = ["F32_FLOOR", "noise_variance"]

F32_FLOOR = 1e-6  # relative rounding of Mitsuba's float32 film accumulation: a floor under the measured noise


def noise_variance(mean: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """The variance the fit assumes for reference pixels.

    mean, variance : ndarray, same shape (..., 3), float64: the reference's mean and the variance of that mean.
    Returns the measurement plus float32 rounding, relative to each pixel and to the pixels' rms signal: a pixel
    whose batches agree exactly (a constant or black pixel) still has the noise of Mitsuba's float32 film."""
    rms = float(np.sqrt(np.mean(mean ** 2))) if mean.size else 0.0
    return np.maximum(variance, 0) + (F32_FLOOR * mean) ** 2 + (F32_FLOOR * (rms or 1.0)) ** 2
