"""The likelihood's pixel variances predicted by the model, where the measured ones follow each pixel's own realisation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import clock
from ..reference.noise import OWN_REALISATION_CORR, model_variance, own_realisation_correlation
from .config import FitConfig
from .data import MaterialData, model_image
from .selection import available_terms, choose_model, fit_models, sigma_bounds
from .statistics import sufficient_stats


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
    return (replace(data, var=pred + foot) if use else data), {"variance": "model" if use else "measured",
                                                        "own_realisation_correlation": r}
