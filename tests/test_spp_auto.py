"""`--spp auto`: the reference renders in doublings until another doubling would not change the fits. The answer
must not move against a fixed high-spp reference, the batches must be reused from the cache, and a Phong-exact
scene (where only noise limits the fit) must still recover K_D = rho / pi."""

import dataclasses
import os

import numpy as np
import pytest

from phongval import pipeline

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
def test_auto_reuses_cached_batches_and_phong_exact_recovers_rho_over_pi(tmp_path):
    """diffuse_sphere_point.xml (rho 0.5 floor, rho (0.7, 0.5, 0.3) clay, direct light): noise-limited, so the run
    goes to its cap; a second run with a higher cap renders only the new batches."""
    scene = os.path.join(SCENES, "diffuse_sphere_point.xml")
    first = pipeline.validate(scene, str(tmp_path / "a"), _cfg(tmp_path, spp="auto", max_spp=256)).document
    assert [st["spp"] for st in first["spp_auto"]["stages"]] == [64, 128, 256]
    assert first["spp_auto"]["rule"].startswith("--max-spp 256 reached")
    second = pipeline.validate(scene, str(tmp_path / "b"), _cfg(tmp_path, spp="auto", max_spp=512)).document
    assert second["reference"]["spp"] == 512
    # 256 spp = 32 batches of 8 were cached by the first run; only the 32 new ones are rendered
    assert second["reference"]["batches_cached"] == 256 // pipeline.AUTO_SPP_PER_BATCH
    rho = {"floor_white": np.array([0.5, 0.5, 0.5]), "clay": np.array([0.7, 0.5, 0.3])}
    for name, r in rho.items():
        np.testing.assert_allclose(second["materials"][name]["optimum"]["k_d"], r / np.pi, rtol=KD_RTOL,
                                   err_msg=name)
