"""Model choice: the terms the data can support, the nested models' optima and BIC.

A term whose basis column is (nearly) zero on the material's pixels is fixed at 0 with the reason (no highlight
visible -> K_S and n; no ambient light and a direct reference -> K_A); the nested models (D, A+D, D+S, A+D+S) are
compared by BIC, among those whose optimum lies inside the prior box, and the choice is reported."""

from __future__ import annotations

import math

import numpy as np

from ..errors import PhongvalError
from .config import FitConfig
from .data import MaterialData
from .model import K_MAX, MODELS, N_MAX, N_MIN, PARAM_NAMES, TERMS
from .optimum import ProfileLikelihood, profile_optimum
from .statistics import N_KINDS, SufficientStats, assemble_gram

SIGMA_MODEL_FLOOR = 1e-2  # lower bound of sigma_model, relative to the median noise: below it sigma_model is unmeasurable


def _profile_flatness(problem: ProfileLikelihood, v: float) -> float:
    """Range of -log L over n (on a grid, sigma_model fixed): ~0 means n (and K_S) are not constrained."""
    us = np.linspace(math.log10(N_MIN), math.log10(N_MAX), 57)
    vals = [problem.neg_loglike(u, v) for u in us]
    return float(max(vals) - min(vals))


def _column_strength(stats: SufficientStats, term: int, s2: float) -> float:
    """max over n of sqrt(sum_p w_p b_p^2) for basis column `term`: the change in chi^2^(1/2) per unit K."""
    us = np.linspace(math.log10(N_MIN), math.log10(N_MAX), 29) if term == 2 else np.array([0.0])
    spec = np.empty((stats.var_b.shape[0], 3, N_KINDS))
    G, g, yy, lsc = np.empty((3, 3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
    best = -np.inf  # log of the largest sqrt(sum w b^2)
    for u in us:
        assemble_gram(float(u), s2, *stats.kernel_args(), stats.has_S, spec, G, g, yy, lsc)
        with np.errstate(divide="ignore"):
            logs = 0.5 * np.log(G[:, term, term]) + (lsc if term == 2 else 0.0)
        best = max(best, float(np.max(logs)))
    return math.exp(min(best, 700.0))


def sigma_bounds(data: MaterialData) -> tuple[float, float]:
    """The prior range of sigma_model: from SIGMA_MODEL_FLOOR x the median noise (and 1e-6 of the rms signal) to 10 x
    the rms signal."""
    scale = float(np.sqrt(np.mean(data.y ** 2))) or 1.0
    noise = float(np.sqrt(np.median(data.var)))
    return max(1e-6 * scale, SIGMA_MODEL_FLOOR * noise, 1e-300), 10 * scale


def available_terms(data: MaterialData, stats: SufficientStats, s_bounds) -> tuple[list[str], dict[str, str]]:
    """The terms the data can support, and why each other one is left out."""
    left_out: dict[str, str] = {}
    available = ["D"]
    s2_probe = s_bounds[0] ** 2
    if data.ambient_kind == "none":
        left_out["k_a"] = "no ambient light in the scene and a direct reference: K_A I_AL is 0 on every pixel"
    else:
        available.append("A")
    if not stats.has_S or _column_strength(stats, 2, s2_probe) < 1.0:
        left_out["k_s, n"] = ("no highlight visible: K_S = 1 would change chi^2 by less than 1 for every n"
                              if stats.has_S else "no light reaches the material's pixels")
    else:
        available.append("S")
    if _column_strength(stats, 1, s2_probe) < 1.0:
        if "A" not in available or _column_strength(stats, 0, s2_probe) < 1.0:
            raise PhongvalError(f"material {data.material!r}: no light reaches its pixels (the diffuse basis is 0"
                                f"{'' if 'A' in available else ' and the scene has no ambient light'}); nothing to fit")
        # lit by the ambient term alone (a constant sky, say): the seed's K_A I_AL is the model, model A
        available.remove("D")
        left_out["k_d"] = "no light source other than the ambient reaches the material's pixels (the diffuse basis is 0)"
    return available, left_out


def fit_models(data: MaterialData, stats: SufficientStats, available: list[str], s_bounds, config: FitConfig,
               only: str | None = None) -> dict:
    """The optimum of every nested model the available terms allow (only: of that one model alone), with its
    BIC, AIC and nlopt stages."""
    models = {}
    N = 3 * data.n_pixels
    for name in MODELS:
        terms = tuple(name.split("+"))
        if only is not None and name != only:
            continue
        if any(t not in available for t in terms) or (name == "A" and "D" in available and only is None):
            continue
        prob = ProfileLikelihood(stats, terms, s_bounds)
        opt = profile_optimum(prob, config)
        thetas, chi2, _ = prob.linear(opt.u, opt.v)
        models[name] = {"terms": terms, "u": opt.u, "v": opt.v, "neg_loglike": opt.neg_loglike, "k": prob.k(),
                        "bic": 2 * opt.neg_loglike + prob.k() * math.log(N),
                        "aic": 2 * opt.neg_loglike + 2 * prob.k(), "evals": prob.evals, "thetas": thetas,
                        "chi2": chi2, "chi2_statistics": chi2, "problem": prob, "nlopt": list(opt.stages),
                        "failures": list(opt.failures)}
    return models


def outside_prior(model: dict) -> str | None:
    """Why a model's optimum lies outside the prior box (every K in [0, K_MAX], n in [N_MIN, N_MAX]), or None.
    The profile solves the K's in closed form without an upper bound, so a lobe that misses the material's pixels
    can return K_S ~ 1e21 times an S(n) of ~1e-25: a model the prior gives zero probability (issue 12)."""
    for t in model["terms"]:
        k = model["thetas"][:, TERMS.index(t)]
        if not (np.all(k >= 0) and np.all(k <= K_MAX)):
            worst = float(k[np.argmax(np.abs(k))])
            return f"{PARAM_NAMES[t].upper()} = {worst:.3g} outside the prior's [0, {K_MAX:g}]"
    if "S" in model["terms"] and not N_MIN <= 10.0 ** model["u"] <= N_MAX:
        return f"n = {10.0 ** model['u']:.3g} outside the prior's [{N_MIN:g}, {N_MAX:g}]"
    return None


def choose_model(models: dict, available: list[str], left_out: dict[str, str]) -> tuple[str, str, dict]:
    """(chosen model, the reason, left_out with the terms BIC, the prior box or a flat profile in n did not keep).
    Only models whose optimum lies inside the prior box are candidates (when none does, all are, and the reason
    says so)."""
    left_out = dict(left_out)
    outside = {m: why for m in models if (why := outside_prior(models[m]))}
    candidates = [m for m in models if m not in outside] or list(models)
    choice = min(candidates, key=lambda m: models[m]["bic"])
    reason = "lowest BIC among " + ", ".join(f"{m} ({models[m]['bic']:.1f})" for m in candidates)
    if outside:
        reason += "; not candidates, optimum outside the prior box: " + "; ".join(
            f"{m} ({why})" for m, why in outside.items())
        if len(outside) == len(models):
            reason += " (no model's optimum lies inside it)"
    if "S" in models[choice]["terms"]:
        flat = _profile_flatness(models[choice]["problem"], models[choice]["v"])
        alt = [m for m in candidates if "S" not in models[m]["terms"]]
        if flat < 0.5 and alt:
            # the profile in n is flat: the highlight does not constrain n; fall back to the best model without S
            choice = min(alt, key=lambda m: models[m]["bic"])
            left_out["k_s, n"] = f"the profile likelihood is flat in n (range {flat:.2f} in log L)"
            reason += f"; {choice} kept since n is not constrained"
    for t, key in (("A", "k_a"), ("S", "k_s, n")):
        if t in available and t not in models[choice]["terms"] and key not in left_out:
            bigger = "+".join(x for x in TERMS if x in models[choice]["terms"] or x == t)
            if bigger in outside:
                left_out[key] = f"the optimum of {bigger} lies outside the prior box: {outside[bigger]}"
            elif bigger in models:
                left_out[key] = (f"not supported by the data: BIC {models[choice]['bic']:.1f} for {choice} against "
                                 f"{models[bigger]['bic']:.1f} for {bigger}")
    return choice, reason, left_out
