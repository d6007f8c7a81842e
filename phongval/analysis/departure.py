"""Where and by how much the fitted Phong model departs from the physical reference.

For each material: the residual image (reference - Phong) and the residual in units of the reference's noise
sigma, residuals binned by angle per light (theta_i between N and L, theta_o between N and V, alpha between V and R,
theta_h between N and H, at pixel centres), the angular coverage of the data (where the parameters are constrained),
and image metrics: RMSE, relative MSE, SMAPE, FLIP (HDR) and CIEDE2000. With the fitted Phong also rendered by Mitsuba
(the phongval_phong plugin), the departure splits exactly into the Phong lobe's error and the caster's transport error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..caster.shading import light_geometry, orient
from ..reference.noise import noise_variance

__all__ = ["image_metrics", "flip_map", "pixel_angles", "angle_bins", "Departure", "material_departure", "exact_split",
           "local_pairs",
           "METRICS", "ANGLE_BIN_DEG"]

METRICS = ("rmse", "rel_mse", "smape", "flip", "ciede2000")
ANGLE_BIN_DEG = 10.0
REL_MSE_EPS = 1e-2  # relative MSE denominator floor, as a fraction of the squared reference maximum


FLIP_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # linear sRGB (Rec. 709) luminance, as FLIP weighs it
FLIP_RESCALE_BELOW = 1e-3  # a reference whose largest luminance is below this is scaled to 1 for FLIP (flip_map)


def flip_map(reference: np.ndarray, test: np.ndarray) -> np.ndarray:
    """The per-pixel HDR-FLIP error (H, W) of test against reference, both clamped at 0 (flip-evaluator); NaN
    everywhere for a black reference. FLIP needs a whole image, so a non-finite pixel is evaluated as 0 here;
    image_metrics leaves such pixels out of every average and counts them. A very dark reference is scaled (both
    images alike, which leaves HDR-FLIP's error as it is) so that FLIP's exposure range exists."""
    import flip_evaluator as flip  # heavy (its CUDA/C++ extension); only the report's metrics need it

    ref = np.maximum(np.where(np.isfinite(reference), reference, 0.0), 0)
    tst = np.maximum(np.where(np.isfinite(test), test, 0.0), 0)
    top = float(np.max(ref @ FLIP_LUMINANCE)) if ref.size else 0.0
    if top <= 0.0:  # a black reference: FLIP has no exposure to evaluate at (and would end the process)
        return np.full(ref.shape[:2], np.nan)
    if top < FLIP_RESCALE_BELOW:
        # FLIP's exposures run from log2(x / max) to log2(x / median), its median clamped at ~1.25e-7 (measured:
        # stopExposure 24.08 for any image whose median is 0); below that maximum they are reversed and FLIP exits
        # the whole process ("Start exposure must be smaller than stop exposure!", status 255). HDR-FLIP compares
        # the images at exposures 2^c, so scaling both by one factor shifts c and leaves the error as it is
        ref, tst = ref / top, tst / top
    err, _, _ = flip.evaluate(ref.astype(np.float32), tst.astype(np.float32), "HDR", applyMagma=False)
    return np.asarray(err)


def image_metrics(reference: np.ndarray, test: np.ndarray, mask: np.ndarray | None = None,
                  flip_error: np.ndarray | None = None) -> dict:
    """RMSE, relative MSE ((t - r)^2 / (r^2 + eps)), SMAPE, mean FLIP (HDR, on the whole image, averaged over the
    mask) and mean CIEDE2000 (both images scaled by the reference's 99th percentile, then sRGB -> XYZ -> Lab).
    flip_error: flip_map(reference, test) when the caller already has it (one map serves every material's mask).
    Pixels of the mask where either image is NaN or infinite are left out of every metric and counted in
    `nonfinite_pixels`, never silently replaced."""
    import colour  # heavy (colour-science imports scipy and its datasets); only the report's metrics need it

    ref = np.asarray(reference, np.float64)
    tst = np.asarray(test, np.float64)
    m = np.ones(ref.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    finite = np.all(np.isfinite(ref), axis=-1) & np.all(np.isfinite(tst), axis=-1)
    nonfinite = int(np.count_nonzero(m & ~finite))
    m = m & finite
    if not m.any():
        return {**{k: float("nan") for k in METRICS}, "nonfinite_pixels": nonfinite}
    r, t = ref[m], tst[m]
    d = t - r
    top = float(np.max(np.abs(r))) or 1.0
    out = {"rmse": float(np.sqrt(np.mean(d ** 2))),
           "rel_mse": float(np.mean(d ** 2 / (r ** 2 + REL_MSE_EPS * top ** 2))),
           "smape": float(np.mean(np.where(np.abs(r) + np.abs(t) > 0,
                                           2 * np.abs(d) / np.maximum(np.abs(r) + np.abs(t), 1e-300), 0.0)))}
    err_map = flip_map(ref, tst) if flip_error is None else flip_error
    out["flip"] = float(np.asarray(err_map)[m].mean())
    scale = float(np.percentile(np.abs(r), 99)) or 1.0
    with np.errstate(all="ignore"):
        lab_r = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(np.maximum(r, 0) / scale, apply_cctf_decoding=False))
        lab_t = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(np.maximum(t, 0) / scale, apply_cctf_decoding=False))
        out["ciede2000"] = float(np.nanmean(colour.delta_E(lab_r, lab_t, method="CIE 2000")))
    out["nonfinite_pixels"] = nonfinite
    return out


def pixel_angles(scene, caster, gbuffer=None) -> dict:
    """Angles in degrees at pixel centres, per light: theta_i, theta_o, alpha, theta_h (H, W, n_l), and v_dot_l,
    the cosine between V and L (which places V and L in the local frame up to the azimuth); NaN where the
    light does not contribute or nothing is hit. Also `material` (H, W). gbuffer: the pixel-centre G-buffer, cast
    when not given."""
    cam = scene.camera
    g = gbuffer if gbuffer is not None else caster.primary(1)
    N, reflect, _ = orient(scene, g)
    V = g.view
    nl = len(scene.lights)
    shape = (cam.height, cam.width, nl)
    out = {k: np.full(shape, np.nan) for k in ("theta_i", "theta_o", "alpha", "theta_h", "v_dot_l")}
    cos_o = np.einsum("ij,ij->i", N, V)
    for li, ls in enumerate(light_geometry(caster, g, N, reflect)):
        L, ndl, h, lit = ls.L, ls.ndl, ls.h, ls.lit
        Hv = L + V
        Hv /= np.maximum(np.linalg.norm(Hv, axis=1, keepdims=True), 1e-300)
        deg = lambda c: np.degrees(np.arccos(np.clip(c, -1, 1)))  # noqa: E731
        vals = {"theta_i": deg(ndl), "theta_o": deg(cos_o), "alpha": np.degrees(2 * np.arcsin(np.sqrt(
            np.clip(np.where(np.isfinite(h), h, 1.0) / 2, 0, 1)))), "theta_h": deg(np.einsum("ij,ij->i", N, Hv)),
            "v_dot_l": np.einsum("ij,ij->i", V, L)}
        for k, v in vals.items():
            out[k][..., li] = np.where(lit, v, np.nan).reshape(cam.height, cam.width)
    out["material"] = g.material.reshape(cam.height, cam.width)
    return out


def local_pairs(angles: dict, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, L) unit directions in a local frame (N = +z, L in the x-z plane), one pair per pixel of `mask` and light
    that reaches it, from pixel_angles: V's azimuth relative to L follows from V.L = cos(theta_i) cos(theta_o) +
    sin(theta_i) sin(theta_o) cos(phi). Shapes (P, 3), float64; what a BSDF-space view needs to mark the angles a
    scene observes."""
    ti, to, vl = (np.radians(angles[k][mask]) if k != "v_dot_l" else angles[k][mask]
                  for k in ("theta_i", "theta_o", "v_dot_l"))
    ok = np.isfinite(ti) & np.isfinite(to) & np.isfinite(vl)
    ti, to, vl = ti[ok], to[ok], vl[ok]
    l = np.stack([np.sin(ti), np.zeros_like(ti), np.cos(ti)], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cphi = (vl - np.cos(ti) * np.cos(to)) / (np.sin(ti) * np.sin(to))
    cphi = np.clip(np.nan_to_num(cphi, nan=1.0), -1.0, 1.0)
    sphi = np.sqrt(1.0 - cphi ** 2)
    v = np.stack([np.sin(to) * cphi, np.sin(to) * sphi, np.cos(to)], axis=1)
    return v, l


def angle_bins(angle: np.ndarray, residual: np.ndarray, sigma: np.ndarray, reference: np.ndarray,
               mask: np.ndarray, bin_deg: float = ANGLE_BIN_DEG) -> dict:
    """Residuals binned by one angle (H, W) over the mask: per bin the pixel count, the mean signed residual
    (RGB mean), the RMS of residual / sigma and the relative RMS residual; None for an empty bin."""
    edges = np.arange(0.0, 180.0 + bin_deg, bin_deg)
    a = angle[mask]
    ok = np.isfinite(a)
    a = a[ok]
    res = residual[mask][ok].mean(axis=-1)
    z = (residual[mask][ok] / np.maximum(sigma[mask][ok], 1e-300)).mean(axis=-1)
    ref = reference[mask][ok].mean(axis=-1)
    idx = np.clip(np.digitize(a, edges) - 1, 0, len(edges) - 2)
    count = np.bincount(idx, minlength=len(edges) - 1)
    def per_bin(v):  # noqa: E306
        s = np.bincount(idx, weights=v, minlength=len(edges) - 1)
        return np.where(count > 0, s / np.maximum(count, 1), np.nan)
    rms_z = np.sqrt(per_bin(z ** 2))
    rel = np.sqrt(per_bin(res ** 2)) / np.maximum(np.abs(per_bin(ref)), 1e-300)
    keep = int(np.max(np.nonzero(count)[0])) + 1 if count.any() else 0
    def listed(v):  # empty bins are None (null in fit.json), never NaN
        return [float(x) if np.isfinite(x) else None for x in v[:keep]]
    return {"edges_deg": edges[:keep + 1].tolist(), "count": count[:keep].tolist(),
            "mean_residual": listed(per_bin(res)), "rms_sigma": listed(rms_z), "rel_rms": listed(rel)}


@dataclass(frozen=True)
class Departure:
    """The departure of one fitted material. residual, sigma_units (H, W, 3) NaN off the material's pixels; mask
    (H, W) the pixels used by the fit; angles {light: {angle: bins}}; coverage {angle: [min, max] degrees};
    metrics over the material's pixels."""
    material: str
    phong: np.ndarray
    residual: np.ndarray
    sigma_units: np.ndarray
    mask: np.ndarray
    angles: dict
    coverage: dict
    metrics: dict

    def to_dict(self) -> dict:
        return {"material": self.material, "pixels": int(self.mask.sum()), "metrics": self.metrics,
                "angle_bins": self.angles, "angular_coverage": self.coverage,
                "residual_sigma": {"mean": float(np.nanmean(self.sigma_units)),
                                   "rms": float(np.sqrt(np.nanmean(self.sigma_units ** 2))),
                                   "abs_gt_3_fraction": float(np.nanmean(np.abs(self.sigma_units) > 3))}}


def material_departure(scene, material: str, phong_image: np.ndarray, reference, mask: np.ndarray,
                       angles: dict, flip_error: np.ndarray | None = None,
                       variance: np.ndarray | None = None) -> Departure:
    """Residuals, sigma units, angle bins and metrics of `phong_image` against `reference` on `mask` (flip_error:
    see image_metrics). variance (mask.sum(), 3): the variance the fit assumed at the mask's pixels in row-major
    order (fitting.material_variance); None: the reference's noise alone (noise.noise_variance)."""
    res = np.where(mask[..., None], reference.mean - phong_image, np.nan)

    # the fit's noise model (float32 floors relative to each pixel and to the material's rms signal)
    sigma = np.zeros_like(reference.mean)
    sigma[mask] = np.sqrt(noise_variance(reference.mean[mask], reference.variance[mask]) if variance is None
                          else variance)
    z = res / np.maximum(sigma, 1e-300)
    bins = {}
    cov = {}
    for li, light in enumerate(scene.lights):
        per = {}
        for key in ("theta_i", "theta_o", "alpha", "theta_h"):
            a = angles[key][..., li]
            per[key] = angle_bins(a, np.nan_to_num(res), sigma, reference.mean, mask & np.isfinite(a))
            seen = a[mask & np.isfinite(a)]
            if seen.size:
                lo, hi = cov.get(key, (180.0, 0.0))
                cov[key] = (min(lo, float(seen.min())), max(hi, float(seen.max())))
        bins[light.name] = per
    return Departure(material=material, phong=phong_image, residual=res, sigma_units=z, mask=mask, angles=bins,
                     coverage={k: list(v) for k, v in cov.items()},
                     metrics=image_metrics(reference.mean, phong_image, mask, flip_error))


def exact_split(reference, phong_mitsuba, caster_image: np.ndarray, mask: np.ndarray, angles: dict,
                light_names: list[str]) -> dict:
    """The exact split of a material's departure, with the fitted Phong rendered by Mitsuba itself (the
    phongval_phong plugin, same integrator, spp and seeds as the reference):

        material  = reference - Mitsuba(Phong)    the Phong lobe's error under identical light transport
        transport = Mitsuba(Phong) - caster       the caster's transport error (one bounce, K_A, light patches)
        total     = reference - caster            = material + transport, pixel for pixel

    Over the material's pixels: RMS of each, the cross term 2 mean(material . transport) (so that
    mean(total^2) = mean(material^2) + mean(transport^2) + cross), and the shares mean(part . total) / mean(total^2),
    which add up to 1 exactly. The material error's noise: the RMS of the two renders' combined sigma (their seeds
    are shared, so this is an upper bound). Angle bins of each part against theta_o and theta_i per light."""
    ref, mit = reference.mean, phong_mitsuba.mean
    m = np.asarray(mask, bool)
    parts = {"material": ref - mit, "transport": mit - caster_image, "total": ref - caster_image}
    flat = {k: v[m] for k, v in parts.items()}
    tot2 = float(np.mean(flat["total"] ** 2)) if m.any() else float("nan")
    out = {k: {"rms": float(np.sqrt(np.mean(v ** 2))) if m.any() else float("nan")} for k, v in flat.items()}
    out["cross_term"] = float(2 * np.mean(flat["material"] * flat["transport"])) if m.any() else float("nan")
    for k in ("material", "transport"):
        out[k]["share"] = float(np.mean(flat[k] * flat["total"]) / tot2) if tot2 > 0 else float("nan")
    sig = np.sqrt(noise_variance(ref[m], reference.variance[m]) + noise_variance(mit[m], phong_mitsuba.variance[m]))
    out["material"]["noise_rms"] = float(np.sqrt(np.mean(sig ** 2))) if m.any() else float("nan")
    sigma = np.zeros_like(ref)
    sigma[m] = sig
    bins = {}
    for li, name in enumerate(light_names):
        per = {}
        for key in ("theta_o", "theta_i"):
            a = angles[key][..., li]
            sel = m & np.isfinite(a)
            per[key] = {k: angle_bins(a, np.nan_to_num(v), sigma, ref, sel) for k, v in parts.items()}
        bins[name] = per
    out["angle_bins"] = bins
    out["maps"] = {k: np.where(m[..., None], v, np.nan) for k, v in parts.items()}  # not for JSON: the report's
    return out
