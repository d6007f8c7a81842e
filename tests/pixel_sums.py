"""Plain-NumPy pixel sums of the fit's likelihood from MaterialData's arrays, written independently of
phongval.fitting's helpers (its specular evaluation, variance quantization and statistics), so that tests compare
the code with an independent truth."""

import numpy as np
from scipy.optimize import nnls

__all__ = ["numpy_specular", "numpy_weights", "numpy_neg_loglike", "numpy_profile", "numpy_chi2_at_optimum"]


def numpy_specular(data, n):
    """S_pc(n) (P, 3) in plain NumPy from MaterialData's arrays: sum over a pixel's samples and lights of
    (V.R)^n w, with V.R = 1 - h; samples with V.R <= 0 add nothing."""
    vr = 1.0 - data.h  # (S, n_l)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(vr > 0, np.exp(n * np.log(np.where(vr > 0, vr, 1.0))), 0.0)
    contrib = np.einsum("sl,slc->sc", f, data.w)
    out = np.zeros((data.n_pixels, 3))
    np.add.at(out, data.spix, contrib)
    return out


def numpy_weights(data, s2, weights="measured"):
    """1 / (quantized variance + s2): the variance rounded to the nearest multiple of 0.1 in natural log (the
    likelihood's definition, README 'Likelihood'), written out here independently of fitting.py. weights: the
    variance itself ("measured": data.var) or, as fitting.weights' "unlimited" defines it (docs/fitting.md), the
    bound on the caster's error at every pixel (caster_bound) plus one level for every pixel and channel: the mean
    of var less the caster's footprint error (caster_var), rounded up to the same grid, over the channels whose noise
    is at most 100 times the median; the others keep their own."""
    var = data.var
    if weights == "unlimited":
        caster = data.caster_var if data.caster_var is not None else 0.0
        bound = data.caster_bound if data.caster_bound is not None else caster
        mc = np.maximum(data.var - caster, 0.0)
        outlier = mc > 100.0 * np.median(mc)  # a channel with 100x the median noise keeps its own
        mean = float(np.mean(mc[~outlier]))
        var = bound + np.where(outlier, mc, np.exp(0.1 * np.ceil(np.log(mean) / 0.1)))
    level = np.floor(np.log(var) / 0.1 + 0.5)
    return 1.0 / (np.exp(level * 0.1) + s2)


def numpy_profile(data, n, s2):
    """Per channel, NNLS of the weighted design [D, S(n)] (columns scaled to unit norm: S is 1e-100 of D at large
    n) against y: (K_D, K_S) (3, 2) and the chi-square, all from plain NumPy/SciPy."""
    S = numpy_specular(data, n)
    w = np.sqrt(numpy_weights(data, s2))
    ks, chi2 = np.zeros((3, 2)), 0.0
    for c in range(3):
        X = np.stack([data.D[:, c], S[:, c]], 1) * w[:, c:c + 1]
        norms = np.linalg.norm(X, axis=0)
        norms[norms == 0] = 1.0
        coef, _ = nnls(X / norms, data.y[:, c] * w[:, c])
        ks[c] = coef / norms
        chi2 += float(np.sum((data.y[:, c] * w[:, c] - X @ ks[c]) ** 2))
    return ks, chi2


def numpy_neg_loglike(data, theta, n, s2):
    """-log L (constants dropped) at the linear parameters theta (3, 3) [channel, K_A K_D K_S], shininess n and
    sigma_model^2 s2, summed pixel by pixel."""
    S = numpy_specular(data, n)
    model = theta[:, 0] * data.A + theta[:, 1] * data.D + theta[:, 2] * S
    var = 1.0 / numpy_weights(data, s2)
    return 0.5 * float(np.sum((data.y - model) ** 2 / var + np.log(var)))


def numpy_chi2_at_optimum(data, optimum, weights="measured"):
    """sum w (y - model)^2 over the material's pixels at a fit's reported optimum (fit.json's `optimum`: k_a, k_d,
    k_s per channel, n or None, sigma_model), in plain NumPy: the pixel sum the statistics' chi-square must equal,
    formed without fitting.py's specular evaluation, variance quantization or model image; weights as in
    numpy_weights (the fit's diagnostics["weights"]["variance"])."""
    theta = np.stack([np.asarray(optimum[k], float) for k in ("k_a", "k_d", "k_s")], axis=1)
    n = optimum["n"]
    S = numpy_specular(data, n) if n is not None else np.zeros_like(data.y)
    model = theta[:, 0] * data.A + theta[:, 1] * data.D + theta[:, 2] * S
    w = numpy_weights(data, float(optimum["sigma_model"]) ** 2, weights)
    return float(np.sum(w * (data.y - model) ** 2))
