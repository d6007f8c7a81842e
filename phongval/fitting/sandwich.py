"""The spread of a fit's estimate under the noise its pixels actually have, against the spread its likelihood states.

The likelihood weights pixel p of channel c by w = 1 / (var + sigma_model^2), var the variance FitConfig.weights
chooses (phongval.fitting.weights). Linearised at the optimum, with J (3P, k) the model's derivatives in the k free
parameters (K per term and channel, log10 n), the estimate's covariance is the sandwich

    C = H^-1 B H^-1,   H = J^T W J,   B = J^T W V W J,   V = v + c + sigma_model^2,

where v is the reference's Monte Carlo noise (MaterialData.mc_var), c the caster's footprint error
(MaterialData.caster_var), and sigma_model^2 Phong's misfit taken as noise; the likelihood alone states H^-1 (the
Laplace approximation). Where var is each pixel's own variance (weights "measured") C = H^-1. Where it pools the
reference's noise into one level (the default "unlimited" weights), the pixels that fix a parameter can be noisier
than that level (a highlight Mitsuba samples noisily): C_kk / H^-1_kk, the interval factor, is then above 1, and the
posterior's and Laplace intervals are scaled by its square root (posterior.widen), so the reference's noise
widens the intervals without reweighting the pixels. The part of C_kk that B's v term makes,

    share_k = (H^-1 J^T W v W J H^-1)_kk / C_kk,

is the reference noise's share of parameter k's variance, which --spp auto's rule reads: one more doubling halves
v and moves the estimate by sqrt(share / 2) of its standard deviation (phongval.pipeline.spp_auto).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .data import MaterialData
from .model import PARAM_NAMES
from .statistics import quantize_variance

__all__ = ["Sandwich", "sandwich", "parameter_names"]


def parameter_names(terms, has_s: bool) -> list[str]:
    """The free parameters of a model with these terms, in the posterior's order (without sigma_model)."""
    names = [f"{PARAM_NAMES[t]}.{c}" for t in terms for c in "rgb"]
    return names + (["log10_n"] if has_s else [])


LOG_N_STEP = 1e-3  # the finite-difference step in log10 n of S(n)'s first and second derivatives


def jacobian(data: MaterialData, thetas: np.ndarray, u: float | None, S: np.ndarray | None, terms
             ) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, J (3P, k), Q (3P, k, k)): the model's first and second derivatives in each free parameter at each
    pixel and channel (pixel-major, channels fastest). A K of channel c is its column in that channel and 0 in the
    others, and the model is linear in it; log10 n's derivatives are K_S dS/du and K_S d^2S/du^2 (u = log10 n,
    central differences of step LOG_N_STEP), and the cross derivative with K_S of channel c is dS/du there."""
    has_s = "S" in terms and u is not None and S is not None
    cols = {"A": np.broadcast_to(data.A, data.y.shape), "D": data.D, "S": S}
    names, columns = [], []
    for t in terms:
        if t == "S" and not has_s:
            continue
        for c, ch in enumerate("rgb"):
            names.append(f"{PARAM_NAMES[t]}.{ch}")
            columns.append(np.where(np.arange(3) == c, cols[t], 0.0).reshape(-1))
    second = {}
    if has_s:
        hi, lo = data.specular(10.0 ** (u + LOG_N_STEP)), data.specular(10.0 ** (u - LOG_N_STEP))
        s_u = (hi - lo) / (2 * LOG_N_STEP)
        s_uu = (hi - 2 * S + lo) / LOG_N_STEP ** 2
        k = len(names)
        names.append("log10_n")
        columns.append((thetas[:, 2] * s_u).reshape(-1))
        second[(k, k)] = (thetas[:, 2] * s_uu).reshape(-1)
        for c, ch in enumerate("rgb"):
            second[(names.index(f"k_s.{ch}"), k)] = np.where(np.arange(3) == c, s_u, 0.0).reshape(-1)
    J = np.stack(columns, 1) if columns else np.zeros((data.y.size, 0))
    return names, J, second


@dataclass(frozen=True)
class Sandwich:
    """The three covariances of the module docstring, (k, k) over `names`: stated = H^-1 (the likelihood's),
    actual = C, noise = C's reference-noise part. A parameter the pixels do not inform (a zero column) has 0 rows."""
    names: list
    stated: np.ndarray
    actual: np.ndarray
    noise: np.ndarray

    def factors(self) -> dict[str, float]:
        """{parameter: C_kk / H^-1_kk} (1 for an uninformed parameter)."""
        return {n: float(self.actual[i, i] / self.stated[i, i]) if self.stated[i, i] > 0 else 1.0
                for i, n in enumerate(self.names)}

    def shares(self) -> dict[str, float]:
        """{parameter: the reference noise's share of its variance, in [0, 1]} (1 for an uninformed parameter)."""
        return {n: float(min(max(self.noise[i, i] / self.actual[i, i], 0.0), 1.0)) if self.actual[i, i] > 0 else 1.0
                for i, n in enumerate(self.names)}


def sandwich(data: MaterialData, thetas: np.ndarray, u: float | None, s2: float, S: np.ndarray | None, terms,
             scales=(1.0,)) -> list[Sandwich]:
    """The Sandwich of the fit at (thetas, u, sigma_model^2 = s2) of a model with these terms, for each of `scales`:
    the reference's noise scaled by it (0.5 ** d: d more doublings of its samples), in v and in the likelihood's
    variances alike (sigma_model and the caster's footprint error kept).

    H is the Hessian of the weighted least squares at the optimum, J^T W J less sum w r d^2f (r the residual):
    where Phong departs, the residuals are large and the Gauss-Newton part alone misstates n's curvature (the
    default scene's walls: sd(n) 0.027 from J^T W J alone, 0.015 from the whole Hessian, as the posterior's
    Laplace approximation reads it). Where H is not positive definite the Gauss-Newton part stands in."""
    names, J, second = jacobian(data, thetas, u, S, terms)
    informed = np.any(J != 0.0, axis=0)
    c = data.caster_var.reshape(-1)
    mc = data.mc_var.reshape(-1)
    lik_noise = (data.lik_var - data.caster_var).reshape(-1)
    spec = thetas[:, 2] * S if S is not None and "S" in terms else 0.0
    model = thetas[:, 0] * data.A * ("A" in terms) + thetas[:, 1] * data.D + spec
    r = (data.y - model).reshape(-1)
    out = []
    k = len(names)
    idx = np.ix_(informed, informed)
    Ji = J[:, informed]
    for scale in scales:
        lik = data.lik_var.reshape(-1) if scale == 1.0 else c + lik_noise * scale
        w = 1.0 / (quantize_variance(lik) + s2)
        v = mc * scale
        gauss_newton = Ji.T @ (w[:, None] * Ji)
        curvature = np.zeros((k, k))
        for (i, j), d2 in second.items():
            curvature[i, j] = curvature[j, i] = float(np.sum(w * r * d2))
        H = gauss_newton - curvature[idx]
        try:
            np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            H = gauss_newton
        Hinv = np.linalg.pinv(H, hermitian=True)
        ww = (w * w)[:, None]
        B_noise = Ji.T @ (ww * v[:, None] * Ji)
        B = B_noise + Ji.T @ (ww * (c + s2)[:, None] * Ji)
        stated, actual, noise = (np.zeros((k, k)) for _ in range(3))
        stated[idx], actual[idx], noise[idx] = Hinv, Hinv @ B @ Hinv, Hinv @ B_noise @ Hinv
        out.append(Sandwich(names=names, stated=stated, actual=actual, noise=noise))
    return out
