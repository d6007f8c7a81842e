"""Fitting the seed's Phong parameters to a physical reference, with honest uncertainty.

One concept per module, in the order the data flow through them:

- `model`: the seed's terms, the nested models (D, A+D, D+S, A+D+S, A) and the prior box;
- `data`: `MaterialData`, one material's pixels, the reference there and the caster's basis terms;
- `statistics`: `SufficientStats`, per (variance bin, channel) sums that make a likelihood evaluation O(bins);
- `nnls`: the exact non-negative least squares of the linear K's (every active set);
- `optimum`: the profile likelihood over (log10 n, log10 sigma_model) and its nlopt optimum;
- `selection`: the terms the data can support and the BIC choice among the nested models;
- `invariants`: the checks every fit runs at its optimum;
- `posterior`: emcee, ArviZ's diagnostics, the Laplace approximation;
- `weights`: model-predicted pixel variances where the measured ones follow each pixel's realisation;
- `summary`: the chi-square figures, the noise's share of the information, the diagnoses;
- `params`: `FittedPhong`, the fitted parameters as one typed value (to PhongParams, to the plugin, to JSON);
- `fit`: `fit_material` and `FitResult`, which compose the above;
- `family` and `transport`: the model family on the scene's pixels, and Phong's fit under Mitsuba's transport.

The names below are the package's public fitting API; each is defined in the module named above.
"""

from .config import FitConfig
from .data import MaterialData, material_data, material_variance
from .fit import FitResult, fit_material, with_posterior
from .invariants import CHI2_INVARIANT_TOL, GRAM_TOL
from .model import K_MAX, MIN_PIXELS, MODELS, N_MAX, N_MIN
from .optimum import ProfileLikelihood, ProfileOptimum, profile_optimum
from .params import FittedPhong, Interval
from .posterior import CHUNK, RHAT_MAX, LogPosterior, laplace_widths
from .selection import SIGMA_MODEL_FLOOR, outside_prior
from .statistics import VARIANCE_BIN, SufficientStats, quantize_variance, sufficient_stats
from .summary import noise_shares
from .weights import model_weighted

__all__ = ["MaterialData", "material_data", "material_variance", "SufficientStats", "sufficient_stats",
           "quantize_variance", "FitConfig", "FitResult", "fit_material", "ProfileLikelihood", "ProfileOptimum",
           "LogPosterior", "profile_optimum", "N_MIN", "N_MAX", "K_MAX", "outside_prior", "VARIANCE_BIN", "MODELS",
           "MIN_PIXELS", "CHUNK", "RHAT_MAX", "CHI2_INVARIANT_TOL", "GRAM_TOL", "laplace_widths", "with_posterior",
           "SIGMA_MODEL_FLOOR", "noise_shares", "model_weighted", "FittedPhong", "Interval"]
