"""`phongval render` as a user runs it: outputs, and one-line errors with a non-zero exit and nothing written."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from cli_here import run_here

from phongval.caster import render
from phongval.imageio import read_exr, srgb_encode
from phongval.scene import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "reference_scenes", "diffuse_sphere_point.xml")
EXR_TOL = 1e-6  # EXR stores float32: relative rounding of float64 radiance
KD_DEFINE_RTOL = 5e-3  # K_D = rho / pi where Phong is exact: the 0.5% of issue 12's Phong-exact checks


def run_process(*args, cwd=None):
    """`python -m phongval ARGS` as a user starts it (the render modes: the whole path from the shell)."""
    return subprocess.run([sys.executable, "-m", "phongval", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def run(*args, cwd=None):
    """phongval.cli.main(ARGS) in this process (cli_here.run_here): exit code, stdout and stderr, without a new
    Python importing Mitsuba, drjit and numba for each case."""
    return run_here(list(args), cwd or os.getcwd(), dict(os.environ))


@pytest.mark.parametrize("mode", ["lit", "unlit", "wireframe"])
def test_render_modes_write_png_and_exr(tmp_path, mode):
    exr = tmp_path / f"{mode}.exr"
    png = tmp_path / "sub" / f"{mode}.png"  # a missing output folder is created
    for out in (exr, png):
        r = run_process("render", SCENE, "--mode", mode, "--supersample", "2", "--resolution", "40x30", "--out",
                        str(out))
        assert r.returncode == 0, r.stderr
        assert out.is_file()
    img, channels, meta = read_exr(str(exr))
    assert channels == ["R", "G", "B"] and img.shape == (30, 40, 3)
    ref = render(load_scene(SCENE, resolution=(40, 30)), mode, supersample=2)
    np.testing.assert_allclose(img, ref, rtol=EXR_TOL, atol=EXR_TOL * ref.max())
    assert meta["phongval:mode"] == mode
    if mode == "lit":
        # PNG is the sRGB encoding of the same radiance, 8 bits
        import OpenImageIO as oiio
        buf = oiio.ImageBuf(str(png))
        px = np.asarray(buf.get_pixels(oiio.UINT8)).astype(float)
        assert np.abs(px - np.round(srgb_encode(ref) * 255)).max() <= 1


def test_params_file_changes_the_material(tmp_path):
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"materials": {"clay": {"k_d": [0, 0, 0], "k_a": 0}}}))
    out = tmp_path / "o.exr"
    assert run("render", SCENE, "--params", str(params), "--resolution", "40x30", "--out", str(out)).returncode == 0
    img, _, _ = read_exr(str(out))
    scene = load_scene(SCENE, resolution=(40, 30))
    base = render(scene)
    ball = scene.material_index("clay")
    from phongval.caster import RayCaster
    g = RayCaster(scene).primary(1)
    on_ball = (g.material == ball).reshape(30, 40)
    assert on_ball.any()
    assert np.all(img[on_ball] == 0)  # K_D = K_A = K_S = 0 on the sphere: black
    np.testing.assert_allclose(img[~on_ball], base[~on_ball], rtol=EXR_TOL, atol=1e-7)  # the floor unchanged


BAD_XML = {
    "syntax": '<scene version="3.0.0"><shape type="sphere"></scene>',
    "plugin": '<scene version="3.0.0"><shape type="sphere"><bsdf type="phong"/></shape></scene>',
    "mesh": '<scene version="3.0.0"><shape type="ply"><string name="filename" value="missing.ply"/></shape></scene>',
    "resolution": '<scene version="3.0.0"><sensor type="perspective"><film type="hdrfilm">'
                  '<integer name="width" value="0"/></film></sensor></scene>',
}


@pytest.mark.parametrize("case,expect", [("syntax", "mismatch"), ("plugin", '"phong"'), ("mesh", "missing.ply"),
                                         ("resolution", "bad.xml")])
def test_bad_scenes_give_one_line_and_no_output(tmp_path, case, expect):
    xml = tmp_path / "bad.xml"
    xml.write_text(BAD_XML[case])
    out = tmp_path / "o.png"
    r = run("render", str(xml), "--out", str(out))
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("phongval: error: "), r.stderr
    assert expect in lines[0] and "bad.xml" in lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == [xml]  # nothing half-written


@pytest.mark.parametrize("args,expect", [
    (["render", "nope.xml", "--out", "o.png"], "nope.xml: scene file not found"),
    (["render", SCENE, "--out", "o.tiff"], "expected a file ending in .exr"),
    (["render", SCENE, "--params", "missing.json", "--out", "o.png"], "missing.json: parameter file not found"),
    (["render", SCENE, "--out", "/proc/version/o.png"], "cannot create output folder"),
])
def test_bad_arguments_give_one_line(tmp_path, args, expect):
    r = run(*args, cwd=tmp_path)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and expect in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("content,expect", [
    ("{not json", "not valid JSON"),
    ('{"materials": {"nosuch": {"k_d": 0.1}}}', "'nosuch' is not in the scene"),
    ('{"materials": {"clay": {"k_d": [0.1, -1, 0]}}}', "materials.clay.k_d"),
    ('{"materials": {"clay": {"n": "high"}}}', "materials.clay.n"),
    ('{"materials": {"clay": {"kd": 0.1}}}', "unknown key 'kd'"),
])
def test_bad_params_files(tmp_path, content, expect):
    p = tmp_path / "p.json"
    p.write_text(content)
    r = run("render", SCENE, "--params", str(p), "--out", str(tmp_path / "o.png"))
    assert r.returncode == 2 and expect in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "o.png").exists()


DEFINE_SCENE = """<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="20"/>
        <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="9"/><integer name="height" value="9"/></film>
    </sensor>
    <shape type="sphere"><bsdf type="diffuse"><rgb name="reflectance" value="$rho"/></bsdf></shape>
    <emitter type="directional"><vector name="direction" x="0" y="0" z="-1"/><rgb name="irradiance" value="2"/>
    </emitter>
</scene>
"""


def test_define_sets_a_scene_parameter_without_a_default(tmp_path):
    # `$rho` has no <default>: Mitsuba's own CLI takes it as -D rho=...; so must every phongval subcommand that
    # reads a scene. At the centre pixel the sphere faces both the camera and the light (N.L = 1): a diffuse BSDF of
    # reflectance rho under irradiance E = 2 has radiance rho E / pi (phongval.scene's units).
    from phongval.pipeline.options import SceneOptions, ValidateConfig
    from phongval.pipeline.reuse import run_key

    path = tmp_path / "s.xml"
    path.write_text(DEFINE_SCENE)
    r = run("render", str(path), "--out", str(tmp_path / "a.exr"), "--supersample", "1", "-D", "rho=0.25")
    assert r.returncode == 0, r.stderr
    centre = read_exr(str(tmp_path / "a.exr"))[0][4, 4, :3]
    np.testing.assert_allclose(centre, 0.25 * 2 / np.pi, rtol=1e-6)  # float32 EXR
    missing = run("render", str(path), "--out", str(tmp_path / "b.exr"))
    assert missing.returncode == 2 and "Traceback" not in missing.stderr and "rho" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1
    assert "undefined parameter: $rho (give it a value with -D rho=VALUE)" in missing.stderr  # what to do about it
    bad = run("render", str(path), "--out", str(tmp_path / "c.exr"), "-D", "rho")
    assert bad.returncode == 2 and "expected NAME=VALUE" in bad.stderr
    # the values enter validate's run key, so a report made with another value is not reused
    keys = {run_key(str(path), ValidateConfig(scene=SceneOptions(parameters=(("rho", v),)))) for v in ("0.2", "0.3")}
    assert len(keys) == 2


def test_define_reaches_every_scene_load_of_validate(tmp_path):
    # issue 25: with `-D` the reference rendered, then the fits' texture lookup loaded the scene again without the
    # user's values and failed on `$rho`. The same sphere, its reflectance only on the command line: validate must
    # fit it, and Phong is exact there (a Lambertian BSDF under a directional light, direct integrator), so K_D is
    # rho / pi to within the 16-spp reference's noise (KD_DEFINE_RTOL)
    import json

    path = tmp_path / "s.xml"
    path.write_text(DEFINE_SCENE.replace('value="9"', 'value="24"').replace(
        "<sensor", '<integrator type="direct"/>\n    <sensor', 1))
    out = tmp_path / "rep"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    r = run_here(["validate", str(path), "-D", "rho=0.5", "--spp", "16", "--batches", "4", "--no-posterior",
                  "--out", str(out)], tmp_path, env)
    assert r.returncode in (0, 1), r.stderr
    (mat,) = json.loads((out / "fit.json").read_text())["materials"].values()
    np.testing.assert_allclose(mat["optimum"]["k_d"], 0.5 / np.pi, rtol=KD_DEFINE_RTOL)
