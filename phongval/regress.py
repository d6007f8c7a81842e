"""Regression checks of the ray caster.

(a) Against Mitsuba, on scenes Phong represents exactly (diffuse BSDFs under point, spot with the `mitsuba` falloff
    and directional lights; direct lighting with shadows): the caster with K_D = rho/pi must agree with a `direct`
    reference pixel by pixel. Each pixel's statistic t = (reference - caster) / sqrt(variance of the reference
    mean) follows Student's t with B - 1 degrees of freedom when the two agree (B batches; the variance is
    estimated from them; a floor of F32_FLOOR |mean| stands for the float32 rounding of Mitsuba's film where a pixel's
    radiance is constant, and the spread of the integrand over the pixel divided by the spp, from the caster's own
    k x k samples, a floor where an edge crosses a pixel: with delta lights that spread over the pixel is the
    reference's whole noise, and 256 samples that all missed a sliver the caster's strata hit measure ~0). A pixel passes when |t| stays below the two-sided Bonferroni threshold at family-wise
    level alpha over all pixels and channels; pixels with no measured noise pass when the difference is below
    ABS_TOL of the image maximum. The scene passes when every pixel passes (the Bonferroni threshold already allows
    for the number of pixels: at family-wise level alpha, a correct caster fails one pixel or more in a fraction
    alpha of the references; issue 12 removed the 0.5% of pixels that could be arbitrarily wrong on top of it,
    which let a silhouette or shadow-edge bug of ~100 pixels at 160x120 pass). On failure the reference, the caster
    image and the |t| map are written for inspection.
(b) Against golden arrays of the caster itself (phongval/data/golden/*.npz, small, shipped with the package): any change in the caster's
    output beyond GOLDEN_RTOL shows without Mitsuba.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .caster.basis import compute_basis
from .caster.raycast import RayCaster
from .caster.render import render
from .data import GOLDEN_DIR, SCENES_DIR
from .errors import InputError
from .imageio import write_image
from .reference.noise import F32_FLOOR
from .reference.render import render_reference
from .scene.reader import load_scene

__all__ = ["ZTest", "z_test", "regress_scene", "golden_check", "write_golden", "PHONG_EXACT_SCENES",
           "GOLDEN_SCENES", "GOLDEN_RTOL"]

PHONG_EXACT_SCENES = ("diffuse_sphere_point.xml", "diffuse_spot.xml", "diffuse_directional.xml",
                      "diffuse_mesh_two_lights.xml")
GOLDEN_SCENES = ("diffuse_sphere_point.xml", "roughplastic_sphere_spot.xml", "roughconductor_directional.xml",
                 "diffuse_mesh_two_lights.xml")
REGRESS_SPP, REGRESS_BATCHES, REGRESS_SUPERSAMPLE = 256, 16, 8  # the reference and the caster of (a)
GOLDEN_SIZE = (40, 30)
GOLDEN_SUPERSAMPLE = 2
ALPHA = 0.01
ABS_TOL = 1e-6
GOLDEN_RTOL = 1e-9  # float64 reassociation only; anything larger is a change in the caster


@dataclass(frozen=True)
class ZTest:
    """Per-pixel comparison of an image with a reference. t (H, W, 3); passed (H, W) bool; threshold on |t|."""
    t: np.ndarray
    passed: np.ndarray
    threshold: float
    dof: int

    @property
    def pass_fraction(self) -> float:
        return float(self.passed.mean())

    @property
    def failed_pixels(self) -> int:
        """Pixels with a channel outside the threshold."""
        return int((~self.passed).sum())

    @property
    def ok(self) -> bool:
        return bool(self.passed.all())


def pixel_spread(scene, basis) -> np.ndarray:
    """(H, W, 3) the variance of the direct-lit Phong integrand over each pixel's caster samples, for scenes of
    diffuse materials without ambient or emission (Phong-exact): a sample sees one material m, so the integrand's
    second moment is sum_m K_D,m^2 E[D_m^2] (no cross terms) and its mean sum_m K_D,m E[D_m]."""
    k_d = np.stack([m.phong.k_d for m in scene.materials])[:, None, None, :]  # (M, 1, 1, 3)
    first = np.sum(k_d * basis.diffuse, axis=0)
    second = np.sum(k_d ** 2 * basis.diffuse_sq, axis=0)
    return np.maximum(second - first ** 2, 0.0)


def z_test(mean: np.ndarray, variance: np.ndarray, image: np.ndarray, batches: int, alpha: float = ALPHA,
           floor: np.ndarray | None = None, spp: int | None = None) -> ZTest:
    """Student-t test of `image` against a reference (mean, variance of the mean from `batches` batches); floor:
    None, or a lower bound on the variance of the mean known independently of the batches (pixel_spread / spp).

    A pixel whose every reference sample was black (mean and variance 0) passes when the image is within ABS_TOL
    of the maximum there, or, given the reference's spp, when its value could be a part of the pixel no sample
    hit: a part c of the pixel escapes spp uniform samples with probability (1 - c)^spp, above alpha / values
    for c < ln(values / alpha) / spp, and its radiance is at most the brightest of the image's 3x3 neighbourhood
    (diffuse_sphere_point.xml as the plugin, 256 spp: one floor pixel beside the sphere's silhouette read 0 in
    Mitsuba and 0.0018 in the caster, one of its 64 strata lit)."""
    from scipy import stats

    dof = batches - 1
    n = mean.size
    threshold = float(stats.t.isf(alpha / (2 * n), dof))
    diff = mean - image
    # where the radiance is constant over a pixel the batches agree to float32 rounding and the measured variance
    # is ~0; the rounding of Mitsuba's float32 accumulation is then the noise to compare against
    measured = variance if floor is None else np.maximum(variance, floor)
    sd = np.sqrt(measured + (F32_FLOOR * np.abs(mean)) ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(sd > 0, diff / sd, 0.0)
    quiet = sd <= 0
    scale = max(float(np.abs(mean).max()), 1e-300)
    allowed = np.full(mean.shape, ABS_TOL * scale)
    if spp:
        from scipy import ndimage

        brightest = ndimage.maximum_filter(np.abs(image), size=(3, 3, 1), mode="nearest")
        allowed = np.maximum(allowed, brightest * math.log(n / alpha) / spp)
    ok = np.where(quiet, np.abs(diff) <= allowed, np.abs(t) <= threshold)
    return ZTest(t=t, passed=np.all(ok, axis=-1), threshold=threshold, dof=dof)


def regress_scene(path: str, spp: int = REGRESS_SPP, batches: int = REGRESS_BATCHES,
                  supersample: int = REGRESS_SUPERSAMPLE, variant: str | None = None,
                  cache=None, out_dir: str | None = None) -> tuple[ZTest, dict]:
    """Check the caster against a Mitsuba `direct` reference on one Phong-exact scene."""

    scene = load_scene(path)
    ref = render_reference(scene, "direct", spp=spp, batches=batches, variant=variant, cache=cache)
    ref.check_finite(path)
    caster = RayCaster(scene)
    img = render(scene, "lit", supersample=supersample, caster=caster)
    spread = pixel_spread(scene, compute_basis(scene, supersample, caster=caster, half=False))
    n_spp = int(ref.meta.get("spp") or spp)
    zt = z_test(ref.mean, ref.variance, img, batches, floor=spread / n_spp, spp=n_spp)
    info = {"scene": path, "pass_fraction": zt.pass_fraction, "failed_pixels": zt.failed_pixels,
            "pixels": int(zt.passed.size), "threshold": zt.threshold, "dof": zt.dof,
            "max_abs_t": float(np.abs(zt.t).max()), "variant": ref.meta.get("variant"), "ok": zt.ok}
    if not zt.ok and out_dir:

        base = os.path.join(out_dir, os.path.splitext(os.path.basename(path))[0])
        write_image(base + "_reference.exr", ref.mean)
        write_image(base + "_caster.exr", img)
        write_image(base + "_abs_t.exr", np.abs(zt.t))
        info["written"] = [base + s for s in ("_reference.exr", "_caster.exr", "_abs_t.exr")]
    return zt, info


def _golden_render(name: str) -> dict[str, np.ndarray]:

    scene = load_scene(os.path.join(SCENES_DIR, name), resolution=GOLDEN_SIZE, area_light_samples=4)
    return {mode: render(scene, mode, supersample=GOLDEN_SUPERSAMPLE) for mode in ("lit", "unlit", "wireframe")}


def write_golden(names=GOLDEN_SCENES) -> list[str]:
    """Render and store the golden arrays (only when the caster's output is meant to change)."""
    os.makedirs(GOLDEN_DIR, exist_ok=True)
    paths = []
    for name in names:
        p = os.path.join(GOLDEN_DIR, os.path.splitext(name)[0] + ".npz")
        np.savez_compressed(p, **_golden_render(name))
        paths.append(p)
    return paths


def golden_check(name: str) -> dict:
    """Compare the caster's current output with the stored golden arrays of one scene."""
    p = os.path.join(GOLDEN_DIR, os.path.splitext(name)[0] + ".npz")
    if not os.path.isfile(p):
        raise InputError(f"{p}: golden arrays missing; create them with phongval regress --update-golden")
    stored = np.load(p)
    now = _golden_render(name)
    out = {"scene": name, "ok": True, "max_rel_diff": {}}
    for mode, img in now.items():
        ref = stored[mode]
        scale = max(float(np.abs(ref).max()), 1e-300)
        d = float(np.abs(img - ref).max() / scale) if img.shape == ref.shape else float("inf")
        out["max_rel_diff"][mode] = d
        out["ok"] &= d <= GOLDEN_RTOL
    return out
