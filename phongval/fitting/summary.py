"""What a fit reports of its optimum: the chi-square figures, the noise's share of the information, the diagnoses."""

from __future__ import annotations

import math

import numpy as np

from .data import MaterialData, model_image
from .model import N_MAX, N_MIN, PARAM_NAMES, TERMS, finite_or_none
from .statistics import quantize_variance

TINY_SPECULAR = 1e-3  # a specular term below this fraction of the diffuse signal absorbs a bias, not a highlight


def optimum_summary(data: MaterialData, best: dict, v_hi: float) -> tuple[dict, dict, list[str], dict]:
    """(optimum, chi-square figures, parameters at a prior bound, pixel sums for the invariants) of the chosen
    model. The reported chi-square figures are summed over the pixels once, from the residuals."""
    u, v, thetas = best["u"], best["v"], best["thetas"]
    has_S = "S" in best["terms"]
    S, spec, model = model_image(data, thetas, 10.0 ** u if has_S else None)
    resid = data.y - model
    varq = quantize_variance(data.var)
    var = varq + 10.0 ** (2 * v)
    chi2_noise = float(np.sum(resid ** 2 / varq))
    chi2 = float(np.sum(resid ** 2 / var))
    N = 3 * data.n_pixels
    dof = max(N - best["k"], 1)
    optimum = {PARAM_NAMES[t]: (thetas[:, TERMS.index(t)] if t in best["terms"] else np.zeros(3)).tolist()
               for t in TERMS}
    optimum["n"] = 10.0 ** u if has_S else None
    optimum["sigma_model"] = 10.0 ** v
    figures = {"chi2": chi2, "dof": dof, "reduced_chi2": chi2 / dof, "chi2_noise_only": chi2_noise,
               "reduced_chi2_noise_only": chi2_noise / dof, "aic": best["aic"], "bic": best["bic"],
               "neg_loglike": best["neg_loglike"],
               # the reference's Monte Carlo noise and signal levels (RMS over pixels and channels of its sigma_p,
               # without the footprint terms, which do not fall with spp, and of y): with sigma_model, where
               # Mitsuba's error per pixel, falling as 1/sqrt(spp), meets Phong's misfit
               "noise_rms": float(np.sqrt(np.mean(data.var - (0.0 if data.footprint is None else data.footprint)))),
               "signal_rms": float(np.sqrt(np.mean(data.y ** 2))),
               "noise_share": noise_shares(data, thetas, u if has_S else None, 10.0 ** (2 * v), S)}
    at_bound = []
    if has_S and min(abs(u - math.log10(N_MIN)), abs(u - math.log10(N_MAX))) < 1e-3:
        at_bound.append("n")
    if abs(v - v_hi) < 1e-3:
        at_bound.append("sigma_model")
    diffuse = float(np.sum(np.abs(model - spec)))
    pixels = {"chi2": chi2, "S": S, "neg_loglike": 0.5 * (chi2 + float(np.sum(np.log(var)))), "var": var,
              "specular_fraction": float(np.sum(np.abs(spec))) / diffuse if diffuse > 0 else math.inf}
    return optimum, figures, at_bound, pixels


def noise_shares(data: MaterialData, thetas: np.ndarray, u: float | None, s2: float, S: np.ndarray | None
                 ) -> dict[str, float]:
    """The reference noise's share of the fit's information on K_D, K_S (green) and n: with weights w_p = 1 /
    (var_p + sigma_model^2) and J_p the model's derivative in the parameter at pixel p, sum w_p^2 var_p J_p^2 /
    sum w_p J_p^2, the mean over the pixels of var_p / (var_p + sigma_model^2) weighted by how much each pixel tells
    of that parameter (w_p J_p^2). The pixel average (1 / the noise-only reduced chi-square) can be small while the
    pixels that fix K_S and n (a highlight Mitsuba samples noisily) are still noise-limited, and there the fit's
    answer still moves with spp; n's derivative is taken by a relative step of 1e-4 in S(n)."""
    var = quantize_variance(data.var)
    w = 1.0 / (var + s2)
    cols = {"k_d.g": np.where(np.arange(3) == 1, data.D, 0.0)}
    if u is not None and S is not None:
        n = 10.0 ** u
        cols["k_s.g"] = np.where(np.arange(3) == 1, S, 0.0)
        cols["n"] = thetas[:, 2] * (data.specular(n * (1 + 1e-4)) - S) / (1e-4 * n)
    out = {}
    for k, J in cols.items():
        info = float(np.sum(w * J ** 2))
        out[k] = float(np.sum(w ** 2 * var * J ** 2)) / info if info > 0 else 1.0
    return out


def fit_notes(data: MaterialData, best: dict, at_bound: list[str], pixels: dict) -> dict:
    """The diagnoses that qualify the numbers: parameters at a prior bound, an unresolved lobe, a specular term
    that only absorbs a bias."""
    notes: dict = {"at_bound": at_bound}
    unresolved = unresolved_lobe(data)
    if unresolved:
        notes["not_identifiable"] = unresolved
    if at_bound:
        notes["at_bound_reason"] = (f"{', '.join(at_bound)} at the edge of its prior range: the data push it "
                                    f"there, so its value and interval are not a measurement")
    if "S" in best["terms"]:
        frac = pixels["specular_fraction"]
        notes["specular_fraction"] = finite_or_none(frac)
        if frac < TINY_SPECULAR:
            notes["specular_absorbs_bias"] = (
                f"the specular term is {frac:.2g} of the diffuse signal (below {TINY_SPECULAR:g}): BIC kept it to "
                f"absorb a small systematic (such as Mitsuba's float32 bias), not a highlight")
    return notes


def unresolved_lobe(data: MaterialData) -> str:
    """'' when the caster's samples resolve the highlight the material's BSDF implies, else why not.

    Within a pixel, h = 1 - V.R ranges over [h_lo, h_hi] across its samples; with s samples a stratum spans about
    (h_hi - h_lo) / sqrt(s), and (V.R)^n = exp(-n h) changes by a factor exp(n dh) across it. Where the lobe of the
    BSDF's n (n_bsdf) is present (h_lo < 1 / n) and that factor exceeds e, the samples alias the highlight: the
    fitted K_S and n then describe the sampling, not the material."""
    n = data.n_bsdf
    if n is None or len(data.spix) == 0:
        return ""
    worst = 0.0
    for li in range(data.h.shape[1]):
        col = data.h[:, li]  # inf where the light does not contribute
        ok = np.isfinite(col)
        if not ok.any():
            continue
        pix, v = data.spix[ok], col[ok]
        lo = np.full(data.n_pixels, np.inf)
        hi = np.full(data.n_pixels, -np.inf)
        np.minimum.at(lo, pix, v)
        np.maximum.at(hi, pix, v)
        seen = np.isfinite(lo)
        dh = np.where(seen, (hi - lo) / np.sqrt(data.samples), 0.0)
        # the lobe may lie in the pixel if h dips below 1/n there: the samples' lowest h less one stratum's spread
        lit = seen & (lo - dh < 1.0 / n)
        if lit.any():
            worst = max(worst, float(np.max(n * dh[lit])))
    if worst <= 1.0:
        return ""
    k = float(np.sqrt(np.median(data.samples)))
    return (f"the highlight of this material's BSDF (n ~ {n:.3g}) is narrower than the caster's samples "
            f"(n dh = {worst:.3g} per stratum at ~{k:.0f}x{k:.0f} samples per pixel, must be <= 1): K_S and n are not "
            f"identifiable at this sampling; use --supersample auto or a larger k")
