"""Roughness to shininess: Walter et al. 2007's conversion, measured against the intrinsic fits over a sweep."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .intrinsic import intrinsic_fits
from .lobes import check_model
from .physical import mitsuba_bsdf
from .quadrature import fit_quadrature


# ----------------------------------------------------------------------------------------------- conversions
def walter_blinn_exponent(alpha):
    """Walter et al. 2007 (eq. 33's Phong-Beckmann correspondence): the Blinn-Phong exponent n = 2/alpha^2 - 2 of a
    Beckmann lobe of roughness alpha."""
    a = np.asarray(alpha, dtype=np.float64)
    return 2.0 / a ** 2 - 2.0


def mirror_phong_exponent(alpha):
    """The classic (mirror-vector) Phong exponent matching Walter's Blinn-Phong one: n_blinn / 4.

    Where it comes from: in the plane of incidence the angle between V and R is exactly twice theta_h (the angle
    between N and H), and near the peak cos^n x ~ exp(-n x^2 / 2), so (N.H)^nb and (V.R)^np agree to second order
    when np = nb / 4 (the usual rule of thumb, e.g. the notes in /work/shared/notes/mitsuba-facts.md)."""
    return walter_blinn_exponent(alpha) / 4.0


@dataclass(frozen=True)
class ConversionResult:
    """Fitted shininess against a microfacet roughness sweep, and the measured error of the Walter conversion.

    alphas : (A,) float64; fitted_n, predicted_n, ratio (fitted / predicted), relative_rms,
    nongrazing_relative_rms (both directions within GRAZING_DEG) : {model: (A,) float64}
    for the models "blinn" (predicted by `walter_blinn_exponent`) and "phong" (by `mirror_phong_exponent`), and any
    other fitted model (predicted NaN); holds : {model: (lo, hi) alpha range, the longest run of consecutive sweep
    points with |ratio - 1| <= tolerance, or None}; best_model : (A,) the model of least relative RMS per alpha
    (Ngan's ranking says a half-vector model)."""
    material: str
    distribution: str
    alphas: np.ndarray
    fitted_n: dict
    predicted_n: dict
    ratio: dict
    relative_rms: dict
    nongrazing_relative_rms: dict
    tolerance: float
    holds: dict
    best_model: tuple

    def table(self) -> str:
        """The sweep as a Markdown table."""
        models = list(self.fitted_n)
        head = "| alpha | " + " | ".join(f"{m} n | {m} n/pred | {m} rel RMS" for m in models) + " | best |"
        lines = [head, "|" + "---|" * (2 + 3 * len(models))]
        for i, a in enumerate(self.alphas):
            cells = []
            for m in models:
                r = self.ratio[m][i]
                cells.append(f"{self.fitted_n[m][i]:.4g} | {'-' if not np.isfinite(r) else f'{r:.3f}'} | "
                             f"{self.relative_rms[m][i]:.3f}")
            lines.append(f"| {a:.3g} | " + " | ".join(cells) + f" | {self.best_model[i]} |")
        return "\n".join(lines)


def _longest_run(alphas: np.ndarray, ok: np.ndarray) -> tuple[float, float] | None:
    best, start, best_len = None, None, 0
    for i, good in enumerate(list(ok) + [False]):
        if good and start is None:
            start = i
        if not good and start is not None:
            if i - start > best_len:
                best_len, best = i - start, (float(alphas[start]), float(alphas[i - 1]))
            start = None
    return best


_PREDICTIONS = {"blinn": walter_blinn_exponent, "phong": mirror_phong_exponent}


def roughness_conversion(material: str = "roughconductor", distribution: str = "beckmann", alphas=None,
                         models=("blinn", "phong"), tolerance: float = 0.1, variant: str | None = None,
                         extra: dict | None = None, max_theta_deg: float = 90.0) -> ConversionResult:
    """Fit `models` to Mitsuba's `material` (roughconductor or roughplastic) with `distribution` (beckmann or
    ggx) at each alpha (default 0.02 ... 0.5) and compare the fitted n with Walter's conversion.

    extra : further plugin parameters (e.g. {"diffuse_reflectance": 0.5}); roughconductor defaults to Mitsuba's
    perfect mirror material (F = 1), so the fit sees D G alone. max_theta_deg : fit over both directions within
    this angle of the normal only (`fit_quadrature`); 90 is the whole hemisphere."""
    if material not in ("roughconductor", "roughplastic"):
        raise InputError(f"roughness conversion: material: expected roughconductor or roughplastic, got {material!r}")
    if distribution not in ("beckmann", "ggx"):
        raise InputError(f"roughness conversion: distribution: expected beckmann or ggx, got {distribution!r}")
    for m in models:
        check_model(m)
    a = np.asarray([0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5] if alphas is None else alphas, dtype=np.float64)
    if np.any(a <= 0) or np.any(a > 1):
        raise InputError("roughness conversion: alphas: expected values in (0, 1]")
    quad = fit_quadrature(max_theta_deg=float(max_theta_deg))
    fitted = {m: np.empty(len(a)) for m in models}
    rel = {m: np.empty(len(a)) for m in models}
    inner = {m: np.empty(len(a)) for m in models}
    for i, alpha in enumerate(a):
        spec = {"type": material, "distribution": distribution, "alpha": float(alpha), **(extra or {})}
        fits = intrinsic_fits(mitsuba_bsdf(spec, variant=variant), models, quad)
        for m in models:
            fitted[m][i] = fits[m].shininess
            rel[m][i] = fits[m].relative_rms
            inner[m][i] = fits[m].nongrazing_relative_rms
    pred = {m: (_PREDICTIONS[m](a) if m in _PREDICTIONS else np.full(len(a), np.nan)) for m in models}
    ratio = {m: fitted[m] / pred[m] for m in models}
    holds = {m: (_longest_run(a, np.abs(ratio[m] - 1) <= tolerance) if m in _PREDICTIONS else None) for m in models}
    best = tuple(min(models, key=lambda m: rel[m][i]) for i in range(len(a)))
    return ConversionResult(material=material, distribution=distribution, alphas=a, fitted_n=fitted,
                            predicted_n=pred, ratio=ratio, relative_rms=rel, nongrazing_relative_rms=inner,
                            tolerance=float(tolerance),
                            holds=holds, best_model=best)
