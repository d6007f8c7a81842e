"""A material page's verdict in words: does Phong reproduce the material within the noise, where does it depart,
and what a reader should check before trusting the numbers."""

from __future__ import annotations

import math

import numpy as np

from ..fitting.family import family_sentences
from ..fitting.summary import NOISE_VERDICT
from .tables import family_table, sigma_model_upper_limit

MIN_BIN_FRACTION = 0.02  # an angle bin speaks for the verdict when it holds at least this share of the pixels
LOW_CHI2 = 0.5  # a noise-only reduced chi-square below this says the stated noise is too large (1 is exact)
CONDUCTORS = ("conductor", "roughconductor")
CONDUCTOR_K_D = 1e-3  # a diffuse term above this on a conductor is flagged


def anomalies(fit, context: dict | None = None) -> list[str]:
    """What in a fit a reader should check before trusting its numbers, in words (empty when nothing)."""
    d, p = fit.diagnostics, fit.params
    out = []
    if d.get("at_bound"):
        out.append("a parameter at the edge of its prior range")
    if d.get("converged") is False:
        out.append("posterior not converged")
    if d.get("not_identifiable"):
        out.append("not identifiable: " + str(d["not_identifiable"]))
    k_d = float(max(p.k_d))
    textured = bool((getattr(fit, "extra", None) or {}).get("k_d_texture"))  # K_D scales a texture: not an albedo
    if k_d > 1.02 / math.pi and not textured:  # a diffuse albedo pi K_D above 1 (2% for noise): more light out than in
        out.append(f"K_D = {k_d:.4g} above 1/pi: a diffuse albedo above 1")
    if p.n is not None and max(p.k_s) > 0:
        # the lobe's albedo at normal incidence, K_S int (V.R)^n / cos(theta_i) cos(theta_o) dw ~ K_S 2 pi / (n + 1)
        spec = float(max(p.k_s)) * 2 * math.pi / (p.n + 1)
        if spec > 1.02:
            out.append(f"specular lobe albedo K_S 2pi/(n+1) = {spec:.3g} above 1: K_S is not a reflectance here")
    if p.n is not None and p.n < 1 and max(p.k_s) > 0:
        out.append(f"n = {p.n:.3g} below 1: a lobe broader than the cosine, which stands in for something else "
                   f"(often light the caster does not transport)")
    chi = (fit.chi2 or {}).get("reduced_chi2_noise_only")
    if chi is not None and chi < LOW_CHI2:
        out.append(f"noise-only reduced chi-square {chi:.3g}, far below 1: the reference's noise is overestimated "
                   f"here, so the intervals are too wide and \"within the noise\" says little")
    departs = chi is not None and chi > NOISE_VERDICT  # within the noise, sigma_model at its floor is the answer
    hi = sigma_model_upper_limit(fit) if departs else None
    if hi is not None:
        out.append(f"sigma_model at its prior floor ({p.sigma_model:.3g}, below its own 68% interval): only an upper "
                   f"limit, sigma_model < {hi:.3g} (95%)")
    ctx = context or {}
    if ctx.get("bsdf") in CONDUCTORS and float(max(p.k_d)) > CONDUCTOR_K_D:
        out.append(f"K_D = {float(max(p.k_d)):.3g} on a conductor, which has no diffuse term: it stands in for "
                   f"what the lobe misses")
    exact = ctx.get("exact_k_d")
    if exact is not None and ctx.get("bsdf") == "diffuse":
        e = np.broadcast_to(np.asarray(exact, float), (3,))
        ratio = float(np.asarray(p.k_d, float)[1] / e[1]) if e[1] > 0 else 0.0
        if ratio > 1.02:
            out.append(f"the fitted K_D (green) is {ratio:.3g}x the BSDF's own rho/pi: a diffuse albedo above the "
                       f"material's, light the caster does not transport")
    deg = d.get("degeneracy")
    if deg:
        out.append(degeneracy_sentence(deg))
    pairs = correlated_pairs(getattr(fit, "correlations", None) or {}, skip_ambient_diffuse=bool(deg))
    if pairs:
        out.append("posterior correlation above " + f"{CORRELATED:g} between " + "; ".join(
            f"{a} and {b} ({r:+.3f})" for a, b, r in pairs) + ": the data fix a combination of each pair, not each "
            "alone; read their intervals together (the corner plot)")
    left = ctx.get("correspondence", {}).get("mismatched_pixels", 0)
    if left:
        out.append(f"{left} pixels left out where Mitsuba and the caster disagree")
    return out


CORRELATED = 0.95  # a pair of posterior parameters correlated beyond this is named in the warnings


def correlated_pairs(correlations: dict, skip_ambient_diffuse: bool = False) -> list[tuple[str, str, float]]:
    """(name, name, r) of every pair in the posterior's correlation matrix with |r| > CORRELATED, in the matrix's
    order; skip_ambient_diffuse leaves out K_A and K_D of the same channel (diagnostics.degeneracy names them)."""
    names, matrix = correlations.get("names") or [], correlations.get("matrix") or []
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            r = matrix[i][j] if i < len(matrix) and j < len(matrix[i]) else None
            if r is None or abs(r) <= CORRELATED:
                continue
            (ta, _, ca), (tb, _, cb) = names[i].partition("."), names[j].partition(".")
            if skip_ambient_diffuse and {ta, tb} == {"k_a", "k_d"} and ca == cb:
                continue
            out.append((names[i], names[j], float(r)))
    return out


def degeneracy_sentence(deg: dict) -> str:
    """The warning for diagnostics.degeneracy (phongval.fitting.degeneracy): K_A and K_D predict the same image.
    Every model has A or D, so model_keeps names one term or both."""
    cos = max(abs(c) for c in deg["cosine"] if c is not None)
    why = (f"the ambient and diffuse terms predict nearly the same image over this material's pixels (cosine "
           f"{cos:.4f} between their columns: N.L varies little across it under this light)")
    if len(deg["model_keeps"]) == 2:
        return (f"K_A and K_D are degenerate: {why}, so the data fix K_A I_AL + K_D N.L, not each term; each alone is "
                f"{deg['uncertainty_factor']:.3g}x less certain than with the other known")
    kept = deg["model_keeps"][0]
    dropped = "K_D" if kept == "A" else "K_A"
    return (f"{dropped} = 0 is not the material's answer: {why}, so the scene cannot separate them and the model "
            f"choice kept {kept} alone")


def _worst_bin(dep, n_pixels: int):
    """(relative RMS, angle, lo, hi, light) of the theta_o or theta_i bin (the view and incidence angles a reader
    thinks in) with the largest relative RMS residual among bins holding at least MIN_BIN_FRACTION of the pixels;
    None when no bin qualifies."""
    best = None
    for light, per in dep.angles.items():
        for key in ("theta_o", "theta_i"):
            b = per[key]
            for j, (count, rel) in enumerate(zip(b["count"], b["rel_rms"])):
                if rel is None or count < max(1, MIN_BIN_FRACTION * n_pixels):
                    continue
                if best is None or rel > best[0]:
                    best = (rel, key, b["edges_deg"][j], b["edges_deg"][j + 1], light)
    return best


def split_sentence(split: dict) -> str:
    """The exact split's headline: how much of the departure is the Phong lobe and how much the caster's transport."""
    m, t, total = split["material"], split["transport"], split["total"]
    if not (0 <= m["share"] <= 1 and 0 <= t["share"] <= 1):
        # the parts are each larger than the whole and cancel: the fit put transport into the parameters
        return (f"Mitsuba rendering the fitted Phong is far from the reference (RMS {m['rms']:.3g}, against the "
                f"caster's total residual {total['rms']:.3g}): the caster's fit has absorbed light transport into "
                f"its parameters (K_D and K_A stand in for interreflection), which Mitsuba's full transport then "
                f"adds again. The parts ({100 * m['share']:.0f}% lobe, {100 * t['share']:.0f}% transport) cancel "
                f"and do not apportion this departure.")
    noise = " (the material part is within its noise)" if m["rms"] <= 1.5 * m["noise_rms"] else ""
    return (f"Of this material's departure (RMS {total['rms']:.3g}), {100 * m['share']:.0f}% is the Phong "
            f"lobe (Mitsuba rendering the fitted Phong against the reference, RMS {m['rms']:.3g}){noise} and "
            f"{100 * t['share']:.0f}% is the caster's light transport (RMS {t['rms']:.3g}).")


def verdict(fit, dep, context: dict | None = None) -> list[str]:
    """The page's opening sentences: who departs (context["culprit"], phongval.analysis.culprit: the material, the
    light transport, both, or nothing beyond the noise), where the scene fit departs most and by how much; the exact
    split when it was rendered; the equal-error crossover against Mitsuba (context["spp_sentence"],
    phongval.analysis.spp). What needs checking (`anomalies`) is not here: the page shows it first, above."""
    chi = fit.chi2["reduced_chi2_noise_only"]
    out = []
    culprit = (context or {}).get("culprit")  # phongval.analysis.culprit: who departs, the first claim
    if culprit is not None:
        out.append(culprit.sentence)
        worst = None if culprit.culprit == "none" else _worst_bin(dep, fit.n_pixels)
        if worst is not None:
            rel, key, lo, hi, light = worst
            out.append(f"The scene fit ({fit.model}) departs most at {key} {lo:.0f}-{hi:.0f} degrees (light {light}): "
                       f"{100 * rel:.3g}% RMS of the signal there, over its {fit.n_pixels} pixels.")
    elif chi <= NOISE_VERDICT:
        out.append(f"Phong ({fit.model}) reproduces this material within the reference noise: the noise-only reduced "
                   f"chi-square is {chi:.3g} (1 is noise alone).")
    else:
        worst = _worst_bin(dep, fit.n_pixels)
        text = (f"Phong ({fit.model}) departs from this material beyond the reference noise: the noise-only reduced "
                f"chi-square is {chi:.4g}, and the residual is {100 * dep.metrics['smape'] / 2:.2g}% of the signal "
                f"(SMAPE / 2) over its {fit.n_pixels} pixels.")
        if worst is not None:
            rel, key, lo, hi, light = worst
            text += (f" It departs most at {key} {lo:.0f}-{hi:.0f} degrees (light {light}): {100 * rel:.3g}% RMS of "
                     f"the signal there.")
        out.append(text)
    bad = dep.metrics.get("nonfinite_pixels", 0)
    if bad:
        out.append(f"{bad} of the material's pixels are NaN or infinite in the reference or the Phong image: they "
                   f"are left out of every metric.")
    le = (context or {}).get("lighting_error")
    if le:
        out.append(f"The caster's light model ({le['env_lights']} sampled environment regions) departs from Mitsuba's "
                   f"lighting by {100 * le['excess']:.2g}% RMS beyond the noise ({100 * le['rms']:.2g}% measured, "
                   f"{100 * le['noise']:.2g}% noise), on a white Lambertian copy of the scene: residuals of that "
                   f"size are the light model's, not Phong's.")
    out += family_sentences(family_table(fit))
    out += list((context or {}).get("lobe_sentences", []))
    if (context or {}).get("split"):
        out.append(split_sentence(context["split"]))
    if (context or {}).get("transport_fit"):
        out.append(context["transport_fit"]["sentence"])
    if (context or {}).get("spp_sentence"):
        out.append(context["spp_sentence"])
    return out
