"""Departure analysis, reports and `phongval validate` end to end."""

import json
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from phongval.analysis import angle_bins, image_metrics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")


def test_image_metrics_closed_forms():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0.1, 1.0, (24, 32, 3))
    same = image_metrics(ref, ref)
    assert same["rmse"] == 0 and same["smape"] == 0 and same["rel_mse"] == 0
    assert same["flip"] == pytest.approx(0, abs=1e-6) and same["ciede2000"] == pytest.approx(0, abs=1e-6)
    # a constant offset delta: RMSE = delta exactly
    assert image_metrics(ref, ref + 0.05)["rmse"] == pytest.approx(0.05, rel=1e-12)
    # twice the reference: SMAPE = 2|r| / (|r| + 2|r|) = 2/3 for every pixel
    assert image_metrics(ref, 2 * ref)["smape"] == pytest.approx(2 / 3, rel=1e-12)
    # a mask restricts every metric to its pixels
    mask = np.zeros(ref.shape[:2], bool)
    mask[:12] = True
    test = ref.copy()
    test[12:] += 1.0
    m = image_metrics(ref, test, mask)
    assert m["rmse"] == 0 and m["smape"] == 0
    assert image_metrics(ref, test)["flip"] > 0.01  # FLIP sees the change where it is


def test_flip_of_a_very_dark_or_black_reference_does_not_end_the_process():
    """flip-evaluator exits the interpreter (status 255, "Start exposure must be smaller than stop exposure!") when
    the reference's largest luminance is below its clamped median (~1.25e-7): issue 25's abort after every fit. A
    reference that dark is scaled, both images alike; HDR-FLIP compares them at exposures 2^c, so the error equals
    that of the same pair scaled to ordinary radiance (the independent value here). A black reference gives NaN."""
    from phongval.analysis.departure import flip_map

    rng = np.random.default_rng(1)
    ref = rng.uniform(0.1, 1.0, (24, 32, 3))
    test = ref * rng.uniform(0.8, 1.2, ref.shape)
    ordinary = flip_map(ref, test)
    dark = flip_map(1e-9 * ref, 1e-9 * test)  # before the fix this call ended pytest itself
    np.testing.assert_allclose(dark, ordinary, atol=1e-5)
    assert np.all(np.isnan(flip_map(np.zeros_like(ref), test)))


def test_image_metrics_count_nonfinite_pixels_and_leave_them_out():
    """A NaN or an infinity is neither averaged as 0 nor allowed to poison a metric: the metrics equal those of the
    same images with those pixels masked out, and the count says how many there were."""
    rng = np.random.default_rng(1)
    ref = rng.uniform(0.1, 1.0, (24, 32, 3))
    test = ref + 0.05
    test[3, 4, 1] = np.nan
    test[10, 20] = np.inf
    ref[5, 6, 2] = -np.inf
    m = image_metrics(ref, test)
    assert m["nonfinite_pixels"] == 3
    assert m["rmse"] == pytest.approx(0.05, rel=1e-12)  # the finite pixels' offset, exactly
    keep = np.ones(ref.shape[:2], bool)
    keep[3, 4] = keep[10, 20] = keep[5, 6] = False
    fine = image_metrics(np.where(np.isfinite(ref), ref, 0), np.where(np.isfinite(test), test, 0), keep)
    for k in ("rmse", "rel_mse", "smape", "ciede2000"):
        assert m[k] == pytest.approx(fine[k], rel=1e-12), k


def test_angle_bins_count_and_average():
    angle = np.array([[5.0, 15.0, 15.0, 95.0]])
    residual = np.array([[[1, 1, 1], [2, 2, 2], [4, 4, 4], [0, 0, 0]]], float)
    sigma = np.ones_like(residual)
    ref = np.ones_like(residual)
    b = angle_bins(angle, residual, sigma, ref, np.ones((1, 4), bool), bin_deg=10)
    assert b["count"][:2] == [1, 2] and b["count"][9] == 1
    assert b["mean_residual"][1] == pytest.approx(3.0)  # (2 + 4) / 2
    assert b["rms_sigma"][1] == pytest.approx(math.sqrt((4 + 16) / 2))


def test_validate_end_to_end(tmp_path):
    out = tmp_path / "rep"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    r = subprocess.run([sys.executable, "-m", "phongval", "validate",
                        os.path.join(SCENES, "roughplastic_sphere_spot.xml"), "--resolution", "64x48", "--spp", "64",
                        "--batches", "8", "--steps", "1000", "--out", str(out)], capture_output=True, text=True,
                       env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "blue_plastic" in r.stdout and "report:" in r.stdout and "correspondence: 0 mask" in r.stdout
    for f in ("index.html", "index.md", "fit.json", "materials.mtl", "blue_plastic.html", "blue_plastic.md",
              "blue_plastic_files/strip.png", "blue_plastic_files/angles.png", "blue_plastic_files/corner.png"):
        assert (out / f).is_file(), f
    doc = json.loads((out / "fit.json").read_text())
    mat = doc["materials"]["blue_plastic"]
    assert set(mat["departure"]["metrics"]) == {"rmse", "rel_mse", "smape", "flip", "ciede2000", "nonfinite_pixels"}
    assert mat["departure"]["metrics"]["nonfinite_pixels"] == 0
    assert doc["correspondence"]["passed"] and doc["timings"]["total_s"] > 0
    # each figure is stored once: the HTML page links the PNGs of blue_plastic_files/ that the Markdown page shows
    # (every one of them but the index's thumbnail), and nothing outside the folder; only the viewer's source
    # images are inside the page
    page = (out / "blue_plastic.html").read_text()
    linked = re.findall(r"src='(?!data:)([^']*)'", page)
    figures = sorted(p.name for p in (out / "blue_plastic_files").iterdir() if p.name != "thumb.png")
    assert sorted(linked) == sorted(f"blue_plastic_files/{f}" for f in figures), (linked, figures)
    md = (out / "blue_plastic.md").read_text()
    assert all(f"]({f})" in md for f in linked) and "http" not in page
    assert page.count("src='data:image/png;base64,") == 3  # the viewer's reference, Phong and mask
    # posterior samples: in the binary file beside fit.json, not in it (float32, the columns are correlations.names)
    from phongval.pipeline.fit_json import read_samples
    assert "samples_thinned" not in mat["correlations"] and "posterior_samples.npz" in doc["files"]
    draws = read_samples(str(out / "fit.json"), doc)["blue_plastic"]
    assert draws.dtype == np.float32 and draws.shape == (mat["correlations"]["samples"]["rows"],
                                                          len(mat["correlations"]["names"]))
    lo, hi = mat["posterior"]["k_d.g"]["ci95"]
    inside = np.mean((draws[:, mat["correlations"]["names"].index("k_d.g")] >= lo)
                     & (draws[:, mat["correlations"]["names"].index("k_d.g")] <= hi))
    assert inside > 0.9  # the samples are the posterior's: ~95% inside its own 95% interval
    # PNG figures at most MAX_FIGURE_WIDTH wide
    import OpenImageIO as oiio

    from phongval.plots.figure import MAX_FIGURE_WIDTH
    for png in (out / "blue_plastic_files").iterdir():
        assert oiio.ImageInput.open(str(png)).spec().width <= MAX_FIGURE_WIDTH
    # MTL: Kd = pi K_D (albedo convention), Ns = n
    mtl = (out / "materials.mtl").read_text()
    block = mtl.split("newmtl blue_plastic")[1]
    kd = [float(v) for v in re.search(r"Kd (\S+) (\S+) (\S+)", block).groups()]
    np.testing.assert_allclose(kd, np.pi * np.array(mat["optimum"]["k_d"]), rtol=1e-5)
    assert float(re.search(r"Ns (\S+)", block).group(1)) == pytest.approx(mat["optimum"]["n"], rel=1e-5)


def test_validate_reuses_results_of_unchanged_inputs(tmp_path, monkeypatch, capsys):
    # in this process (phongval.cli.main, the command line's own entry point): what is tested is the run key, not
    # the process boundary
    import shutil

    from phongval import cli

    scene = tmp_path / "s.xml"
    shutil.copy(os.path.join(SCENES, "diffuse_spot.xml"), scene)
    out = tmp_path / "rep"
    monkeypatch.setenv("PHONGVAL_CACHE", str(tmp_path / "cache"))
    base = ["validate", str(scene), "--resolution", "40x30", "--spp", "16", "--batches", "4", "--steps", "500",
            "--out", str(out)]

    def run(*extra):
        capsys.readouterr()
        code = cli.main(base + list(extra))
        captured = capsys.readouterr()
        assert code == 0, captured.err
        return captured.out

    first = run()
    stamp = (out / "fit.json").stat().st_mtime_ns
    again = run()
    assert "up to date" in again and (out / "fit.json").stat().st_mtime_ns == stamp
    assert first.splitlines()[0] == again.splitlines()[0]  # the same table is printed
    assert "up to date" not in run("--force")  # --force redoes the work
    assert "up to date" not in run("--spp", "32")  # a changed setting
    scene.write_text(scene.read_text().replace('value="0.2, 0.6, 0.4"', 'value="0.2, 0.6, 0.5"'))
    assert "up to date" not in run("--spp", "32")  # a changed scene file
    (out / "clay.html").unlink()
    assert "up to date" not in run("--spp", "32")  # a missing report file


SKY_RHO = 0.6  # the sphere's diffuse reflectance in SKY (a constant sky of radiance SKY_L, direct integrator)
SKY_L = (0.7, 0.5, 0.3)
SKY = f"""<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world"><lookat origin="0, 0, 6" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="36"/></film>
    </sensor>
    <shape type="sphere"><float name="radius" value="1.2"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="{SKY_RHO}"/></bsdf></shape>
    <emitter type="constant"><rgb name="radiance" value="{', '.join(map(str, SKY_L))}"/></emitter>
</scene>
"""
# Mitsuba's direct integrator samples the sky with one light sample per camera sample, a relative standard deviation
# of about 2 per sample (measured: 6.5% over 16 pixels x 64 spp). Over the sphere's ~1000 pixels at 512 spp that is
# 0.3% on K_A, so the 1% bound is over 3 standard deviations
SKY_SPP = 512
KA_RTOL = 0.01


def test_a_material_lit_by_a_constant_sky_alone_is_fitted_as_the_ambient_term(tmp_path):
    # a convex diffuse object under a uniform sky of radiance L sees the whole unoccluded hemisphere: Mitsuba's
    # radiance is rho L, and the seed's K_A I_AL with phongval's I_AL = pi L (phongval.scene) gives K_A = rho / pi
    # with no other light (model A). This material was once refused as "no light reaches its pixels".
    path = tmp_path / "sky.xml"
    path.write_text(SKY)
    out = tmp_path / "rep"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    r = subprocess.run([sys.executable, "-m", "phongval", "validate", str(path), "--spp", str(SKY_SPP), "--batches", "8",
                        "--no-posterior", "--out", str(out)], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "fit.json").read_text())
    assert doc["not_fitted"] == {}
    (name, mat), = doc["materials"].items()
    assert mat["model"] == "A"
    np.testing.assert_allclose(mat["optimum"]["k_a"], SKY_RHO / np.pi, rtol=KA_RTOL)
    assert mat["optimum"]["k_d"] == [0.0, 0.0, 0.0]
    # fitted.xml: Mitsuba lights the scene with the sky, so the plugin carries K_A as its K_D
    assert f'name="k_d" value="{mat["optimum"]["k_a"][0]!r}' in (out / "fitted.xml").read_text()


# the walls and the clay of the bundled room are Lambertian (reference_scenes/plastic_and_clay_room.xml: reflectance
# 0.6 grey and (0.7, 0.5, 0.3)); the caster's one bounce misses the room's interreflection, which their scene fits
# absorb into K_A, K_D and a lobe
ROOM_RHO = {"walls": [0.6, 0.6, 0.6], "clay": [0.7, 0.5, 0.3]}


def test_a_lambertian_in_a_room_blames_the_transport_and_gives_rho_over_pi(tmp_path):
    from cli_here import run_here

    out = tmp_path / "rep"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    r = run_here(["validate", os.path.join(SCENES, "plastic_and_clay_room.xml"), "--resolution", "64x48", "--spp",
                  "32", "--steps", "500", "--out", str(out)], tmp_path, env)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "fit.json").read_text())
    index = (out / "index.md").read_text()
    for name, rho in ROOM_RHO.items():
        v = doc["materials"][name]["verdict"]
        assert (v["culprit"], v["decided_by"]) == ("transport", "lambertian"), v["sentence"]
        np.testing.assert_allclose(v["take"]["k_d"], np.array(rho) / math.pi, rtol=1e-6)  # float32 scene values
        assert doc["materials"][name]["optimum"]["k_d"][1] > 1.05 * rho[1] / math.pi  # the scene fit absorbed it
        page = (out / f"{name}.html").read_text()
        # the warnings box comes first, then the verdict, whose first sentence is the culprit's
        box, first = page.find("class='pv-warnings'"), page.find("<p class='verdict'>")
        assert 0 < box < first, (box, first)
        assert page[first:].startswith("<p class='verdict'>Phong is exact for this material (a Lambertian BSDF")
        row = next(line for line in index.splitlines() if f"[{name}]" in line)
        assert row.split("|")[3].strip() == "transport"
        # materials.mtl exports the material's own Phong (MTL's Kd is the albedo rho), the scene fit as a comment
        block = (out / "materials.mtl").read_text().split(f"newmtl {name}\n")[1].split("newmtl")[0]
        kd = [float(x) for x in re.search(r"^Kd (\S+) (\S+) (\S+)$", block, re.M).groups()]
        np.testing.assert_allclose(kd, rho, rtol=1e-5)
        assert "# the material's own Phong (exact for a Lambertian BSDF); the scene fit" in block

    # validations in a user's CI: the same folder again (reused, nothing redone) with exit conditions
    def again(*extra):
        return run_here(["validate", os.path.join(SCENES, "plastic_and_clay_room.xml"), "--resolution", "64x48",
                         "--spp", "32", "--steps", "500", "--out", str(out), *extra], tmp_path, env)
    r = again("--fail-on", "transport")
    assert r.returncode == 3 and "walls (transport)" in r.stderr, r.stderr
    assert again("--fail-on", "material").returncode == (3 if any(
        m["verdict"]["culprit"] in ("material", "both", "undetermined") for m in doc["materials"].values()) else 0)
    worst = max(e["departure_value"] for e in doc["index_entries"] if e.get("departure_value") is not None)
    assert again("--fail-above", f"{worst * 1.01:.6g}").returncode == 0
    assert again("--fail-above", f"{worst * 0.99:.6g}").returncode == 3
    r = again("--fail-above", "-1")
    assert r.returncode != 0 and "--fail-above -1.0: expected a fraction >= 0" in r.stderr


def test_several_scenes_get_a_top_index_and_scene_indexes_that_link_up(tmp_path):
    from cli_here import run_here
    from PIL import Image

    out = tmp_path / "reps"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    scenes = [os.path.join(SCENES, f"{n}.xml") for n in ("diffuse_spot", "diffuse_directional")]
    r = run_here(["validate", *scenes, "--resolution", "32x24", "--spp", "8", "--no-posterior", "--out", str(out)],
                 tmp_path, env)
    assert r.returncode == 0, r.stderr
    top = (out / "index.html").read_text()
    for label in ("diffuse_spot", "diffuse_directional"):
        doc = json.loads((out / label / "fit.json").read_text())
        for name in doc["materials"]:
            assert f"href='{label}/{name}.html'" in top  # every material of every scene, linked from the top
        page = (out / label / "index.html").read_text()
        assert f"<h1>phongval report: {label}</h1>" in page and "href='../index.html'" in page
        assert "src='scene.png'" in page
        assert Image.open(out / label / "scene.png").size == (32, 24)  # the whole frame, at its own size
