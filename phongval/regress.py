"""Regression checks of the ray caster.

(a) Against Mitsuba, on scenes Phong represents exactly (diffuse BSDFs under point, spot with the `mitsuba` falloff
    and directional lights; direct lighting with shadows): the caster with K_D = rho/pi must agree with a `direct`
    reference pixel by pixel. Each pixel's statistic t = (reference - caster) / sqrt(variance of the reference
    mean) follows Student's t with B - 1 degrees of freedom when the two agree (B batches; the variance is
    estimated from them; a floor of F32_FLOOR |mean| stands for the float32 rounding of Mitsuba's film where a pixel's
    radiance is constant). A pixel passes when |t| stays below the two-sided Bonferroni threshold at family-wise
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

import os
from dataclasses import dataclass

import numpy as np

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


def z_test(mean: np.ndarray, variance: np.ndarray, image: np.ndarray, batches: int, alpha: float = ALPHA) -> ZTest:
    """Student-t test of `image` against a reference (mean, variance of the mean from `batches` batches)."""
    from scipy import stats

    dof = batches - 1
    n = mean.size
    threshold = float(stats.t.isf(alpha / (2 * n), dof))
    diff = mean - image
    # where the radiance is constant over a pixel the batches agree to float32 rounding and the measured variance
    # is ~0; the rounding of Mitsuba's float32 accumulation is then the noise to compare against
    sd = np.sqrt(variance + (F32_FLOOR * np.abs(mean)) ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(sd > 0, diff / sd, 0.0)
    quiet = sd <= 0
    scale = max(float(np.abs(mean).max()), 1e-300)
    ok = np.where(quiet, np.abs(diff) <= ABS_TOL * scale, np.abs(t) <= threshold)
    return ZTest(t=t, passed=np.all(ok, axis=-1), threshold=threshold, dof=dof)


def regress_scene(path: str, spp: int = REGRESS_SPP, batches: int = REGRESS_BATCHES,
                  supersample: int = REGRESS_SUPERSAMPLE, variant: str | None = None,
                  cache=None, out_dir: str | None = None) -> tuple[ZTest, dict]:
    """Check the caster against a Mitsuba `direct` reference on one Phong-exact scene."""

    scene = load_scene(path)
    ref = render_reference(scene, "direct", spp=spp, batches=batches, variant=variant, cache=cache)
    ref.check_finite(path)
    img = render(scene, "lit", supersample=supersample)
    zt = z_test(ref.mean, ref.variance, img, batches)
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
