"""The lighting error of the caster's light model, measured rather than assumed: Mitsuba's direct lighting of the
scene with every BSDF replaced by a white Lambertian (one cheap extra render) against the caster's diffuse image of
the same pixels (K_D = K_A = 1/pi). For environment maps this is the error of the N-direction quadrature
(phongval.scene.envmap); for area lights, of the point patches. The report shows it beside the fit, so a reader can tell
how much of a residual is the light model and how much is Phong."""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from ..caster.basis import compute_basis
from ..caster.raycast import RayCaster
from ..caster.render import render
from ..errors import InputError
from ..reference.render import render_reference
from ..scene.model import PhongParams
from ..scene.xml import white_lambertian_xml


@dataclass(frozen=True)
class LightingError:
    """The caster's lighting against Mitsuba's, both on white Lambertian surfaces (K_D = 1/pi).

    caster, reference : (H, W, 3) float64 radiance; sigma : (H, W, 3) float64 the reference's standard error;
    mask : (H, W) bool the compared pixels (every sample on one reflecting, non-emitting surface, finite
    reference); relative : (H, W, 3) float64 (caster - reference) / reference where the reference exceeds 1e-3 of
    its mean over the mask, else 0.
    rms : sqrt(sum (caster - reference)^2 / sum reference^2) over the mask and channels; noise : the same ratio
    expected from the reference's noise alone, sqrt(sum sigma^2 / sum reference^2); excess : sqrt(max(rms^2 -
    noise^2, 0)), the lighting error with the noise removed; bias : sum (caster - reference) / sum reference."""
    caster: np.ndarray
    reference: np.ndarray
    sigma: np.ndarray
    mask: np.ndarray
    relative: np.ndarray
    rms: float
    noise: float
    excess: float
    bias: float
    pixels: int
    spp: int

    def to_dict(self) -> dict:
        return {"rms": self.rms, "noise": self.noise, "excess": self.excess, "bias": self.bias,
                "pixels": self.pixels, "spp": self.spp}


def white_scene(scene, folder: str):
    """A copy of `scene` (phongval.scene.Scene) whose file is the white-Lambertian XML written into `folder`:
    what phongval.reference renders for the lighting error."""
    text = white_lambertian_xml(scene.path, scene.parameters)
    stem = os.path.splitext(os.path.basename(scene.path))[0]
    out = os.path.join(folder, f"{stem}__white_lambertian.xml")
    with open(out, "w") as f:
        f.write(text)
    return dataclasses.replace(scene, path=out, source_files=(out,) + tuple(scene.source_files[1:]))


def compare_lighting(scene, caster_image: np.ndarray, coverage, reference) -> LightingError:
    """LightingError of the caster's white-Lambertian image of `scene` against a Mitsuba reference of its
    white-Lambertian version. caster_image : (H, W, 3) float64; coverage : a phongval.caster.shading.Basis of the scene
    (its coverage and purity say which pixels are compared; its lights do not matter)."""
    emissive = np.array([np.any(mat.phong.k_e > 0) for mat in scene.materials], bool)
    full = (coverage.pure & (coverage.coverage >= 1.0 - 1e-12) & ~emissive[:, None, None]).any(axis=0)
    ref = np.asarray(reference.mean, np.float64)
    var = np.asarray(reference.variance, np.float64)
    caster = np.asarray(caster_image, np.float64)
    mask = full & ~reference.nonfinite
    r, c, v = ref[mask], caster[mask], var[mask]
    signal = float(np.sum(r * r))
    if not mask.any() or signal <= 0:
        raise InputError(f"{scene.path}: lighting error: no pixel is lit and fully covered by one reflecting "
                         f"surface; nothing to compare")
    rms = math.sqrt(float(np.sum((c - r) ** 2)) / signal)
    noise = math.sqrt(float(np.sum(v)) / signal)
    floor = 1e-3 * float(np.mean(r))
    rel = np.where(mask[..., None] & (ref > floor), (caster - ref) / np.where(ref > floor, ref, 1.0), 0.0)
    return LightingError(caster=caster, reference=ref, sigma=np.sqrt(var), mask=mask, relative=rel, rms=rms,
                         noise=noise, excess=math.sqrt(max(rms * rms - noise * noise, 0.0)),
                         bias=float(np.sum(c - r) / np.sum(r)), pixels=int(mask.sum()),
                         spp=int(reference.meta.get("spp", 0)))


def white_params(scene) -> dict:
    """Phong parameters of a white Lambertian for every material: K_D = K_A = 1/pi, nothing else."""

    return {m.name: PhongParams(k_a=1 / math.pi, k_d=1 / math.pi) for m in scene.materials}


def lighting_error(scene, supersample: int = 4, spp: int = 256, batches: int = 8, seed: int = 0,
                   variant: str | None = None, cache=None, caster=None) -> LightingError:
    """Measure the caster's lighting on `scene` (phongval.scene.Scene): Mitsuba's direct lighting (phongval's
    deterministic `direct` integrator, one render of `spp` samples in `batches`) of the scene with every BSDF a
    white Lambertian, against the caster's diffuse basis with K_D = 1/pi (and K_A = 1/pi for a constant emitter:
    sum_i (N.L_i) I_i v_i / pi + I_AL / pi) on the same pixels, k x k supersampled. The caster's image comes from
    the fused lit kernel (memory independent of the number of lights); which pixels are compared from a basis of
    the scene without lights. cache : a phongval.reference.ReferenceCache; caster : a RayCaster of `scene`."""
    with tempfile.TemporaryDirectory(prefix="phongval-white-") as tmp:
        ref = render_reference(white_scene(scene, tmp), "direct", spp=spp, batches=batches, seed=seed,
                               variant=variant, cache=cache)
    image = render(scene, params=white_params(scene), supersample=supersample, caster=caster)
    dark = dataclasses.replace(scene, lights=())
    coverage = compute_basis(dark, supersample=supersample, caster=RayCaster(dark))
    return compare_lighting(scene, image, coverage, ref)
