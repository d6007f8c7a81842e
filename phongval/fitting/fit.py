"""One material's fit: optimum, model choice, invariants and posterior, as a FitResult."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .. import clock
from ..errors import PhongvalError
from .config import FitConfig
from .data import MaterialData, model_image
from .degeneracy import ambient_diffuse_degeneracy
from .invariants import check_invariants
from .params import FittedPhong
from .posterior import sample_posterior
from .selection import available_terms, choose_model, fit_models, outside_prior, sigma_bounds
from .statistics import quantize_variance
from .summary import TINY_SPECULAR, fit_notes, optimum_summary, specular_fraction
from .table import statistics_table
from .weights import weighted

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FitResult:
    """The fit of one material (see fit.json in README.md for every key)."""
    material: str
    model: str
    reason: str
    left_out: dict
    models: dict
    params: FittedPhong
    posterior: dict
    correlations: dict
    chi2: dict
    diagnostics: dict
    n_pixels: int
    timings: dict
    ambient_kind: str
    extra: dict = field(default_factory=dict)
    profile: object = field(default=None, repr=False, compare=False)  # the chosen model's ProfileLikelihood (not JSON)
    point: tuple | None = field(default=None, repr=False, compare=False)  # (thetas, u, v) of the optimum, exact

    def to_dict(self) -> dict:
        return {"material": self.material, "model": self.model, "model_reason": self.reason,
                "left_out": self.left_out, "models": self.models, "optimum": self.params.to_dict(),
                "posterior": self.posterior, "correlations": self.correlations, "chi2": self.chi2,
                "diagnostics": self.diagnostics, "pixels": self.n_pixels, "timings": self.timings,
                "ambient_basis": self.ambient_kind, **self.extra}


def fit_material(data: MaterialData, config: FitConfig = FitConfig(), progress=None) -> FitResult:
    """Optimum, model choice and posterior of the Phong parameters of one material.

    The pixels are weighted as config.weights says (phongval.fitting.weights: by default with the variance at
    unlimited samples, an estimand that does not move with spp) and the intervals scaled to the spread the pixels'
    own noise gives the estimate (fitting.sandwich). Which terms the data support (model choice, by BIC) and
    whether the chosen model reproduces the pixels within their noise at all (reduced_chi2_noise_only) are decided
    with every pixel weighted by its own measured noise, the likelihood the noise really has: weights that pool it
    treat a Phong-exact material's few noisy pixels like its exact ones, and a Mitsuba rounding pattern 5e-5 of the
    signal or a sphere's noisy rim then reads as a departure (`_selection`). One table of statistics serves both
    (fitting.table): the per-pixel sums are taken once."""
    t0 = time.perf_counter()
    data, weights = weighted(data, config)
    select = "measured" if config.weights != "model" else "model"
    variances = {config.weights: data.lik_var, select: data.var}
    with clock.stage("statistics"):
        table = statistics_table(data, variances)
        stats = table.stats(config.weights)
    t_stats = time.perf_counter() - t0
    s_bounds = sigma_bounds(data)
    t1 = time.perf_counter()
    sel_data = data if select == config.weights else replace(data, weight_var=None)
    sel_stats = table.stats(select)
    with clock.stage("model choice"):
        available, left_out = available_terms(sel_data, sel_stats, s_bounds)
    with clock.stage("optimum"):
        models = fit_models(sel_data, sel_stats, available, s_bounds, config)
    with clock.stage("model choice"):
        choice, reason, left_out = choose_model(models, available, left_out)
        choice, reason = _without_a_bias_lobe(sel_data, models, choice, reason, left_out)
    if select == config.weights:
        best = models[choice]
    else:
        reason += " (the pixels weighted by their measured noise)"
        with clock.stage("optimum"):
            best = fit_models(data, stats, available, s_bounds, config, only=choice)[choice]
    t_opt = time.perf_counter() - t1
    optimum, figures, at_bound, pixels = optimum_summary(data, best, best["problem"].v_hi)
    best["chi2"] = figures["chi2"]
    if select != config.weights:
        figures.update(_selection(sel_data, models[choice], figures["dof"]))
    t2 = time.perf_counter()
    invariants, flags = check_invariants(data, {**models, choice: best}, choice, pixels)
    t_inv = time.perf_counter() - t2
    posterior, correlations, diagnostics = {}, {}, {"posterior": "not run"}
    t3 = time.perf_counter()
    if config.posterior:
        with clock.stage("posterior"):
            posterior, correlations, diagnostics = sample_posterior(best["problem"], best["thetas"], best["u"],
                                                                     best["v"], config, progress,
                                                                     figures.get("interval_factor"))
        flags.update(diagnostics.pop("flags"))
    t_post = time.perf_counter() - t3
    diagnostics.update(fit_notes(data, best, at_bound, pixels))
    degenerate = ambient_diffuse_degeneracy(stats, available, choice)
    if degenerate:  # the scene cannot tell K_A from K_D (fitting.degeneracy); the report names it
        diagnostics["degeneracy"] = degenerate
    diagnostics["invariants"] = invariants
    diagnostics["weights"] = weights
    diagnostics["flags"] = flags
    for name, msg in flags.items():  # loudly: every broken invariant is a warning as well as a flag
        log.warning("material %r: %s: %s", data.material, name, msg)
    return FitResult(
        material=data.material, model=choice, reason=reason, left_out=left_out,
        models={m: {k: models[m][k] for k in ("k", "bic", "aic", "neg_loglike", "chi2", "evals")} for m in models},
        params=FittedPhong.of_fit(choice, optimum, posterior), posterior=posterior, correlations=correlations,
        chi2=figures, diagnostics=diagnostics,
        n_pixels=data.n_pixels, ambient_kind=data.ambient_kind, profile=best["problem"],
        point=(best["thetas"], best["u"], best["v"]),
        timings={"statistics_s": t_stats, "optimum_s": t_opt, "invariants_s": t_inv, "posterior_s": t_post,
                 "evaluations": sum(models[m]["evals"] for m in models) + (best["evals"] if best is not models[choice]
                                                                           else 0)})


def _without_a_bias_lobe(data: MaterialData, models: dict, choice: str, reason: str, left_out: dict
                         ) -> tuple[str, str]:
    """A chosen specular term that carries under TINY_SPECULAR of the diffuse signal is no highlight: BIC keeps it
    over many pixels to absorb a small systematic (Mitsuba's float32 bias, a little light the caster does not
    transport), and its n is then unconstrained (a posterior that ran 10,000 steps without converging on a
    diffuse clay). The best model without S is kept instead, and left_out says why (changed in place)."""
    if "S" not in models[choice]["terms"]:
        return choice, reason
    alt = [m for m in models if "S" not in models[m]["terms"] and not outside_prior(models[m])]
    frac = specular_fraction(data, models[choice])
    if frac >= TINY_SPECULAR or not alt:
        return choice, reason
    new = min(alt, key=lambda m: models[m]["bic"])
    left_out["k_s, n"] = (f"the specular term of {choice} carried {frac:.2g} of the diffuse signal (below "
                          f"{TINY_SPECULAR:g}): it absorbed a small systematic, not a highlight, and its n was no "
                          f"measurement")
    return new, reason + f"; {new} kept since the specular term of {choice} only absorbed a bias"


def _selection(data: MaterialData, model: dict, dof: int) -> dict:
    """The chosen model with every pixel weighted by its own measured noise (data: var is the likelihood's):
    its noise-only chi-square, which is the material's reduced_chi2_noise_only (can Phong reproduce the pixels
    within their noise at all?), and its optimum. The fit's own optimum, with the pooled weights, leaves residuals
    far above an exact pixel's noise where the noise is very uneven, which say nothing about Phong:
    conductor_copper_directional's Phong-exact floor (a few noisy pixels among exact ones) read 1765 there, 0.008
    here; it is kept as reduced_chi2_noise_only_at_optimum."""
    _, _, image = model_image(data, model["thetas"], 10.0 ** model["u"] if "S" in model["terms"] else None)
    chi2 = float(np.sum((data.y - image) ** 2 / quantize_variance(data.var)))
    return {"reduced_chi2_noise_only": chi2 / dof, "chi2_noise_only": chi2,
            "selection": {"weights": "measured", "n": 10.0 ** model["u"] if "S" in model["terms"] else None,
                          "k_d": model["thetas"][:, 1].tolist(), "sigma_model": 10.0 ** model["v"],
                          "bic": model["bic"]}}


def with_posterior(result: FitResult, config: FitConfig, progress=None) -> FitResult:
    """`result` (a fit made with config.posterior False) with the posterior its own fit_material would have added:
    emcee from the same optimum on the same profile likelihood, so that a fit already made (--spp auto's last
    doubling) needs no second statistics and optimum. The flags of both are kept."""
    if result.profile is None or result.point is None:
        raise PhongvalError(f"material {result.material!r}: the fit holds no profile likelihood (made elsewhere)")
    if not config.posterior:
        return result
    t = time.perf_counter()
    thetas, u, v = result.point
    with clock.stage("posterior"):
        posterior, correlations, diagnostics = sample_posterior(result.profile, thetas, u, v, config, progress,
                                                                 result.chi2.get("interval_factor"))
    flags = {**result.diagnostics.get("flags", {}), **diagnostics.pop("flags")}
    for name, msg in flags.items():
        if name not in result.diagnostics.get("flags", {}):
            log.warning("material %r: %s: %s", result.material, name, msg)
    rest = {k: val for k, val in result.diagnostics.items() if k not in ("posterior", "flags")}
    timings = {**result.timings, "posterior_s": time.perf_counter() - t}
    return replace(result, params=result.params.with_intervals(posterior), posterior=posterior,
                   correlations=correlations,
                   diagnostics={**diagnostics, **rest, "flags": flags}, timings=timings)
