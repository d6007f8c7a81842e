"""What would fix the departure: the model family fitted to the scene's pixels with the classic fit's machinery.

Every member keeps the seed's form  y ~ K_A A + K_D D + K_S S(n)  and changes only the lobe inside S(n), the mean
over a pixel's samples of sum_i lobe_i I_i v_i (phongval.caster.shading's basis holds what each lobe needs per sample and
light: h = 1 - V.R, h_half = 1 - N.H and v_dot_h = V.H). So each member is a MaterialData with h or w replaced,
fitted by fitting.fit_material exactly as the classic fit is (sufficient statistics tabulated in n, variable
projection, nested models by BIC, the invariants), without the posterior; its widths are the Laplace
approximation at the optimum (fitting.laplace_widths).

- ``classic``: the seed's (V.R)^n: the headline fit itself, reused (not refitted);
- ``normalized``: K_S' (n + 2)/(2 pi) (V.R)^n: the classic family reparametrised, K_S' = K_S 2 pi/(n + 2), so the
  chi-square, BIC and residuals are classic's; K_S' and its Laplace width (by the Jacobian of the map) are reported.
  (The plugin's and lobe.py's ``normalized`` also carry a factor N.L, the physical BRDF's; this member does not.)
- ``blinn``: (N.H)^n, H = (V + L)/|V + L|: h replaced by h_half;
- ``schlick``: K_S F(V.H)/F0 (V.R)^n with Schlick's F = F0 + (1 - F0)(1 - V.H)^5 and F0 fixed per channel from the
  physical BSDF (`fresnel_f0`; 0.04 where it has none): w replaced by w F/F0, so K_S is the normal-incidence value.

Grazing residual: over the material's fitted pixels whose view angle theta_o (between the shading normal and V at
the pixel centre) exceeds GRAZING_DEG, the relative RMS sqrt(sum r^2 / sum y^2) of the residual r = y - model
(all three channels), with the RMS in the reference's noise sigma and the pixel count.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..caster.shading import orient
from ..errors import PhongvalError
from .config import FitConfig
from .data import MaterialData
from .fit import FitResult, fit_material
from .params import FittedPhong
from .posterior import laplace_widths
from .statistics import quantize_variance

__all__ = ["MEMBERS", "LABELS", "GRAZING_DEG", "SCHLICK_F0_DEFAULT", "BIC_MARGIN", "GRAZING_CUT", "schlick_weight",
           "fresnel_f0", "member_data", "member_model", "grazing_residual", "view_angles", "fit_family",
           "family_sentences"]

MEMBERS = ("classic", "normalized", "blinn", "schlick")
LABELS = {"classic": "classic Phong (V.R)^n", "normalized": "normalised Phong (n+2)/(2 pi) (V.R)^n",
          "blinn": "Blinn-Phong (N.H)^n", "schlick": "Phong with Schlick's Fresnel on K_S"}
GRAZING_DEG = 70.0  # theta_o beyond this is "grazing view" (as lobe.GRAZING_DEG)
SCHLICK_F0_DEFAULT = 0.04  # the usual dielectric F0 (eta = 1.5) where the physical BSDF gives none
BIC_MARGIN = 10.0  # a BIC lower by more than this is "very strong" evidence (Kass & Raftery 1995)
GRAZING_CUT = 0.9  # a member "cuts" the grazing residual when it leaves at most this fraction of classic's
BLINN_N_FACTOR = 4.0  # Blinn's exponent is about 4x the mirror one (lobe.mirror_phong_exponent): its start value


def schlick_weight(v_dot_h: np.ndarray, f0) -> np.ndarray:
    """F(theta_d)/F0 = 1 + (1 - F0)/F0 (1 - V.H)^5 per channel: (..., 3) float64 from V.H (...) and F0 (3,)."""
    f0 = np.asarray(f0, np.float64)
    c = np.clip(np.asarray(v_dot_h, np.float64), 0.0, 1.0)
    return 1.0 + ((1.0 - f0) / f0) * ((1.0 - c) ** 5)[..., None]


def fresnel_f0(material) -> tuple[np.ndarray, str]:
    """(F0 (3,), where it comes from) of a scene Material: a dielectric interface's ((eta-1)/(eta+1))^2 (plastic,
    roughplastic), a conductor's ((eta-1)^2 + k^2)/((eta+1)^2 + k^2), the principled BSDF's
    (1 - metallic) 0.08 specular + metallic base_color (as scene.py reads it); else SCHLICK_F0_DEFAULT."""
    p = material.bsdf_params
    try:
        if material.bsdf in ("plastic", "roughplastic") and "eta" in p:
            eta = float(np.mean(p["eta"]))
            return np.full(3, ((eta - 1) / (eta + 1)) ** 2), f"{material.bsdf} eta = {eta:.4g}"
        if material.bsdf in ("conductor", "roughconductor") and "eta" in p and "k" in p:
            eta, k = np.broadcast_to(np.asarray(p["eta"], float), 3), np.broadcast_to(np.asarray(p["k"], float), 3)
            return ((eta - 1) ** 2 + k ** 2) / ((eta + 1) ** 2 + k ** 2), f"{material.bsdf} eta + ik"
        if material.bsdf == "principled" and "base_color" in p:
            m = float(p.get("metallic", 0.0))
            f0 = (1 - m) * 0.08 * float(p.get("specular", 0.5)) + m * np.asarray(p["base_color"], float)
            return np.broadcast_to(f0, 3).astype(float), "principled (metallic, specular, base_color)"
    except (TypeError, ValueError):
        pass
    return np.full(3, SCHLICK_F0_DEFAULT), f"default {SCHLICK_F0_DEFAULT} ({material.bsdf} gives no F0)"


def member_data(data: MaterialData, member: str, f0=None) -> MaterialData:
    """The fit's data for one member of the family: h <- 1 - N.H (blinn) or w <- w F/F0 (schlick); classic and
    normalized are the data themselves."""
    if member in ("classic", "normalized"):
        return data
    if data.h_half is None or data.v_dot_h is None:
        raise PhongvalError(f"material {data.material!r}: the basis holds no half vectors (compute_basis(half=True))")
    if member == "blinn":
        return dataclasses.replace(data, h=np.ascontiguousarray(data.h_half, np.float64),
                                   n_start=BLINN_N_FACTOR * data.n_start,
                                   n_bsdf=None if data.n_bsdf is None else BLINN_N_FACTOR * data.n_bsdf)
    if member == "schlick":
        f0 = np.full(3, SCHLICK_F0_DEFAULT) if f0 is None else np.asarray(f0, float)
        return dataclasses.replace(data, w=np.ascontiguousarray(data.w * schlick_weight(data.v_dot_h, f0)))
    raise PhongvalError(f"model family: expected one of {', '.join(MEMBERS)}, got {member!r}")


def member_model(data: MaterialData, params: FittedPhong) -> np.ndarray:
    """K_A A + K_D D + K_S S(n) of fitted parameters, (P, 3) float64, with the member's data."""
    out = params.k_a * data.A + params.k_d * data.D
    if params.n is not None:
        out = out + params.k_s * data.specular(params.n)
    return out


def grazing_residual(data: MaterialData, model: np.ndarray, theta_o: np.ndarray) -> dict:
    """The residual y - model over all the fitted pixels and over those with theta_o > GRAZING_DEG (theta_o (P,)
    degrees): relative RMS sqrt(sum r^2 / sum y^2), RMS in noise sigma, pixel count (None where no pixel)."""
    r = data.y - model
    sig2 = quantize_variance(data.var)  # in the reference's noise, whatever the fit's weights

    def summary(sel):
        n = int(np.count_nonzero(sel))
        if n == 0:
            return {"pixels": 0, "relative_rms": None, "rms_sigma": None}
        y2 = float(np.sum(data.y[sel] ** 2))
        return {"pixels": n, "relative_rms": math.sqrt(float(np.sum(r[sel] ** 2)) / y2) if y2 > 0 else None,
                "rms_sigma": math.sqrt(float(np.mean(r[sel] ** 2 / sig2[sel])))}

    return {"all": summary(np.ones(len(r), bool)), "grazing": summary(np.asarray(theta_o) > GRAZING_DEG),
            "grazing_deg": GRAZING_DEG}


def view_angles(scene, gbuffer) -> np.ndarray:
    """theta_o in degrees per pixel (H W,) from a pixel-centre G-buffer (one sample per pixel): the angle between
    the shading normal (flipped towards the viewer on two-sided materials, shading.orient) and V; NaN where nothing
    is hit."""
    N, _, _ = orient(scene, gbuffer)
    cos_o = np.einsum("ij,ij->i", N, gbuffer.view)
    out = np.full(scene.camera.width * scene.camera.height, np.nan)
    out[gbuffer.pixel] = np.where(gbuffer.hit, np.degrees(np.arccos(np.clip(cos_o, -1.0, 1.0))), np.nan)
    return out


def _widths(result: FitResult) -> dict:
    """Laplace standard deviations of K_D, K_S (RGB) and log10 n, with n's 68% interval 10^(u +- sd)."""
    lap = laplace_widths(result)
    if lap["sd"] is None:
        return {"laplace": None, "reason": lap["reason"]}
    sd = dict(zip(lap["names"], lap["sd"]))
    out = {k: [sd.get(f"{k}.{c}") for c in "rgb"] for k in ("k_d", "k_s") if f"{k}.r" in sd}
    if "log10_n" in sd:
        u = math.log10(result.params.n)
        out["log10_n"] = sd["log10_n"]
        out["n_ci68"] = [10 ** (u - sd["log10_n"]), 10 ** (u + sd["log10_n"])]
    return {"laplace": out, "_lap": lap}


def _record(member: str, data: MaterialData, result: FitResult, theta_o: np.ndarray) -> dict:
    p = result.params
    rec = {"label": LABELS[member], "model": result.model, **{k: v for k, v in p.to_dict().items()},
           "bic": result.chi2["bic"],
           "neg_loglike": result.chi2["neg_loglike"], "reduced_chi2": result.chi2["reduced_chi2"],
           "reduced_chi2_noise_only": result.chi2["reduced_chi2_noise_only"],
           "residual": grazing_residual(data, member_model(data, p), theta_o),
           "flags": sorted(result.diagnostics.get("flags", {}))}
    rec.update(_widths(result))
    return rec


def _normalized(classic: dict) -> dict:
    """The classic record reparametrised: K_S' = K_S 2 pi/(n + 2), its Laplace width by the Jacobian
    (dK'/dK_S = 2 pi/(n + 2), dK'/du = -K_S 2 pi n ln 10/(n + 2)^2 with u = log10 n)."""
    rec = {k: v for k, v in classic.items() if k != "_lap"}
    rec["label"] = LABELS["normalized"]
    rec["same_fit_as"] = "classic"
    n = classic["n"]
    if n is None:
        return rec
    a = 2 * math.pi / (n + 2)
    rec["k_s"] = [a * k for k in classic["k_s"]]
    lap = classic.get("_lap")
    if lap is not None and rec.get("laplace"):
        idx = {name: i for i, name in enumerate(lap["names"])}
        cov = np.asarray(lap["cov"])
        du = -a * n * math.log(10) / (n + 2)
        sds = []
        for c, ks in zip("rgb", classic["k_s"]):
            i, j = idx[f"k_s.{c}"], idx["log10_n"]
            J = np.array([a, du * ks])
            sub = cov[np.ix_([i, j], [i, j])]
            sds.append(float(math.sqrt(max(J @ sub @ J, 0.0))))
        rec["laplace"] = {**rec["laplace"], "k_s": sds}
    return rec


def fit_family(data: MaterialData, classic: FitResult, config: FitConfig, f0, theta_o: np.ndarray,
               f0_source: str = "") -> dict:
    """The family table of one material: {member: record} with each member's chosen model, optimum, Laplace widths,
    BIC (and delta_bic against classic), noise-only reduced chi-square and residual (all pixels and grazing).
    classic: the headline fit of `data` (reused); config: its FitConfig (the posterior is not run for the members);
    f0 (3,): Schlick's F0; theta_o (P,) degrees per fitted pixel. A member whose fit fails records its error."""
    cfg = dataclasses.replace(config, posterior=False)
    table = {"classic": _record("classic", data, classic, theta_o)}
    table["normalized"] = _normalized(table["classic"])
    for member in ("blinn", "schlick"):
        try:
            d = member_data(data, member, f0)
            table[member] = _record(member, d, fit_material(d, cfg), theta_o)
        except PhongvalError as exc:
            table[member] = {"label": LABELS[member], "error": str(exc)}
    table["schlick"]["f0"] = np.asarray(f0, float).tolist()
    table["schlick"]["f0_source"] = f0_source
    for rec in table.values():
        rec.pop("_lap", None)
        if "bic" in rec:
            rec["delta_bic"] = rec["bic"] - table["classic"]["bic"]
    return table


def _best_fix(table: dict):
    """(member, its record) with the lowest BIC among blinn and schlick, or None."""
    cands = [(m, table[m]) for m in ("blinn", "schlick") if m in table and "bic" in table[m]]
    return min(cands, key=lambda t: t[1]["bic"]) if cands else None


def family_sentences(table: dict | None) -> list[str]:
    """The verdict's words about the family: which member would fix the departure, when one wins by BIC (lower by
    more than BIC_MARGIN) and cuts the grazing residual (to at most GRAZING_CUT of classic's)."""
    if not table or "classic" not in table:
        return []
    best = _best_fix(table)
    if best is None:
        return []
    m, rec = best
    cl = table["classic"]
    g0, g1 = cl["residual"]["grazing"], rec["residual"]["grazing"]
    dbic = cl["bic"] - rec["bic"]
    name = "A Fresnel term (Schlick's, on K_S)" if m == "schlick" else "A half-vector lobe (Blinn-Phong)"
    if dbic <= BIC_MARGIN:
        return [f"No variant of the family fits these pixels better than classic Phong by BIC (the best, "
                f"{LABELS[m]}, differs by {-dbic:+.1f}; a difference above {BIC_MARGIN:g} would count)."]
    if g0["pixels"] and g0["relative_rms"] is not None and g1["relative_rms"] is not None:
        if g1["relative_rms"] <= GRAZING_CUT * g0["relative_rms"]:
            return [f"Phong departs at grazing view (theta_o > {GRAZING_DEG:.0f} degrees, {g0['pixels']} pixels: "
                    f"{100 * g0['relative_rms']:.3g}% RMS); {name.lower()[0] + name[1:]} would cut it to "
                    f"{100 * g1['relative_rms']:.3g}% (BIC lower by {dbic:.1f}; {_chi_words(rec, cl)}; the model "
                    f"family table, fitted to these pixels)."]
        return [f"{LABELS[m]} fits these pixels better by BIC (lower by {dbic:.1f}; {_chi_words(rec, cl)}) but "
                f"leaves the grazing residual (theta_o > {GRAZING_DEG:.0f} degrees) at {100 * g1['relative_rms']:.3g}% "
                f"against classic's {100 * g0['relative_rms']:.3g}% (the model family table)."]
    a0, a1 = cl["residual"]["all"]["relative_rms"], rec["residual"]["all"]["relative_rms"]
    return [f"{LABELS[m]} fits these pixels better by BIC (lower by {dbic:.1f}; residual {_pct(a1)} RMS "
            f"against classic's {_pct(a0)}; {_chi_words(rec, cl)}); the scene has no pixel beyond "
            f"{GRAZING_DEG:.0f} degrees of view (the model family table)."]


def _chi_words(rec: dict, cl: dict) -> str:
    """The noise-only reduced chi-squares of a member and of classic, as the family table shows them: BIC weighs
    sigma_model's likelihood, so the two can disagree, and the sentence says so rather than hiding it."""
    a, b = rec.get("reduced_chi2_noise_only"), cl.get("reduced_chi2_noise_only")
    if a is None or b is None:
        return "noise-only chi-square not compared"
    worse = " (worse: BIC counts sigma_model's likelihood, the chi-square the noise alone)" if a > b else ""
    return f"noise-only reduced chi-square {a:.4g} against classic's {b:.4g}{worse}"


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.3g}%"
