"""`--spp auto`: the reference renders in doublings until another doubling would not change the fits. The answer
must not move against a fixed high-spp reference, the batches must be reused from the cache, and a Phong-exact
scene (where only noise limits the fit) must still recover K_D = rho / pi."""

import dataclasses
import math
import os

import numpy as np
import pytest

from phongval import pipeline
from phongval.pipeline import spp_auto

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
SMALL = pipeline.ValidateConfig(scene=pipeline.SceneOptions(resolution=(64, 48)),
                                fit=pipeline.FitOptions(walkers=16, steps=2000))
FIXED_SPP = 1024  # the fixed reference the auto run is compared with (issue 16 uses 2048 at full size)
KD_RTOL = 0.005  # issue 12's K_D = rho/pi tolerance for Phong-exact materials


def _cfg(tmp_path, material=None, **reference):
    return dataclasses.replace(SMALL, reference=dataclasses.replace(SMALL.reference, cache_dir=str(tmp_path / "c"),
                                                                    **reference),
                               fit=dataclasses.replace(SMALL.fit, material=material))


@pytest.mark.slow
def test_auto_gives_the_fixed_runs_answer_on_a_departing_material(tmp_path):
    """GGX plastic under a spot light: Phong departs far beyond the noise, so a few spp already settle it, and the
    optimum lies within the fixed 1024-spp run's 68% interval with the same model. (The scene's diffuse floor is
    Phong-exact, hence noise-limited: it alone would take the run to its cap, so the plastic is fitted alone.)"""
    scene = os.path.join(SCENES, "plastic_ggx_a0.15.xml")
    auto = pipeline.validate(scene, str(tmp_path / "auto"), _cfg(tmp_path, "plastic", spp="auto")).document
    fixed = pipeline.validate(scene, str(tmp_path / "fixed"),
                              _cfg(tmp_path, "plastic", spp=FIXED_SPP, batches=16)).document
    rec = auto["spp_auto"]
    assert rec["spp"] < FIXED_SPP and rec["rule"].startswith("every material settled"), rec["rule"]
    a, f = auto["materials"]["plastic"], fixed["materials"]["plastic"]
    assert a["model"] == f["model"]
    for key, post in (("k_d", "k_d.g"), ("k_s", "k_s.g")):
        lo, hi = f["posterior"][post]["ci68"]
        assert lo <= a["optimum"][key][1] <= hi, (key, a["optimum"][key][1], lo, hi)
    lo, hi = f["posterior"]["n"]["ci68"]
    assert lo <= a["optimum"]["n"] <= hi, (a["optimum"]["n"], lo, hi)


@pytest.mark.slow
def test_auto_reuses_cached_batches(tmp_path):
    """diffuse_room_point.xml (a closed diffuse room, path traced: the interreflection Phong's ambient stands for is
    not exact, and at 64x48 the noise still moves the fit) goes to its cap; a second run with a higher cap renders
    only the new batches and takes the earlier parts from the cache."""
    scene = os.path.join(SCENES, "diffuse_room_point.xml")
    first = pipeline.validate(scene, str(tmp_path / "a"), _cfg(tmp_path, spp="auto", max_spp=128)).document
    assert [st["spp"] for st in first["spp_auto"]["stages"]] == [64, 128]
    assert first["spp_auto"]["rule"].startswith("--max-spp 128 reached")
    second = pipeline.validate(scene, str(tmp_path / "b"), _cfg(tmp_path, spp="auto", max_spp=256)).document
    assert second["reference"]["spp"] == 256
    # the parts 64 + 64 spp come from the cache, as the first run rendered them; only the new 128 is rendered
    parts = second["reference"]["parts"]
    assert [p["spp"] for p in parts] == [64, 64, 128]
    assert [p["cache"] for p in parts] == ["hit", "hit", None]
    assert [p["key"] for p in parts[:2]] == [p["key"] for p in first["reference"]["parts"]]


@pytest.mark.slow
def test_phong_exact_materials_settle_by_precision_and_recover_rho_over_pi(tmp_path):
    """diffuse_sphere_point.xml (rho 0.5 floor, rho (0.7, 0.5, 0.3) clay, one point light, direct light): Phong is
    exact, so only the noise limits the fit, and its widths keep shrinking as 1/sqrt(spp) (the width rule never
    fires); at 64 spp both K_D are already known far better than AUTO_PRECISION, so the run stops at the first
    doubling by the precision rule, and each K_D equals rho/pi within issue 12's tolerance."""
    scene = os.path.join(SCENES, "diffuse_sphere_point.xml")
    doc = pipeline.validate(scene, str(tmp_path / "a"), _cfg(tmp_path, spp="auto", max_spp=2048)).document
    rec = doc["spp_auto"]
    assert [st["spp"] for st in rec["stages"]] == [64], rec["rule"]
    for name in ("floor_white", "clay"):
        assert "under 0.3%" in rec["stages"][0]["materials"][name]["settled"], rec["rule"]
    rho = {"floor_white": np.array([0.5, 0.5, 0.5]), "clay": np.array([0.7, 0.5, 0.3])}
    for name, r in rho.items():
        np.testing.assert_allclose(doc["materials"][name]["optimum"]["k_d"], r / np.pi, rtol=KD_RTOL,
                                   err_msg=name)


def test_combined_references_are_the_pooled_estimate():
    """Two references of 64 and 128 samples of the same pixels combine into the mean of all 192 samples, and the
    variance of that mean is sigma^2 / 192 when each part carries its exact sigma^2 / n (independent samples)."""
    from phongval.reference import Reference, combine_references

    rng = np.random.default_rng(5)
    sigma = rng.uniform(0.1, 2.0, (4, 5, 3))
    samples = rng.normal(1.0, sigma, (192, 4, 5, 3))
    a = Reference(samples[:64].mean(0), sigma ** 2 / 64, {"spp": 64, "batches": 8, "key": "a", "seed": 0})
    b = Reference(samples[64:].mean(0), sigma ** 2 / 128, {"spp": 128, "batches": 8, "key": "b", "seed": 8})
    c = combine_references([a, b])
    np.testing.assert_allclose(c.mean, samples.mean(0), rtol=1e-12)
    np.testing.assert_allclose(c.variance, sigma ** 2 / 192, rtol=1e-12)
    assert c.meta["spp"] == 192 and c.meta["batches"] == 16 and [p["key"] for p in c.meta["parts"]] == ["a", "b"]


def _fit(kd: float, width: float, share: float, later=()):
    """A FitResult carrying only what the settle rule reads: the optimum (K_D green), the 68% interval of K_D
    (width about the optimum), the noise's share of K_D's variance and its predicted shares after 1, 2, ... more
    doublings (`later`)."""
    from phongval.fitting import FitResult, FittedPhong

    post = {"k_d.g": {"ci68": [kd - width / 2, kd + width / 2]}}
    return FitResult(material="m", model="A+D", reason="", left_out={}, models={},
                     params=FittedPhong(model="A+D", k_a=0.1, k_d=kd, k_s=0.0, n=None, sigma_model=0.01),
                     posterior=post, correlations={},
                     chi2={"noise_share": {"k_d.g": share},
                           "noise_share_by_doubling": [{"k_d.g": x} for x in later]},
                     diagnostics={}, n_pixels=100, timings={}, ambient_kind="unit")


def test_settle_rule_is_the_move_one_more_doubling_can_make():
    """One more doubling renders as many new samples as all before: the optimum moves by half the difference of two
    independent noise parts, a normal move of sd sqrt(share / 2) standard deviations and mean size sqrt(share / pi).
    Settled when that mean is under AUTO_MOVE = 0.5 of the 68% half-width, i.e. share < pi 0.5^2 = 0.785: a share
    of 0.78 moves it 0.498 (settled), 0.79 0.501 (not)."""
    assert spp_auto.AUTO_MOVE == 0.5 and spp_auto.AUTO_NOISE_SHARE == pytest.approx(0.7853981634)
    assert spp_auto.settled(_fit(0.342, 0.0100, 0.78)) == ("one more doubling moves K_D 0.5 of its 68% half-width"
                                                           " on average (under 0.5)")
    assert spp_auto.settled(_fit(0.342, 0.0100, 0.79)) is None
    assert spp_auto.settled(_fit(0.342, 0.0100, 0.08)).startswith("one more doubling moves K_D 0.16 ")


def test_predicted_doublings_are_the_first_that_settle():
    """A fit's own prediction of its shares after d more doublings (fitting.summary.noise_shares at 0.5 ** d):
    the first d whose share is under AUTO_NOISE_SHARE, or whose 68% width, its noise part falling as 2^-d/2, is
    under AUTO_PRECISION of the value; None when none of the PREDICTED_DOUBLINGS does."""
    f = _fit(0.342, 0.0100, 0.95, later=[0.91, 0.83, 0.71, 0.55, 0.38, 0.23])
    assert spp_auto.predicted_doublings(f) == 3
    assert spp_auto.settled(f, 2) is None and spp_auto.settled(f, 3).startswith("one more doubling moves K_D 0.48")
    assert spp_auto.predicted_doublings(_fit(0.342, 0.0100, 0.99, later=[0.99] * 6)) is None
    # Phong-exact (share 1 throughout): the width falls as 2^-d/2 from 0.0016 / 0.342 = 0.47%; under 0.3% after
    # d = 2 (0.23%; 0.33% after one)
    assert spp_auto.predicted_doublings(_fit(0.342, 0.0016, 1.0, later=[1.0] * 6)) == 2


def test_precision_rule_settles_a_material_known_to_a_fraction_of_its_value():
    """AUTO_PRECISION = 0.3%: a 68% width of 0.0009 on K_D 0.342 (0.26%) settles even at the first doubling with
    the noise dominating (91% of the variance); 0.0011 (0.32%) does not."""
    assert spp_auto.AUTO_PRECISION == 0.003
    assert spp_auto.settled(_fit(0.342, 0.0009, 0.91)).endswith("under 0.3%")
    assert spp_auto.settled(_fit(0.342, 0.0011, 0.91)) is None


def test_noise_share_counts_the_pixels_that_fix_each_parameter():
    """Four pixels: D = 1 on pixels 0 and 1 only, one specular sample on pixels 2 and 3 only (1 - V.R = 0.1 and 0.2,
    so that K_S and n are told apart); their variances v1 (0, 1) and v2 (2, 3), measured weights, sigma_model^2 =
    s2, both v's on the likelihood's variance bins (exp of a multiple of 0.1, kept by the quantisation). The
    sandwich is then block-diagonal and, within each block, the weights are uniform, so by hand: K_D's share is
    v1 / (v1 + s2) = 0.5025, K_S's and n's v2 / (v2 + s2) = 0.9012 whatever their correlation, where the pixel
    average over all four would say 0.70 for each. (conductor_copper_directional at 80x60: a small pixel-average
    share hid a noise-limited K_S and n, whose optimum at 64 spp lay 20 sd from the fixed 2048-spp one.)"""
    from phongval import fitting as F

    v1, v2, s2 = math.exp(-9.2), math.exp(-7.0), 1e-4
    data = F.MaterialData(material="m", pixels=np.arange(4), y=np.full((4, 3), 0.3),
                          var=np.array([[v1] * 3, [v1] * 3, [v2] * 3, [v2] * 3]), A=np.zeros(3),
                          D=np.array([[1.0] * 3, [1.0] * 3, [0.0] * 3, [0.0] * 3]),
                          spix=np.array([2, 3]), h=np.array([[0.1], [0.2]]), w=np.ones((2, 1, 3)), ambient_kind="none")
    thetas = np.array([[0.0, 0.3, 0.5]] * 3)
    n = 10.0
    shares = F.noise_shares(data, thetas, math.log10(n), s2, data.specular(n), ["D", "S"])[0]
    assert abs(v1 / (v1 + s2) - 0.5025) < 1e-4 and abs(v2 / (v2 + s2) - 0.9012) < 1e-4  # the docstring's figures
    assert shares["k_d.g"] == pytest.approx(v1 / (v1 + s2), rel=1e-9)
    assert shares["k_s.g"] == pytest.approx(v2 / (v2 + s2), rel=1e-9)
    assert shares["n"] == pytest.approx(v2 / (v2 + s2), rel=1e-9)
    # with the noise halved (one more doubling) in v and in the likelihood's variances alike
    half = F.noise_shares(data, thetas, math.log10(n), s2, data.specular(n), ["D", "S"], scales=(0.5,))[0]
    assert half["k_d.g"] == pytest.approx(v1 / 2 / (v1 / 2 + s2), rel=1e-9)  # uniform weights in a block cancel


@pytest.mark.slow
def test_the_last_doublings_fits_get_the_posterior_a_new_fit_would(tmp_path):
    """--spp auto does not refit its final reference: the last doubling's fits (made without posterior and family)
    get the posterior and the model family. They must be exactly what a fresh fit of that reference gives, the same
    optimum, the same posterior draws (same seed, same start, same likelihood) and the same family table."""
    cfg = _cfg(tmp_path, "plastic", spp="auto", max_spp=128)
    scene = pipeline.load(os.path.join(SCENES, "plastic_ggx_a0.15.xml"), cfg.scene)
    ref, integrator, run, record = pipeline.auto_reference(scene, cfg)
    assert record["stages"][-1]["spp"] == int(ref.meta["spp"])
    fresh = pipeline.fit_scene(scene, ref, integrator, cfg)
    a, b = run.fits["plastic"], fresh.fits["plastic"]
    assert a.posterior, "the final fits carry a posterior"
    assert a.params == b.params and a.model == b.model
    for key in ("k_d.g", "k_s.g", "n", "log10_sigma_model"):
        assert a.posterior[key] == b.posterior[key], key
    assert {k: v for k, v in a.correlations.items() if k != "samples_thinned"} == \
        {k: v for k, v in b.correlations.items() if k != "samples_thinned"}
    np.testing.assert_array_equal(a.correlations["samples_thinned"], b.correlations["samples_thinned"])  # the draws
    assert a.diagnostics == b.diagnostics
    assert a.extra["family"] == b.extra["family"]
