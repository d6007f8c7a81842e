"""Degeneracy between the ambient and the diffuse term: where the scene cannot tell K_A from K_D.

Over a material's pixels the fit's columns are A_p (the ambient basis: I_AL, or 1) and D_p (the caster's sum of
N.L_i I_i / attenuation). Where D_p is nearly proportional to A_p -- a plane under a directional light, anything
under a constant unoccluded environment -- the two terms predict the same image, so only K_A A + K_D D is
constrained. With the pixels weighted by 1/var, the cosine between the columns,

    c = sum_p A_p D_p / var_p / sqrt(sum_p A_p^2 / var_p  sum_p D_p^2 / var_p),

is minus the correlation of the two least-squares estimates (the textbook two-regressor result), and each estimate
is 1 / sqrt(1 - c^2) times as uncertain as it would be with the other term known. The statistics hold these sums
already (SufficientStats.fixed), so this costs O(bins).
"""

from __future__ import annotations

import math

import numpy as np

from .statistics import SufficientStats

__all__ = ["AD_DEGENERATE", "ambient_diffuse_cosine", "ambient_diffuse_degeneracy"]

AD_DEGENERATE = 0.95  # a cosine above this: each of K_A, K_D is more than 3.2x (1 / sqrt(1 - 0.95^2)) less certain


def ambient_diffuse_cosine(stats: SufficientStats) -> np.ndarray:
    """(3,) per channel: the weighted cosine between the ambient and diffuse columns (module docstring); NaN where
    either column is zero on every pixel."""
    w = np.where(stats.count > 0, 1.0 / stats.var_b, 0.0)  # (B, 3)
    aa, ad, dd = (np.sum(stats.fixed[:, :, k] * w, axis=0) for k in (0, 1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where((aa > 0) & (dd > 0), ad / np.sqrt(aa * dd), np.nan)


def ambient_diffuse_degeneracy(stats: SufficientStats, available: list[str], model: str) -> dict | None:
    """fit.json's `diagnostics.degeneracy` where the scene offers both terms and their cosine exceeds AD_DEGENERATE
    in some channel: the cosine per channel, the uncertainty factor 1 / sqrt(1 - c^2) of the worst, and the terms the
    chosen model kept; None otherwise."""
    if "A" not in available or "D" not in available:
        return None
    c = ambient_diffuse_cosine(stats)
    finite = np.abs(c[np.isfinite(c)])
    worst = float(np.max(finite)) if finite.size else 0.0
    if worst <= AD_DEGENERATE:
        return None
    kept = [t for t in ("A", "D") if t in model.split("+")]
    return {"terms": ["k_a", "k_d"], "cosine": [float(x) if math.isfinite(x) else None for x in c],
            "uncertainty_factor": 1.0 / math.sqrt(max(1.0 - worst * worst, 1e-300)), "model_keeps": kept}
