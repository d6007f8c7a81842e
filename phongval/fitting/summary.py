"""What a fit reports of its optimum: the chi-square figures, the noise's share of the information, the diagnoses."""

from __future__ import annotations

import math

import numpy as np

from .data import MaterialData, model_image
from .model import N_MAX, N_MIN, PARAM_NAMES, TERMS, finite_or_none
from .sandwich import sandwich
from .statistics import quantize_variance

PREDICTED_DOUBLINGS = 6  # noise shares predicted for up to this many more doublings (64x the samples)
NOISE_VERDICT = 2.0  # noise-only reduced chi-square up to which Phong "reproduces the material within the noise"
# a specular term below this fraction of the diffuse signal absorbs a bias, not a highlight (1e-3 under the measured
# weights; with the pixels weighted equally the bright ones carry more of it: 3.1e-3 on a Phong-exact clay sphere)
TINY_SPECULAR = 5e-3


def specular_fraction(data: MaterialData, model: dict) -> float:
    """The specular term's share of a fitted model's image: sum |specular| over sum |the rest|, over the pixels and
    channels (inf where the rest is 0)."""
    _, spec, image = model_image(data, model["thetas"], 10.0 ** model["u"] if "S" in model["terms"] else None)
    rest = float(np.sum(np.abs(image - spec)))
    return float(np.sum(np.abs(spec))) / rest if rest > 0 else math.inf


def optimum_summary(data: MaterialData, best: dict, v_hi: float) -> tuple[dict, dict, list[str], dict]:
    """(optimum, chi-square figures, parameters at a prior bound, pixel sums for the invariants) of the chosen
    model. The reported chi-square figures are summed over the pixels once, from the residuals."""
    u, v, thetas = best["u"], best["v"], best["thetas"]
    has_S = "S" in best["terms"]
    S, spec, model = model_image(data, thetas, 10.0 ** u if has_S else None)
    resid = data.y - model
    var = quantize_variance(data.lik_var) + 10.0 ** (2 * v)  # the likelihood's, as the statistics hold it
    # beyond the reference's noise as its batches measure it, pixel by pixel, whatever the fit's weights
    chi2_noise = float(np.sum(resid ** 2 / quantize_variance(data.var)))
    chi2 = float(np.sum(resid ** 2 / var))
    N = 3 * data.n_pixels
    dof = max(N - best["k"], 1)
    optimum = {PARAM_NAMES[t]: (thetas[:, TERMS.index(t)] if t in best["terms"] else np.zeros(3)).tolist()
               for t in TERMS}
    optimum["n"] = 10.0 ** u if has_S else None
    optimum["sigma_model"] = 10.0 ** v
    figures = {"chi2": chi2, "dof": dof, "reduced_chi2": chi2 / dof, "chi2_noise_only": chi2_noise,
               "reduced_chi2_noise_only": chi2_noise / dof, "reduced_chi2_noise_only_at_optimum": chi2_noise / dof,
               "aic": best["aic"], "bic": best["bic"],
               "neg_loglike": best["neg_loglike"],
               # the reference's Monte Carlo noise and signal levels (RMS over pixels and channels of its sigma_p,
               # without the footprint terms, which do not fall with spp, and of y): with sigma_model, where
               # Mitsuba's error per pixel, falling as 1/sqrt(spp), meets Phong's misfit
               "noise_rms": float(np.sqrt(np.mean(np.maximum(data.var - (0.0 if data.footprint is None
                                                                         else data.footprint), 0.0)))),
               "signal_rms": float(np.sqrt(np.mean(data.y ** 2)))}
    # the shares now, and what further doublings of the reference's samples would make of them (the noise halving
    # each time, sigma_model kept): --spp auto renders straight to the doubling its rule predicts
    sws = sandwich(data, thetas, u if has_S else None, 10.0 ** (2 * v), S, best["terms"],
                   [0.5 ** d for d in range(PREDICTED_DOUBLINGS + 1)])
    shares = [{k: sw.shares()[p] for k, p in SHARE_PARAMS.items() if p in sw.names} for sw in sws]
    figures["noise_share"], figures["noise_share_by_doubling"] = shares[0], shares[1:]
    # the variance of each estimate over the one the likelihood states (fitting.sandwich): the posterior's and the
    # Laplace intervals are scaled by its square root
    figures["interval_factor"] = sws[0].factors()
    at_bound = []
    if has_S and min(abs(u - math.log10(N_MIN)), abs(u - math.log10(N_MAX))) < 1e-3:
        at_bound.append("n")
    if abs(v - v_hi) < 1e-3:
        at_bound.append("sigma_model")
    diffuse = float(np.sum(np.abs(model - spec)))
    pixels = {"chi2": chi2, "S": S, "neg_loglike": 0.5 * (chi2 + float(np.sum(np.log(var)))), "var": var,
              "specular_fraction": float(np.sum(np.abs(spec))) / diffuse if diffuse > 0 else math.inf}
    return optimum, figures, at_bound, pixels


def within_noise(fit) -> bool:
    """Phong reproduces the material within the reference's noise: the noise-only reduced chi-square of its fit is
    at most NOISE_VERDICT (the departure, if any, is not resolved by these pixels)."""
    return float(fit.chi2["reduced_chi2_noise_only"]) <= NOISE_VERDICT


SHARE_PARAMS = {"k_d.g": "k_d.g", "k_s.g": "k_s.g", "n": "log10_n"}  # the shares reported: K_D, K_S (green), n


def noise_shares(data: MaterialData, thetas: np.ndarray, u: float | None, s2: float, S: np.ndarray | None, terms,
                 scales=(1.0,)) -> list[dict[str, float]]:
    """The reference noise's share of the variance of K_D, K_S (green) and n, in [0, 1], of the fit at (thetas, u,
    s2 = sigma_model^2) of a model with these terms (fitting.sandwich), at each of `scales` (the reference's noise
    scaled by it: 0.5 ** d, d more doublings). One more doubling halves the noise, which moves a parameter by
    sqrt(share / 2) of its standard deviation (--spp auto's rule). Under the measured weights and with one
    parameter, it is the mean over the pixels of v_p / (var_p + sigma_model^2) weighted by how much each pixel
    tells of the parameter: a small pixel-average share can hide a noise-limited K_S and n."""
    out = []
    for sw in sandwich(data, thetas, u, s2, S, terms, scales):
        shares = sw.shares()
        out.append({k: shares[p] for k, p in SHARE_PARAMS.items() if p in shares})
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
