"""The fit's own checks (issue 12), run in every fit at the optimum.

Recorded in diagnostics.invariants, each broken one a flag in diagnostics.flags and a logging warning: every
n-dependent Gram entry equals its pixel sum (GRAM_TOL); the statistics' chi-square equals the pixel sum to
CHI2_INVARIANT_TOL beyond the rounding its entries' measured errors make of it at the optimum's K (chi2_precision,
flagged when above CHI2_PRECISION_FLAG); -log L at the optimum is no worse than at the BSDF-derived starting values;
no nlopt stage failed. Their cost is under 1% of a fit (benchmarks/bench_fit.py --invariants-only)."""

from __future__ import annotations

import math

import numpy as np

from .data import MaterialData, model_image
from .model import K_MAX, N_MAX, N_MIN, TERMS
from .statistics import N_KINDS, assemble_gram, quantize_variance

CHI2_INVARIANT_TOL = 1e-9  # issue 12: the statistics' chi-square equals the pixel sum at the optimum, relative


GRAM_TOL = 1e-9  # each n-dependent Gram entry against its pixel sum, relative to the sum of its terms' magnitudes


CHI2_PRECISION_FLAG = 0.1  # a chi-square rounding-limited beyond this (0.05 in log L) is flagged


NLL_START_TOL = 1e-9  # relative slack of "-log L at the optimum is no worse than at the starting values"


def _start_neg_loglike(data: MaterialData, terms: tuple[str, ...], var: np.ndarray) -> float | None:
    """-log L of the BSDF-derived starting values restricted to the model's terms, with the optimum's variances
    var (P, 3); None when the material carries no starting values or they lie outside the prior box."""
    if data.start is None:
        return None
    th = np.where([t in terms for t in TERMS], data.start, 0.0)
    n = data.n_start if "S" in terms else None
    if np.any(th < 0) or np.any(th > K_MAX) or (n is not None and not N_MIN <= n <= N_MAX):
        return None
    _, _, model = model_image(data, th, n)
    return 0.5 * float(np.sum((data.y - model) ** 2 / var + np.log(var)))


def _gram_check(data: MaterialData, best: dict, S: np.ndarray | None) -> tuple[float, float, float]:
    """At the optimum: (the worst relative error of an n-dependent Gram entry of the statistics against its pixel
    sum, relative to the sum of its terms' magnitudes; the first-order change of chi-square those errors make at
    the optimum's K; sum w r^2, the size of the sums the chi-square is formed from). S (P, 3): S(n) at the
    optimum, None for a model without S."""
    st = best["problem"].stats
    u, s2 = best["u"] if S is not None else 0.0, 10.0 ** (2 * best["v"])
    spec = np.empty((st.var_b.shape[0], 3, N_KINDS))
    G, g, yy, lsc = np.empty((3, 3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
    assemble_gram(float(u), s2, *st.kernel_args(), S is not None, spec, G, g, yy, lsc)
    if S is None:
        return 0.0, 0.0, float(yy.sum())
    w = 1.0 / (quantize_variance(data.lik_var) + s2)
    A = np.broadcast_to(data.A, data.y.shape)
    r0 = data.y - st.theta0[:, 0] * A - st.theta0[:, 1] * data.D
    Ss = S * np.exp(-lsc)  # the statistics' scaled S column
    worst, dchi2 = 0.0, 0.0
    d = best["thetas"] - st.theta0
    for c in range(3):
        ks = best["thetas"][c, 2] * math.exp(lsc[c])  # K_S on the scaled column
        errs = []
        for col, got in ((A[:, c], G[c, 0, 2]), (data.D[:, c], G[c, 1, 2]), (Ss[:, c], G[c, 2, 2]),
                         (r0[:, c], g[c, 2])):
            terms = w[:, c] * Ss[:, c] * col
            mag = float(np.sum(np.abs(terms)))
            errs.append(got - float(np.sum(terms)))
            if mag > 0:
                worst = max(worst, abs(errs[-1]) / mag)
        dchi2 += abs(2 * ks * (d[c, 0] * errs[0] + d[c, 1] * errs[1]) + ks * ks * errs[2] - 2 * ks * errs[3])
    return worst, dchi2, float(yy.sum())


def check_invariants(data: MaterialData, models: dict, choice: str, pixels: dict) -> tuple[dict, dict]:
    """The fit's invariants (issue 12 item 2) and a flag {name: message} for each one broken (fit_material logs each
    as a warning): every n-dependent Gram entry equals its pixel sum (GRAM_TOL); the statistics' chi-square
    equals the pixel sum to CHI2_INVARIANT_TOL relative, beyond what the entries' own rounding makes of it (a
    chi-square far below the signal is a difference of large sums: 'chi2_precision' says how far it can be
    trusted, and a precision coarser than CHI2_PRECISION_FLAG is flagged); -log L at the optimum is no worse than
    at the starting values; every nlopt stage of every model ended well."""
    best = models[choice]
    flags: dict[str, str] = {}
    stat, pix = best["chi2_statistics"], pixels["chi2"]
    gram_err, dchi2, scale = _gram_check(data, best, pixels["S"])
    if not gram_err <= GRAM_TOL:
        flags["gram_vs_pixels"] = (f"an n-dependent Gram entry of the statistics differs from its pixel sum by "
                                   f"{gram_err:.3g} of its terms' size (tolerance {GRAM_TOL:g})")
    precision = 2 * dchi2 + 1e-14 * scale
    rel = abs(stat - pix) / max(abs(pix), 1e-300)
    if not abs(stat - pix) <= CHI2_INVARIANT_TOL * max(abs(pix), 1.0) + precision:
        flags["chi2_statistics_vs_pixels"] = (f"chi-square from the sufficient statistics {stat:.17g} differs from "
                                              f"the pixel sum {pix:.17g} by {rel:.3g} relative (tolerance "
                                              f"{CHI2_INVARIANT_TOL:g} + rounding {precision:.3g})")
    if precision > CHI2_PRECISION_FLAG:
        flags["statistics_precision"] = (f"the chi-square from the statistics is rounding-limited to +-{precision:.3g}"
                                         f" (a fit far below its signal: sum w r^2 = {scale:.3g}); -log L differences "
                                         f"below that, and the posterior's shape at that scale, are not resolved")
    start = _start_neg_loglike(data, best["terms"], pixels["var"])
    worse = start is not None and pixels["neg_loglike"] > start + NLL_START_TOL * abs(start)
    if worse:
        flags["worse_than_start"] = (f"-log L at the optimum {pixels['neg_loglike']:.10g} is worse than at the "
                                     f"BSDF-derived starting values {start:.10g}")
    failed = {m: models[m]["failures"] for m in models if models[m]["failures"]}
    if failed:
        flags["optimizer"] = "; ".join(f"{m}: {', '.join(f)}" for m, f in failed.items())
    invariants = {"chi2_statistics": stat, "chi2_pixels": pix, "chi2_relative_difference": rel,
                  "chi2_precision": precision, "gram_relative_error": gram_err,
                  "neg_loglike_optimum": pixels["neg_loglike"], "neg_loglike_start": start,
                  "nlopt": {m: models[m]["nlopt"] for m in models}}
    return invariants, flags
