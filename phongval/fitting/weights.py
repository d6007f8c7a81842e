"""The likelihood's variance of each pixel (FitConfig.weights): what the fit weights the pixels by.

- "unlimited" (the default): the variance the model predicts at unlimited samples, a bound on the caster's own
  quadrature error of each pixel (the integrand's spread over the pixel / the caster's samples: large where a shadow
  edge crosses the pixel or a point light lies close enough for 1/d^2 to vary over it; MaterialData.caster_bound),
  plus the reference's noise as one level, its mean over the material's pixels and channels. sigma_model^2 is added by the likelihood. The pixels
  and channels are weighted as they would be with no Monte Carlo noise at all (equally, but for the edge pixels),
  so the optimum's estimand does not move with the reference's spp, and the reference's noise scales the intervals
  (fitting.sandwich) without reweighting the pixels against each other. Measured per-pixel weights 1 / (var_p + sigma_model^2) make the
  estimand of an approximate model depend on which pixels Mitsuba happens to sample noisily: where Phong departs,
  the optimum moved with spp by several of its widths (issue 16: the default scene's walls, K_D 0.319 at 64 spp
  against 0.357 at 2048; benchmarks/weights_drift.py).
- "measured": each pixel's own measured variance (the batches' estimate, its floors and the footprint terms),
  the statistically efficient weights when the model is exact, and the former default.
- "model": the variance the measured ones are regressed onto from a first fit (noise.model_variance), where the
  measured ones follow the pixels' own realisation (issue 16), else the measured ones.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .. import clock
from ..reference.noise import OWN_REALISATION_CORR, model_variance, own_realisation_correlation
from .config import FitConfig
from .data import MaterialData, model_image
from .selection import available_terms, choose_model, fit_models, sigma_bounds
from .statistics import VARIANCE_BIN, sufficient_stats

__all__ = ["WEIGHTS", "weighted", "unlimited_weighted", "model_weighted"]

WEIGHTS = ("unlimited", "measured", "model")


NOISE_OUTLIER = 100.0  # a pixel's channel whose noise exceeds this many times the material's median is an outlier


def unlimited_weighted(data: MaterialData) -> tuple[MaterialData, dict]:
    """(data, record): data with var = the bound on the caster's error + the reference's mean Monte Carlo noise over
    the material's pixels and channels (the module docstring's "unlimited"). One level for all three channels: they
    share n and sigma_model, and a level per channel would weight the channels against each other by their noise,
    which falls with spp (the default scene's blue plastic, whose misfit is 6x larger in blue than in red: its n
    read 13.46 at 4096 spp and 13.88-14.10 on the same reference with 8x its noise added, the blue channel's level
    then weighing it down). The level is rounded up to the likelihood's grid of variances (fitting.statistics.
    VARIANCE_BIN), where the statistics hold it exactly: never below the noise it stands for, so that sigma_model
    cannot take up a shortfall of it (a Phong-exact material keeps sigma_model at its floor). Without the caster's
    bound, the ceiling pixels beside the point light of reference_scenes/public/cornell_box_point.xml (1/d^2 varying
    by 30% across a pixel, the caster's 16 samples off by up to 4.6 where the level is 0.02) set the white wall's
    K_D 5.9% below rho/pi. A channel whose noise exceeds NOISE_OUTLIER times the material's median (a singular
    integrand inside the pixel: a point light touching the surface, a caustic; spp-invariant in expectation, as both
    fall as 1/spp) keeps its own noise instead of the level, and is left out of the level's mean: four such pixels
    of extreme/light_touching.xml, with 1e4 times the others' noise, had raised the level 1e4-fold and with it
    their own weight, and the ground's K_D read 0.120 for rho/pi = 0.159."""
    mc = data.mc_var
    outlier = mc > NOISE_OUTLIER * float(np.median(mc))
    mean = max(float(mc[~outlier].mean()) if (~outlier).any() else float(mc.mean()), 1e-300)
    level = math.exp(VARIANCE_BIN * math.ceil(math.log(mean) / VARIANCE_BIN))
    return replace(data, weight_var=data.caster_bound + np.where(outlier, mc, level)), {
        "variance": "unlimited", "reference_noise_level": [level] * 3, "reference_noise_mean": mean,
        "noise_outliers": int(outlier.sum())}


def model_weighted(data: MaterialData, config: FitConfig) -> tuple[MaterialData, dict]:
    """(data, record): data with var replaced by noise.model_variance of the optimum fitted with the measured
    variances, when those follow the pixels' own realisation (noise.own_realisation_correlation above
    OWN_REALISATION_CORR: weights 1 / var_p then bias K low; noise.py, tests/test_weights.py), else data itself."""
    with clock.stage("statistics"):
        stats = sufficient_stats(data)
    s_bounds = sigma_bounds(data)
    available, left_out = available_terms(data, stats, s_bounds)
    models = fit_models(data, stats, available, s_bounds, config)
    best = models[choose_model(models, available, left_out)[0]]
    _, _, model = model_image(data, best["thetas"], 10.0 ** best["u"] if "S" in best["terms"] else None)
    # the regression sees the measured noise; the footprint of shadow edges inside a pixel is added back per pixel
    foot = data.footprint if data.footprint is not None else np.zeros_like(data.var)
    pred = model_variance(model, data.var - foot)
    r = own_realisation_correlation(data.y, model, data.var - foot, pred)
    use = r > OWN_REALISATION_CORR
    # the predicted variance is then the noise estimate as well (the noise-only chi-square, the shares): the
    # measured one follows each pixel's own realisation, which is why it was replaced
    return (replace(data, var=pred + foot, weight_var=None) if use else data), {
        "variance": "model" if use else "measured",
                                                        "own_realisation_correlation": r}


def weighted(data: MaterialData, config: FitConfig) -> tuple[MaterialData, dict]:
    """The data with the likelihood's variances of config.weights (one of WEIGHTS), and a record of them."""
    if config.weights == "unlimited":
        return unlimited_weighted(data)
    if config.weights == "model":
        return model_weighted(data, config)
    return data, {"variance": "measured"}
