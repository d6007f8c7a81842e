"""The pipeline's Python API: typed options in, data out, nothing printed; and validate's exit status."""

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from phongval import pipeline

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
# diffuse_sphere_point.xml: diffuse floor rho 0.5 and clay sphere rho (0.7, 0.5, 0.3) under one point light, path
# tracer with max_depth 2 (direct light only): Phong is exact there with K_D = rho / pi (mitsuba-facts.md, BSDFs)
RHO = {"floor_white": np.array([0.5, 0.5, 0.5]), "clay": np.array([0.7, 0.5, 0.3])}
KD_RTOL = 0.01
# RMS of (reference - Mitsuba(fitted Phong)) against the RMS of their combined sigma: the shared seeds make the
# difference's own noise far smaller (measured 0.11 here), and a 3% error in K_D gives 1.5
SPLIT_NOISE_FACTOR = 0.5  # 48x36 at 64 spp: the K_D error is a few 1e-3 (3 sigma of the posterior), well inside 1%

SMALL = pipeline.ValidateConfig(scene=pipeline.SceneOptions(resolution=(48, 36)),
                                reference=pipeline.ReferenceOptions(spp=64, batches=8),
                                fit=pipeline.FitOptions(walkers=16, steps=1000))


def test_defaults_are_the_command_lines():
    """The CLI takes its defaults from the option dataclasses, so a user of either gets the same run."""
    from phongval.cli.args import build_parser, validate_config

    args = build_parser().parse_args(["validate", "x.xml"])
    assert validate_config(args) == pipeline.ValidateConfig(
        reference=pipeline.ReferenceOptions(min_spp=pipeline.ReferenceOptions.min_spp))


def test_validate_returns_data_and_prints_nothing(tmp_path, capsys):
    cfg = dataclasses.replace(SMALL, reference=dataclasses.replace(SMALL.reference, cache_dir=str(tmp_path / "c")))
    scene = os.path.join(SCENES, "diffuse_sphere_point.xml")
    r = pipeline.validate(scene, str(tmp_path / "rep"), cfg)
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == ""  # the library returns; only the command line (phongval.cli) prints
    assert not r.reused and r.correspondence_passed and set(r.fits) == set(RHO)
    for name, rho in RHO.items():
        k_d = np.array(r.document["materials"][name]["optimum"]["k_d"])
        np.testing.assert_allclose(k_d, rho / np.pi, rtol=KD_RTOL, err_msg=name)
        assert r.document["materials"][name]["model"] == "D"
    # what made it: phongval's version and the commit of its source, against git's own answer
    import phongval

    head = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    made = r.document["provenance"]
    assert made["phongval"] == phongval.__version__ and made["commit"].split("-")[0] == head
    assert made["command"].startswith("phongval.pipeline.validate(")
    # the document is what fit.json holds
    on_disk = json.loads((tmp_path / "rep" / "fit.json").read_text())
    assert on_disk["run_key"] == r.document["run_key"] and set(on_disk["materials"]) == set(RHO)
    # the same inputs again: reused, nothing recomputed, the same document
    again = pipeline.validate(scene, str(tmp_path / "rep"), cfg)
    assert again.reused and again.fits == {} and again.document == on_disk
    # a changed setting is another run key
    other = dataclasses.replace(cfg, fit=dataclasses.replace(cfg.fit, steps=900))
    assert pipeline.run_key(scene, other) != r.document["run_key"]
    # ... but where the cache lives is not
    moved = dataclasses.replace(cfg, reference=dataclasses.replace(cfg.reference, cache_dir="/elsewhere"))
    assert pipeline.run_key(scene, moved) == r.document["run_key"]


def test_failed_correspondence_writes_the_report_and_exits_1(tmp_path):
    """degenerate_mesh.xml has NaN-normal triangles that Mitsuba renders black and the caster shades: the check
    fails, the report says so, and validate exits 1 (not 0 as if all were well)."""
    out = tmp_path / "rep"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    r = subprocess.run([sys.executable, "-m", "phongval", "validate",
                        os.path.join(SCENES, "extreme", "degenerate_mesh.xml"), "--resolution", "48x36", "--spp",
                        "16", "--batches", "4", "--steps", "300", "--out", str(out)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 1, r.stderr
    assert "phongval: error: correspondence check failed for degenerate_mesh" in r.stderr
    doc = json.loads((out / "fit.json").read_text())
    assert doc["correspondence"]["passed"] is False and doc["correspondence"]["mismatched_pixels"] > 0
    assert "FAIL" in r.stdout and (out / "index.html").is_file()
    assert doc["provenance"]["command"].startswith("phongval validate ") and "--spp 16" in doc["provenance"]["command"]


@pytest.mark.parametrize("make, field", [
    (lambda: pipeline.ReferenceOptions(spp=0), "ReferenceOptions.spp"),
    (lambda: pipeline.ReferenceOptions(batches=1), "ReferenceOptions.batches"),
    (lambda: pipeline.ReferenceOptions(integrator="bdpt"), "ReferenceOptions.integrator"),
    (lambda: pipeline.FitOptions(walkers=0), "FitOptions.walkers"),
    (lambda: pipeline.CasterOptions(supersample="many"), "CasterOptions.supersample"),
    (lambda: pipeline.SceneOptions(spot_falloff="cosine"), "SceneOptions.spot_falloff"),
    (lambda: pipeline.SceneOptions(resolution=(0, 10)), "SceneOptions.resolution"),
])
def test_bad_options_are_one_line_errors(make, field):
    """A Python user gets the command line's kind of error: one line naming the field and what was expected."""
    from phongval.errors import InputError

    with pytest.raises(InputError, match=f"^{field}: expected "):
        make()


def test_options_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        pipeline.FitOptions().walkers = 1


@pytest.mark.slow
def test_exact_split_of_a_phong_material_has_no_material_error(tmp_path):
    """The answer is known: when the 'physical' BSDF is the seed's Phong itself (the phongval_phong plugin, direct
    light), Mitsuba rendering the fitted Phong reproduces the reference, so the material part of the split is
    noise alone, and the caster (Phong-exact here) leaves little for transport either."""
    from phongval.reference.phong_bsdf import export_fitted_xml
    from phongval.scene import PhongParams

    scene = tmp_path / "phong_clay.xml"
    truth = PhongParams(k_d=0.1, k_s=0.4, shininess=20.0)
    export_fitted_xml(os.path.join(SCENES, "diffuse_sphere_point.xml"), {"clay": truth}, str(scene))
    cfg = dataclasses.replace(SMALL, reference=dataclasses.replace(SMALL.reference, spp=256, batches=16,
                                                                   cache_dir=str(tmp_path / "c")),
                              report=pipeline.ReportOptions(split=True))
    r = pipeline.validate(str(scene), str(tmp_path / "rep"), cfg)
    sp = r.document["materials"]["clay"]["split"]
    # the material part: the two renders' difference is their noise (shared seeds make it smaller, never larger)
    assert sp["material"]["rms"] <= SPLIT_NOISE_FACTOR * sp["material"]["noise_rms"], sp
    # the parts add up: total^2 = material^2 + transport^2 + cross term, and the shares sum to 1
    tot2 = sp["material"]["rms"] ** 2 + sp["transport"]["rms"] ** 2 + sp["cross_term"]
    assert tot2 == pytest.approx(sp["total"]["rms"] ** 2, rel=1e-9)
    assert sp["material"]["share"] + sp["transport"]["share"] == pytest.approx(1.0, abs=1e-12)
    o = r.document["materials"]["clay"]["optimum"]
    assert o["k_s"][1] == pytest.approx(0.4, rel=0.05) and o["n"] == pytest.approx(20.0, rel=0.05)
    assert (tmp_path / "rep" / "fitted.xml").is_file() and r.document["fitted_xml"] == "fitted.xml"


def test_a_generic_scene_file_is_named_after_its_folder():
    from phongval.pipeline.stages import scene_label

    assert scene_label("reference_scenes/public/cornell_box_forms/scene.xml") == "cornell_box_forms"
    assert scene_label("downloads/staircase/Scene.xml") == "staircase"
    assert scene_label("reference_scenes/diffuse_spot.xml") == "diffuse_spot"
    assert scene_label("scene.xml") == os.path.basename(os.getcwd())  # in the working folder: that folder's name
