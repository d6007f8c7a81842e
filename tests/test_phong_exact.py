"""Every Phong-exact material of every bundled scene (issue 12 item 3): a diffuse BSDF under delta lights with
direct lighting only (the `direct` integrator, or `path` with max_depth 2), floors included, fitted through the CLI
as a user would. Phong is exact there, so the fit must give K_D = rho / pi and model D; a specular term BIC would
add only to absorb Mitsuba's float32 bias is left out (2 of the 15 scenes need that rule at these sizes: with it
disabled they fit D+S)."""

from __future__ import annotations

import json
import math
import os

import pytest

from phongval import cli
from phongval.testing import KD_RTOL, phong_exact_materials  # K_D = rho / pi within 0.5%; rho from the XML

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
ISSUE_12_SCENE = "diffuse_mesh_two_lights.xml"  # its floor fitted K_D = 0, K_S = 1e16 (issue 12)
K_S_MAX_EXACT = 1.0  # where Phong is exact the true K_S is 0; a bias-absorbing term is far below 1 (issue 12)


CASES = [(name, mat, rho) for name in sorted(os.listdir(SCENES)) if name.endswith(".xml")
         for mat, rho in phong_exact_materials(os.path.join(SCENES, name)).items()]


def test_the_case_list_covers_floors_and_objects():
    # guards the selector itself, against a count by hand from the XML: of the 20 bundled scenes, 5 are not
    # Phong-exact (area_light_room, diffuse_room_point, glass_mirror and plastic_and_clay_room trace max_depth
    # 6-8; roughconductor_directional has a constant emitter); the other 15 hold 20 diffuse materials (15 floors,
    # 5 clay objects)
    assert len({c[0] for c in CASES}) == 15 and len(CASES) == 20, CASES
    assert sum(c[1] == "floor_white" for c in CASES) == 15
    assert ("diffuse_mesh_two_lights.xml", "floor_white", [0.5, 0.5, 0.5]) in CASES  # issue 12's floor


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return str(tmp_path_factory.mktemp("refcache"))


@pytest.mark.parametrize("name", sorted({c[0] for c in CASES}))
def test_phong_exact_material_gives_rho_over_pi_and_model_d(tmp_path, monkeypatch, cache_dir, name):
    monkeypatch.setenv("PHONGVAL_CACHE", cache_dir)
    out = tmp_path / "fit.json"
    # small images, except issue 12's own case at the scene's own 160x120 (at 64x48 its floor fitted right before
    # the fix too; the clay spheres of diffuse_directional and diffuse_spot fitted D+S with K_S ~ 1e-4 there)
    res = [] if name == ISSUE_12_SCENE else ["--resolution", "64x48"]
    assert cli.main(["fit", os.path.join(SCENES, name), *res, "--spp", "256", "--batches", "16", "--no-posterior",
                     "--out", str(out)]) == 0
    fitted = json.loads(out.read_text())["materials"]
    for _, mat, rho in (c for c in CASES if c[0] == name):
        m = fitted[mat]
        kd = m["optimum"]["k_d"]
        for c in range(3):
            assert kd[c] == pytest.approx(rho[c] / math.pi, rel=KD_RTOL), (mat, c, kd, m["model"])
        # issue 12: a K far outside the prior box (K_S = 1e16, 4.5e21) is never a fitted value
        assert m["model"] == "D" or max(m["optimum"]["k_s"]) < K_S_MAX_EXACT, (mat, m["model"], m["optimum"])
        d = m["diagnostics"]
        # model D: a specular term BIC keeps only to absorb Mitsuba's float32 bias (under
        # fitting.summary.TINY_SPECULAR of the diffuse signal, n unconstrained) is left out, and left_out says why
        # (fitting.fit._without_a_bias_lobe)
        assert m["model"] == "D", (mat, m["model"], m["left_out"], d.get("specular_fraction"))
        assert not d["flags"], (mat, d["flags"])


def test_small_size_spp_auto_floor_is_not_fitted_outside_the_prior_box(tmp_path, monkeypatch, cache_dir):
    # issue 12 at small size, the command a user runs (spp auto, the default): the floor fitted D+S with
    # K_S = 4.509e21, n = 67.15 (`phongval validate reference_scenes/diffuse_mesh_two_lights.xml --resolution 48x36
    # --out DIR --no-posterior` before the prior-box filter); D+S's optimum lies outside the prior box
    # (K <= fitting.K_MAX = 1e6), so it is no candidate and the reason names it
    monkeypatch.setenv("PHONGVAL_CACHE", cache_dir)
    out = tmp_path / "dm"
    assert cli.main(["validate", os.path.join(SCENES, ISSUE_12_SCENE), "--resolution", "48x36", "--out", str(out),
                     "--no-posterior"]) == 0
    floor = json.loads((out / "fit.json").read_text())["materials"]["floor_white"]
    assert floor["model"] == "D" or max(floor["optimum"]["k_s"]) < K_S_MAX_EXACT, (floor["model"], floor["optimum"])
    for c in range(3):
        assert floor["optimum"]["k_d"][c] == pytest.approx(0.5 / math.pi, rel=KD_RTOL)
    # the rejected model is named with its out-of-box K, in the reason and in what was left out
    assert "D+S (K_S = " in floor["model_reason"] and "outside the prior box" in floor["model_reason"], floor
    assert "outside the prior box: K_S = " in floor["left_out"]["k_s, n"], floor["left_out"]
