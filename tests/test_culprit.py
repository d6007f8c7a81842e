"""Who departs (phongval.analysis.culprit): each rule of its decision order on a fit built to satisfy it, the
expected culprit read off the rule itself; and the Phong parameters to take where the transport departs."""

import math
import types

import numpy as np
import pytest

from phongval.analysis.culprit import INTRINSIC_EXACT, K_D_OFF, SPLIT_SHARE, culprit_of
from phongval.fitting.params import FittedPhong

RHO_OVER_PI = np.array([0.6, 0.5, 0.4]) / math.pi  # a Lambertian's exact K_D


def _fit(k_d=(0.3, 0.25, 0.2), k_s=0.0, n=None, chi=8.0, k_d_sd=1e-4):
    model = "A+D+S" if n is not None else "A+D"
    return types.SimpleNamespace(
        model=model, chi2={"reduced_chi2_noise_only": chi}, n_pixels=500,
        params=FittedPhong(model=model, k_a=0.01, k_d=list(k_d), k_s=k_s, n=n, sigma_model=0.01),
        posterior={"k_d.g": {"std": k_d_sd}})


DEP = types.SimpleNamespace(metrics={"smape": 0.1})  # a residual of 5% of the signal


def _lobe(rel):
    return {"intrinsic": {"phong": {"k_d": [0.1, 0.1, 0.1], "k_s": [0.5, 0.5, 0.5], "n": 40.0,
                                    "nongrazing_relative_rms": rel}}}


def test_within_the_noise_nothing_departs():
    c = culprit_of(_fit(chi=1.1), DEP, within_noise=True, lambertian=False, lobe=_lobe(0.6))
    assert c.culprit == "none" and c.sentence.startswith("Phong (A+D) reproduces this material within the")
    assert c.take is None


def test_a_lambertian_that_departs_is_the_transport_and_rho_over_pi_is_the_answer():
    c = culprit_of(_fit(k_d=2 * RHO_OVER_PI, n=0.3, k_s=0.01), DEP, within_noise=False, lambertian=True,
                   exact_k_d=RHO_OVER_PI)
    assert (c.culprit, c.decided_by) == ("transport", "lambertian")
    assert c.sentence.startswith("Phong is exact for this material (a Lambertian BSDF")
    assert "2x the exact one" in c.sentence and "a K_S lobe" in c.sentence
    np.testing.assert_allclose(c.take["k_d"], RHO_OVER_PI, rtol=1e-12)
    assert c.take["k_s"] == [0.0, 0.0, 0.0] and c.take["n"] is None
    assert c.numbers["scene_fit_k_d_ratio"] == pytest.approx(2.0, rel=1e-12)


def test_a_lambertian_lit_by_the_ambient_alone_says_k_d_was_not_measured():
    # a constant environment is Phong's ambient light: no other light reaches the material, the fit is model A and
    # K_D is left out (fitting.selection.available_terms), which the sentence must not read as K_D = 0x rho/pi
    why = "no light source other than the ambient reaches the material's pixels (the diffuse basis is 0)"
    f = _fit(k_d=(0.0, 0.0, 0.0))
    f.model, f.left_out = "A", {"k_d": why}
    c = culprit_of(f, DEP, within_noise=False, lambertian=True, exact_k_d=RHO_OVER_PI)
    assert (c.culprit, c.decided_by) == ("transport", "lambertian")
    assert "0x the exact one" not in c.sentence and "which the fit's K_A absorbs" in c.sentence
    assert "its K_D is left out, not measured as 0: " + why in c.sentence
    np.testing.assert_allclose(c.take["k_d"], RHO_OVER_PI, rtol=1e-12)


@pytest.mark.parametrize("ratio, culprit", [(1.38, "transport"), (1 + K_D_OFF / 2, "none")])
def test_a_lambertian_within_the_noise_with_another_k_d_absorbed_the_transport(ratio, culprit):
    c = culprit_of(_fit(k_d=ratio * RHO_OVER_PI, chi=1.5), DEP, within_noise=True, lambertian=True,
                   exact_k_d=RHO_OVER_PI)
    assert c.culprit == culprit
    if culprit == "transport":
        assert "within the reference noise" in c.sentence and "only because" in c.sentence


def test_a_textured_lambertian_takes_the_texture_scale():
    c = culprit_of(_fit(k_d=[0.4] * 3), DEP, within_noise=False, lambertian=True, exact_k_d=1 / math.pi,
                   textured=True)
    assert c.culprit == "transport" and "scale 1/pi" in c.sentence
    np.testing.assert_allclose(c.take["k_d"], [1 / math.pi] * 3, rtol=1e-12)


@pytest.mark.parametrize("rel, light, culprit", [
    (INTRINSIC_EXACT / 2, None, "transport"),  # nearly Phong in BSDF space
    (INTRINSIC_EXACT * 1.5, None, "material"),  # the threshold itself decides
    (0.6, None, "material"),
    (0.6, {"excess": 0.04}, "both"),  # environment lighting off by 4% beyond the noise against a 5% residual
    (0.6, {"excess": 0.01}, "material"),  # 1% cannot account for a 5% residual
])
def test_the_intrinsic_fit_decides_for_other_bsdfs(rel, light, culprit):
    c = culprit_of(_fit(n=40.0, k_s=0.3), DEP, within_noise=False, lambertian=False, lobe=_lobe(rel),
                   lighting_error=light)
    assert c.culprit == culprit, c.sentence
    assert c.take == ({"k_d": [0.1, 0.1, 0.1], "k_s": [0.5, 0.5, 0.5], "n": 40.0,
                       "source": "the intrinsic fit (classic Phong fitted to the BSDF in BSDF space)"}
                      if culprit == "transport" else None)


@pytest.mark.parametrize("m, t, culprit", [
    (SPLIT_SHARE + 0.1, 1 - SPLIT_SHARE - 0.1, "material"),
    (1 - SPLIT_SHARE - 0.1, SPLIT_SHARE + 0.1, "transport"),
    (0.5, 0.5, "both"),
    (1.5, 1.2, "transport"),  # the parts cancel: the fit absorbed transport
])
def test_the_exact_split_decides_where_it_ran(m, t, culprit):
    split = {"material": {"share": m}, "transport": {"share": t}}
    # the split outranks the intrinsic fit and the Lambertian rule
    c = culprit_of(_fit(), DEP, within_noise=False, lambertian=True, exact_k_d=RHO_OVER_PI, lobe=_lobe(0.01),
                   split=split)
    assert (c.culprit, c.decided_by) == (culprit, "split")


def test_without_a_measure_the_culprit_is_undetermined_and_says_what_would_tell():
    c = culprit_of(_fit(n=40.0, k_s=0.3), DEP, within_noise=False, lambertian=False)
    assert c.culprit == "undetermined" and "--split" in c.sentence
    assert set(c.to_dict()) == {"culprit", "decided_by", "sentence", "numbers", "take"}


def test_a_lambertian_fitted_as_the_ambient_term_alone_is_judged_by_its_k_a():
    # under a constant unoccluded sky A and D predict the same image; model A with K_A = rho/pi is the exact answer
    fit = _fit(k_d=(0.0, 0.0, 0.0), chi=1.0)
    fit.model = "A"
    fit.params = FittedPhong(model="A", k_a=list(RHO_OVER_PI), k_d=0.0, k_s=0.0, n=None, sigma_model=0.0)
    c = culprit_of(fit, DEP, within_noise=True, lambertian=True, exact_k_d=RHO_OVER_PI)
    assert c.culprit == "none"
    fit.params = FittedPhong(model="A", k_a=list(1.5 * RHO_OVER_PI), k_d=0.0, k_s=0.0, n=None, sigma_model=0.0)
    assert culprit_of(fit, DEP, within_noise=True, lambertian=True, exact_k_d=RHO_OVER_PI).culprit == "transport"
