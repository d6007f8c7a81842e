"""Who departs: the material, the caster's light transport, or both -- the verdict's first claim, with its numbers.

A scene fit can depart from the reference for two reasons that look alike in an image: the BSDF is not a Phong lobe
(the material departs), or the caster's light transport is not Mitsuba's (one bounce against a path tracer's
interreflection, area lights as patches, an environment as directions), which the fit absorbs into K_A, K_D and a
spurious lobe. What decides, in order:

1. the fit is within the reference noise: nothing departs (unless a Lambertian's K_D is not rho/pi: then the fit
   matched the image only by absorbing the transport, case 3);
2. the exact split (`--split`: Mitsuba renders the fitted Phong) measured both parts: a share of at least
   SPLIT_SHARE names that part, else both; parts that cancel (each larger than the whole) mean the fit absorbed
   transport into its parameters;
3. a Lambertian BSDF is Phong-exact in BSDF space (K_D = rho/pi, no lobe): the light transport departs;
4. the intrinsic fit (the best classic Phong in BSDF space; phongval.bsdf.intrinsic) leaves at most
   INTRINSIC_EXACT RMS of the BSDF within 70 degrees of the normal (where a scene's pixels mostly look; the
   whole-hemisphere metric is dominated by grazing growth): the transport departs, else the
   material (and both when the environment's lighting error, measured on a white Lambertian copy, exceeds the
   noise by as much as the scene fit departs);
5. neither measured (no BSDF-space view of this BSDF): undetermined, and the sentence says what would tell.

Where the transport departs, `take` holds the Phong parameters a user should take for the material: the exact ones
of a Lambertian BSDF, or the intrinsic fit's; the scene fit's absorbed the transport.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CULPRITS", "INTRINSIC_EXACT", "SPLIT_SHARE", "Culprit", "culprit_of"]

CULPRITS = ("none", "material", "transport", "both", "undetermined")
SPLIT_SHARE = 2.0 / 3.0  # the exact split's share at which one part is the culprit (else both)
# the intrinsic fit's relative RMS within 70 degrees of the normal up to which a BSDF is "nearly Phong"; the bundled
# rough plastic reads 0.60 there
INTRINSIC_EXACT = 0.05


@dataclass(frozen=True)
class Culprit:
    """culprit: one of CULPRITS; decided_by: what decided (module docstring); sentence: the verdict's first one;
    numbers: the figures it quotes; take: the Phong parameters to take for the material where the scene fit absorbed
    the transport ({k_d, k_s, n, source}), else None."""
    culprit: str
    decided_by: str
    sentence: str
    numbers: dict
    take: dict | None = None

    def to_dict(self) -> dict:
        return {"culprit": self.culprit, "decided_by": self.decided_by, "sentence": self.sentence,
                "numbers": self.numbers, "take": self.take}


def _fmt3(v) -> str:
    v = np.atleast_1d(np.asarray(v, float))
    return f"{v[0]:.4g}" if np.allclose(v, v[0], rtol=1e-9, atol=0) else "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


K_D_OFF = 0.02  # a Lambertian's fitted K_D this far (relative) from rho/pi, and beyond 2 posterior sd, is not its own


def _k_d_off(fit, exact_k_d) -> bool:
    """The fitted K_D (green) differs from the exact one by more than K_D_OFF and two posterior sd. A model without
    the diffuse term (A: under a constant unoccluded sky the two terms predict the same image) is judged by its
    K_A, which the units table sets equal to K_D for a diffuse material."""
    e = float(np.broadcast_to(np.asarray(exact_k_d, float), (3,))[1])
    term = "k_d" if "D" in fit.model else "k_a"
    k = float(np.asarray(getattr(fit.params, term), float)[1])
    sd = float(((fit.posterior or {}).get(f"{term}.g") or {}).get("std") or 0.0)
    return e > 0 and abs(k - e) > max(K_D_OFF * e, 2 * sd)


def _scene_departure(fit, dep) -> tuple[str, dict]:
    chi = float(fit.chi2["reduced_chi2_noise_only"])
    part = 100 * dep.metrics["smape"] / 2
    return (f"the scene fit leaves {part:.2g}% of the signal (SMAPE / 2; noise-only reduced chi-square {chi:.4g})",
            {"residual_fraction": part / 100, "reduced_chi2_noise_only": chi})


def culprit_of(fit, dep, *, within_noise: bool, lambertian: bool, exact_k_d=None, textured: bool = False,
               lobe: dict | None = None, split: dict | None = None, lighting_error: dict | None = None) -> Culprit:
    """The culprit of a material's departure (module docstring). fit: its FitResult; dep: its Departure;
    within_noise: fitting.summary.within_noise(fit); lambertian: its BSDF is a diffuse one, whose exact K_D is
    exact_k_d (rho/pi, or the texture's scale 1/pi when textured; a number or r, g, b); lobe: the BSDF-space record
    (phongval.pipeline.bsdf_view) or None; split: the exact split or None; lighting_error: the scene's or None."""
    model = fit.model
    absorbed_k_d = lambertian and exact_k_d is not None and _k_d_off(fit, exact_k_d)
    if within_noise and not absorbed_k_d:
        chi = float(fit.chi2["reduced_chi2_noise_only"])
        return Culprit("none", "noise", f"Phong ({model}) reproduces this material within the reference noise: the "
                       f"noise-only reduced chi-square is {chi:.3g} (1 is noise alone).",
                       {"reduced_chi2_noise_only": chi})
    scene_words, numbers = _scene_departure(fit, dep)
    if split and not within_noise:
        m, t = split["material"]["share"], split["transport"]["share"]
        numbers = {**numbers, "split_material_share": m, "split_transport_share": t}
        if not (0 <= m <= 1 and 0 <= t <= 1):
            return Culprit("transport", "split", f"The caster's light transport departs: the exact split's parts "
                           f"cancel ({100 * m:.0f}% lobe, {100 * t:.0f}% transport), so the scene fit has absorbed "
                           f"transport into its parameters; {scene_words}.", numbers)
        which = "material" if m >= SPLIT_SHARE else "transport" if t >= SPLIT_SHARE else "both"
        lead = {"material": "The material departs from Phong", "transport": "The caster's light transport departs",
                "both": "Both the material and the caster's light transport depart"}[which]
        return Culprit(which, "split", f"{lead}: of the departure, the exact split gives {100 * m:.0f}% to the "
                       f"Phong lobe and {100 * t:.0f}% to the light transport; {scene_words}.", numbers)
    if lambertian and exact_k_d is not None:
        exact = np.broadcast_to(np.asarray(exact_k_d, float), (3,))
        name = "K_D(x) = T(x)/pi" if textured else f"K_D = rho/pi = {_fmt3(exact)}"
        what = f"{name}: the texture's scale 1/pi" if textured else name
        ratio = float(fit.params.k_d[1] / exact[1]) if exact[1] > 0 else math.nan
        terms = str(getattr(fit, "model", "A+D")).split("+")
        parts = [t for t, has in (("K_A", "A" in terms), ("K_D", "D" in terms),
                                  ("a K_S lobe", fit.params.n is not None and max(fit.params.k_s) > 0)) if has]
        parts = parts or ["K_A", "K_D"]
        absorbed = (", ".join(parts[:-1]) + " and " if len(parts) > 1 else "") + parts[-1] + (
            " absorbs" if len(parts) == 1 else " absorb")
        numbers = {**numbers, "exact_k_d": exact.tolist(), "scene_fit_k_d_ratio": ratio}
        take = {"k_d": exact.tolist(), "k_s": [0.0, 0.0, 0.0], "n": None,
                "source": "exact for a Lambertian BSDF" + (" (the K_D texture's scale)" if textured else "")}
        k_d_words = (f"its K_D is {ratio:.3g}x the exact one" if "D" in terms else
                     "its K_D is left out, not measured as 0: " + str((getattr(fit, "left_out", None) or {}).get(
                         "k_d", "the model choice kept no diffuse term")))
        how = (f"the scene fit matches the image within the reference noise (noise-only reduced chi-square "
               f"{numbers['reduced_chi2_noise_only']:.3g}) only because its {absorbed} it" if within_noise
               else f"{scene_words}, which the fit's {absorbed}")
        return Culprit("transport", "lambertian", f"Phong is exact for this material (a Lambertian BSDF: {what}); "
                       f"the caster's light transport departs: {how} ({k_d_words}). Take "
                       f"{name} for the material; the scene fit's values stand in for the missing transport.",
                       numbers, take)
    intrinsic = ((lobe or {}).get("intrinsic") or {}).get("phong")
    if intrinsic and intrinsic.get("nongrazing_relative_rms") is not None:
        r = float(intrinsic["nongrazing_relative_rms"])
        numbers = {**numbers, "intrinsic_relative_rms": r}
        if r <= INTRINSIC_EXACT:
            take = {"k_d": list(intrinsic["k_d"]), "k_s": list(intrinsic["k_s"]), "n": intrinsic["n"],
                    "source": "the intrinsic fit (classic Phong fitted to the BSDF in BSDF space)"}
            return Culprit("transport", "intrinsic fit", f"The material is nearly Phong (the best classic Phong in "
                           f"BSDF space leaves {100 * r:.2g}% RMS of the BSDF within 70 degrees of the normal); the "
                           f"caster's light transport departs: {scene_words}. Take the intrinsic fit (K_D "
                           f"{_fmt3(take['k_d'])}, K_S {_fmt3(take['k_s'])}, n {take['n']:.4g}) for the material.",
                           numbers, take)
        excess = float((lighting_error or {}).get("excess") or 0.0)
        if excess > 0 and excess >= 0.5 * numbers["residual_fraction"]:
            numbers = {**numbers, "lighting_error_excess": excess}
            return Culprit("both", "intrinsic fit", f"Both depart: the best classic Phong in BSDF space leaves "
                           f"{100 * r:.2g}% RMS of the BSDF within 70 degrees of the normal, and the caster's "
                           f"environment lighting departs from Mitsuba's by {100 * excess:.2g}% beyond the noise; "
                           f"{scene_words}.", numbers)
        return Culprit("material", "intrinsic fit", f"The material departs from Phong: the best classic Phong in "
                       f"BSDF space leaves {100 * r:.2g}% RMS of the BSDF within 70 degrees of the normal; "
                       f"{scene_words}.", numbers)
    return Culprit("undetermined", "scene fit only", f"Phong ({model}) departs beyond the reference noise in this "
                   f"scene: {scene_words}. Whether the material or the caster's light transport departs was not "
                   f"measured (no BSDF-space view of this BSDF; `--split` apportions it).", numbers)
