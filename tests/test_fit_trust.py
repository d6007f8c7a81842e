"""Fits you can trust (issue 12): the n-dependent Gram entries of a material the highlight misses, checked entry by
entry against plain-NumPy pixel sums; the fit of a Phong-exact floor."""

import math
import os

import numpy as np
import pytest
from scipy.optimize import nnls

from phongval import fitting as F
from phongval.reference import Reference
from phongval.scene import PhongParams, load_scene
from phongval.shading import compute_basis

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
CHI2_TOL = 1e-9  # issue 12 item 2: the profile chi-square from the statistics equals the pixel sum to 1e-9 relative
K_TOL = 1e-7  # the profile's K against scipy's NNLS of the weighted design matrix (NNLS's own tolerance ~1e-10)
FLOOR_RHO = 0.5  # floor_white's reflectance in diffuse_mesh_two_lights.xml: Phong-exact K_D = rho / pi


def floor_data(sigma_rel=1e-4, seed=7, res=(64, 48), k=2):
    """floor_white of diffuse_mesh_two_lights.xml rendered by the caster with K_D = rho/pi, K_S = 0, plus Gaussian
    noise of sigma_rel times the rms signal: the data of issue 12's floor, without Mitsuba. Its highlight misses the
    floor (V.R <= 0.45 on every sample), so the S(n) entries fall by hundreds of decades over n."""
    scene = load_scene(os.path.join(SCENES, "diffuse_mesh_two_lights.xml"), resolution=res)
    basis = compute_basis(scene, supersample=k)
    params = [m.phong for m in scene.materials]
    params[scene.material_index("floor_white")] = PhongParams(k_d=[FLOOR_RHO / math.pi] * 3)
    img = basis.radiance(params)
    sigma = sigma_rel * float(np.sqrt(np.mean(img ** 2)))
    noisy = img + sigma * np.random.default_rng(seed).standard_normal(img.shape)
    ref = Reference(mean=noisy, variance=np.full_like(img, sigma ** 2))
    return F.material_data(scene, basis, ref, "floor_white", "direct")


def numpy_specular(data, n):
    """S_pc(n) (P, 3) in plain NumPy from MaterialData's arrays: sum over a pixel's samples and lights of
    (V.R)^n w, with V.R = 1 - h; samples with V.R <= 0 add nothing."""
    vr = 1.0 - data.h  # (S, n_l)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(vr > 0, np.exp(n * np.log(np.where(vr > 0, vr, 1.0))), 0.0)
    contrib = np.einsum("sl,slc->sc", f, data.w)
    out = np.zeros((data.n_pixels, 3))
    np.add.at(out, data.spix, contrib)
    return out


def numpy_weights(data, s2):
    """1 / (quantized variance + s2): the variance rounded to the nearest multiple of 0.1 in natural log (the
    likelihood's definition, README 'Likelihood'), written out here independently of fitting.py."""
    level = np.floor(np.log(data.var) / 0.1 + 0.5)
    return 1.0 / (np.exp(level * 0.1) + s2)


def numpy_profile(data, n, s2):
    """Per channel, NNLS of the weighted design [D, S(n)] (columns scaled to unit norm: S is 1e-100 of D at large
    n) against y: (K_D, K_S) (3, 2) and the chi-square, all from plain NumPy/SciPy."""
    S = numpy_specular(data, n)
    w = np.sqrt(numpy_weights(data, s2))
    ks, chi2 = np.zeros((3, 2)), 0.0
    for c in range(3):
        X = np.stack([data.D[:, c], S[:, c]], 1) * w[:, c:c + 1]
        norms = np.linalg.norm(X, axis=0)
        norms[norms == 0] = 1.0
        coef, _ = nnls(X / norms, data.y[:, c] * w[:, c])
        ks[c] = coef / norms
        chi2 += float(np.sum((data.y[:, c] * w[:, c] - X @ ks[c]) ** 2))
    return ks, chi2


# n at segment edges of the interpolation in log10 n (half a decade each, from 0.1) and inside them, up to where
# S^2 at the floor's brightest highlight sample (V.R = 0.45) still exceeds the float64 range (0.45^800 = 1e-278)
EDGE_AND_INSIDE_N = (0.1, 0.3162, 1.0, 3.7, 10.0, 31.62, 36.15, 60.0, 100.0, 200.0, 316.2, 400.0)


def test_floor_profile_equals_the_pixel_sum_at_every_n():
    # issue 12: at n = 36.15 the tabulated sum w S^2 was 2.25e-17 against 3.46e-16, and the profile's K_S exploded
    data = floor_data()
    stats = F.sufficient_stats(data)
    s2 = float(np.median(data.var)) * 1e-4
    prob = F.ProfileLikelihood(stats, ("D", "S"), (math.sqrt(s2), 1.0))
    for n in EDGE_AND_INSIDE_N:
        th, chi2, _ = prob.linear(math.log10(n), 0.5 * math.log10(s2))
        ks, chi2_ref = numpy_profile(data, n, s2)
        assert abs(chi2 - chi2_ref) <= CHI2_TOL * chi2_ref, (n, chi2, chi2_ref)
        np.testing.assert_allclose(th[:, 1], ks[:, 0], rtol=K_TOL)
        # K_S: equal to NNLS's where the pixel sums give one the data can resolve (S at least 1e-12 of the signal)
        S = numpy_specular(data, n)
        np.testing.assert_allclose(th[:, 2] * S.max(axis=0), ks[:, 1] * S.max(axis=0),
                                   atol=K_TOL * float(np.max(data.y)))
