"""The model family (phongval.fitting.family): the basis' half-vector terms at a hand-computed pixel, Schlick's weight by
hand, the normalised member's reparametrisation, the classic fit unchanged by the family, the verdict's words, the
catalogue table's bad input, and a Blinn-Phong material rendered by Mitsuba (phongval's plugin, direct integrator,
point light) recovered by the blinn member while classic Phong does worse by BIC."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import cast, material, scene, square_plane

from phongval import fitting as F
from phongval.caster import compute_basis, sample_terms
from phongval.fitting import family as FAM
from phongval.reference import Reference, ReferenceCache, render_reference
from phongval.reference import phong_bsdf as mp
from phongval.scene import PhongParams, PointLight, load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
FLOAT32_REL = 2.0 ** -23  # the basis stores 1 - N.H and V.H in float32: within one ulp of the float64 value


# ---------------------------------------------------------------------------------------- the basis, by hand
def test_half_vector_terms_at_a_hand_computed_point():
    # the plane z = 0 (N = +z) seen from (0, 3, 4) at the origin, a point light at (3, 0, 4): both at distance 5,
    # so V = (0, 0.6, 0.8) and L = (0.6, 0, 0.8) exactly. Then R = 2 (N.L) N - L = (-0.6, 0, 0.8), V.R = 0.64;
    # V + L = (0.6, 0.6, 1.6), |V + L| = sqrt(3.28), H = (V + L)/|V + L|: N.H = 1.6/sqrt(3.28) = 0.8/sqrt(0.82) and
    # V.H = |V + L|/2 = sqrt(0.82). The three are distinct, so a swapped or reused term cannot pass.
    lamp = PointLight(name="lamp", position=np.array([3.0, 0.0, 4.0]), intensity=np.ones(3))
    sc = scene(lights=[lamp], meshes=[square_plane(half_size=2.0)], materials=[material(k_d=0.1, k_s=0.5, n=10)])
    caster, g = cast(sc, (0.0, 3.0, 4.0), (0.0, 0.0, 0.0))
    t = sample_terms(caster, g, shadows=False)
    assert t.spec_hb.dtype == np.float32 and t.spec_vh.dtype == np.float32
    one_minus_nh = 1.0 - 0.8 / math.sqrt(0.82)
    v_dot_h = math.sqrt(0.82)
    assert abs(float(t.spec_h[0, 0]) - 0.36) <= 1e-14  # 1 - V.R (float64), unchanged by the family
    assert abs(float(t.spec_hb[0, 0]) - one_minus_nh) <= FLOAT32_REL * one_minus_nh
    assert abs(float(t.spec_vh[0, 0]) - v_dot_h) <= FLOAT32_REL * v_dot_h
    # and the basis carries them, per specular sample, beside h and w
    basis_terms = sample_terms(caster, g, shadows=False, half=False)
    assert basis_terms.spec_hb is None and np.array_equal(basis_terms.spec_h, t.spec_h)


def test_schlick_weight_by_hand():
    # F/F0 = 1 + (1 - F0)/F0 (1 - V.H)^5: F0 = 0.04 gives 1 at V.H = 1, 1 + 24/32 = 1.75 at V.H = 1/2 and 1/F0 = 25
    # at V.H = 0; per channel for a conductor's RGB F0
    w = FAM.schlick_weight(np.array([1.0, 0.5, 0.0]), np.full(3, 0.04))
    np.testing.assert_allclose(w[:, 0], [1.0, 1.75, 25.0], rtol=1e-15)
    w = FAM.schlick_weight(np.array([0.5]), np.array([0.5, 0.25, 1.0]))
    np.testing.assert_allclose(w[0], [1 + 1 / 32, 1 + 3 / 32, 1.0], rtol=1e-15)
    # F0 of a dielectric interface: eta = 1.5 gives (0.5/2.5)^2 = 0.04; a conductor eta = 1, k = 1: 1/5
    plastic = dataclasses.replace(material(bsdf="roughplastic"), bsdf_params={"eta": 1.5})
    metal = dataclasses.replace(material(bsdf="roughconductor"), bsdf_params={"eta": [1.0] * 3, "k": [1.0] * 3})
    np.testing.assert_allclose(FAM.fresnel_f0(plastic)[0], 0.04, rtol=1e-15)
    np.testing.assert_allclose(FAM.fresnel_f0(metal)[0], 0.2, rtol=1e-15)
    assert FAM.fresnel_f0(material())[0].tolist() == [FAM.SCHLICK_F0_DEFAULT] * 3


# ------------------------------------------------------------------------------------------ synthetic fits
LAPLACE_VS_DRAWS = 0.1  # relative: the sd of ~3000 thinned draws (ESS ~1000) is uncertain by ~2-3%
GLOSSY = PhongParams(k_d=[0.08, 0.11, 0.2], k_s=[0.3, 0.3, 0.3], shininess=30.0)
# n = 300: K_S and n correlate at 0.85 here, so K_S' 's width is 0.63 of 2 pi/(n + 2) sd(K_S) (at n = 30 the two
# terms of the Jacobian nearly cancel and a width without the dK'/dn term would pass unnoticed)
SHARP = PhongParams(k_d=[0.08, 0.11, 0.2], k_s=[0.3, 0.3, 0.3], shininess=300.0)


def _synthetic(half=True, sigma=1e-3, seed=1, truth=GLOSSY):
    """A classic Phong image of the rough-conductor scene's gold (the caster's basis) with Gaussian noise."""
    sc = load_scene(os.path.join(SCENES, "roughconductor_directional.xml"), resolution=(48, 36))
    basis = compute_basis(sc, supersample=2, half=half)
    params = [m.phong for m in sc.materials]
    params[sc.material_index("gold")] = truth
    img = basis.radiance(params)
    noisy = img + sigma * np.random.default_rng(seed).standard_normal(img.shape)
    return sc, F.material_data(sc, basis, Reference(mean=noisy, variance=np.full_like(img, sigma ** 2)), "gold",
                               "direct")


def test_classic_fit_is_unchanged_by_the_half_vectors():
    # the basis with the family's terms holds the classic terms bit for bit, and the classic fit of its data is the
    # fit of the classic-only basis' data, key for key
    _, with_half = _synthetic(half=True)
    _, without = _synthetic(half=False)
    assert without.h_half is None and with_half.h_half.shape == with_half.h.shape
    for f in ("y", "var", "D", "spix", "h", "w", "pixels"):
        assert np.array_equal(getattr(with_half, f), getattr(without, f)), f
    cfg = F.FitConfig(posterior=False)
    a, b = F.fit_material(with_half, cfg).to_dict(), F.fit_material(without, cfg).to_dict()
    a.pop("timings"), b.pop("timings")
    assert a == b


def test_normalised_member_is_classic_reparametrised():
    # K_S' = K_S 2 pi/(n + 2) with the same optimum, chi-square and BIC; Blinn and Schlick are fitted on their own
    # data, and on a classic Phong image (the truth is classic) neither beats classic
    sc, data = _synthetic(truth=SHARP)
    cfg = F.FitConfig(posterior=False)
    classic = F.fit_material(data, cfg)
    theta_o = np.zeros(data.n_pixels)
    table = FAM.fit_family(data, classic, cfg, np.full(3, 0.04), theta_o)
    c, nz = table["classic"], table["normalized"]
    assert c["bic"] == nz["bic"] == classic.chi2["bic"] and nz["n"] == c["n"]
    np.testing.assert_allclose(nz["k_s"], np.array(c["k_s"]) * 2 * math.pi / (c["n"] + 2), rtol=1e-15)
    # K_S' 's Laplace width (the Jacobian of the map on classic's Laplace covariance) against the spread of K_S'
    # over classic's posterior draws (emcee), mapped draw by draw: equal within the draws' own uncertainty
    post = F.fit_material(data, F.FitConfig(posterior=True, max_steps=4000, seed=2))
    names = post.correlations["names"]
    draws = np.array(post.correlations["samples_thinned"])
    ks, u = draws[:, names.index("k_s.g")], draws[:, names.index("log10_n")]
    mapped = ks * 2 * math.pi / (10 ** u + 2)
    assert abs(nz["laplace"]["k_s"][1] / mapped.std() - 1) <= LAPLACE_VS_DRAWS, (nz["laplace"]["k_s"][1],
                                                                                   mapped.std(), len(mapped))
    assert table["blinn"]["bic"] > c["bic"] + FAM.BIC_MARGIN
    # Schlick's weight is ~1 where V.H ~ 1 (this scene's near-normal half-way angles): no better than classic
    assert table["schlick"]["bic"] >= c["bic"] - FAM.BIC_MARGIN
    assert c["residual"]["grazing"]["pixels"] == 0 and c["residual"]["grazing"]["relative_rms"] is None
    # the truth lies within 5 Laplace standard deviations of the classic optimum (noise only, sigma = 1e-3)
    assert abs(c["k_s"][1] - 0.3) <= 5 * c["laplace"]["k_s"][1]


def test_family_verdict_names_the_fix_only_when_it_wins_and_cuts_grazing():
    def rec(bic, grazing, n=20.0):
        return {"bic": bic, "n": n, "residual": {"all": {"relative_rms": 0.1, "pixels": 100},
                                                 "grazing": {"relative_rms": grazing, "pixels": 12}}}
    table = {"classic": rec(0.0, 0.40), "blinn": rec(-5.0, 0.39), "schlick": rec(-50.0, 0.12)}
    words = " ".join(FAM.family_sentences(table))
    assert "a fresnel term (schlick's, on k_s) would cut it to 12%" in words.lower() and "40%" in words
    table["schlick"] = rec(-50.0, 0.39)  # wins by BIC but does not cut the grazing residual
    assert "would cut" not in " ".join(FAM.family_sentences(table))
    table["schlick"] = rec(-9.0, 0.12)  # within the BIC margin
    assert "No variant" in " ".join(FAM.family_sentences(table))


def test_family_table_tool_bad_input(tmp_path):
    tool = os.path.join(ROOT, "tools", "family_table.py")
    r = subprocess.run([sys.executable, tool, str(tmp_path / "nope")], capture_output=True, text=True)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "not a directory" in r.stderr
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "fit.json").write_text("{not json")
    r = subprocess.run([sys.executable, tool, str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 1 and "cannot read fit.json" in r.stderr and r.stderr.count("\n") == 1


# ------------------------------------------------------------------------------- Blinn-Phong from Mitsuba
BLINN_TRUTH = PhongParams(k_d=[0.15, 0.1, 0.05], k_s=[0.5, 0.4, 0.3], shininess=80.0)
SUPERSAMPLE = 8  # the plugin-vs-caster check's k: the pixel-box quadrature error is below the reference noise
KS_TOL = 0.01  # relative, on K_S and K_D; measured: K_S -0.2% (1.1 Laplace sd), K_D -0.01%
N_TOL = 0.01  # relative, on n; measured -0.3% (3 Laplace sd: the k = 8 pixel quadrature)


@pytest.fixture(scope="module")
def blinn_scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("blinn")
    out = mp.export_fitted_xml(os.path.join(SCENES, "diffuse_sphere_point.xml"), {"clay": BLINN_TRUTH},
                               str(d / "blinn.xml"), variant="blinn")
    sc = load_scene(out, resolution=(64, 48))
    ref = render_reference(sc, integrator="direct", spp=256, batches=16, seed=5, cache=ReferenceCache(str(d / "c")))
    data = F.material_data(sc, compute_basis(sc, supersample=SUPERSAMPLE), ref, "clay", "direct")
    return sc, data


@pytest.mark.slow  # a Mitsuba reference and a k = 8 basis
def test_blinn_material_is_recovered_by_the_blinn_member(blinn_scene):
    sc, data = blinn_scene
    cfg = F.FitConfig(posterior=False)
    classic = F.fit_material(data, cfg)
    table = FAM.fit_family(data, classic, cfg, np.full(3, 0.04), np.zeros(data.n_pixels))
    b = table["blinn"]
    assert b["model"] == "D+S", b["model"]
    np.testing.assert_allclose(b["k_s"], BLINN_TRUTH.k_s, rtol=KS_TOL)
    assert abs(b["n"] / 80.0 - 1) <= N_TOL, b["n"]
    np.testing.assert_allclose(b["k_d"], BLINN_TRUTH.k_d, rtol=KS_TOL)
    # the reference is Blinn-Phong within its noise there, and classic Phong is worse by far more than the margin
    assert b["reduced_chi2_noise_only"] < 1.5
    assert table["classic"]["bic"] > b["bic"] + FAM.BIC_MARGIN
    assert "Blinn-Phong" in FAM.family_sentences(table)[0]
