"""Textured reflectances: Mitsuba's texture values at the caster's own hits (phongval.reference.textures) in the Phong basis.

The truth is Mitsuba's own render. A diffuse plane of reflectance rho(x) under a directional light of irradiance E
along its normal has radiance L = rho(x) E / pi (mitsuba-facts.md, BSDFs and lights), so the caster's diffuse basis
with T applied, times k_d = 1/pi, must equal Mitsuba's pixel means within their noise. The camera looks straight at
the plane, so the plane maps affinely onto the film, and the plane and the textures are sized so that every texel
edge, bilinear kink and checker edge falls on a pixel boundary: the caster's k x k midpoint rule then integrates
each pixel exactly (T is bilinear, or constant, over every pixel) and only Mitsuba's noise is left.
"""

import dataclasses
import math
import os

import drjit as dr
import numpy as np
import OpenImageIO as oiio
import pytest

from phongval import pipeline
from phongval.caster import RayCaster, compute_basis
from phongval.reference import Reference, render_reference
from phongval.reference.textures import TextureEvaluator, find_textures, texture_evaluator
from phongval.regress import z_test
from phongval.scene import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")

SIZE = 32  # pixels per side (a multiple of 8 keeps every texture feature on a pixel boundary, see _plane_xml)
DISTANCE = 2.0  # camera to plane
FOV = 40.0  # degrees, along x
IRRADIANCE = 3.0  # E of the directional light, W/m^2, along the plane's normal (N.L = 1)
SUPERSAMPLE = 4
SPP, BATCHES = 128, 16  # 16 batches: Student t with 15 dof, a tight Bonferroni threshold
KD_RTOL = 0.01  # the brief's 1% on k_d = 1/pi
TEXELS = 4  # the bitmap is TEXELS x TEXELS


def _write_bitmap(path: str, seed: int = 0) -> np.ndarray:
    """A TEXELS x TEXELS RGB bitmap of random reflectances in [0.1, 0.9], written with OpenImageIO (EXR float, or
    8-bit PNG, which Mitsuba decodes from sRGB)."""
    rng = np.random.default_rng(seed)
    img = rng.uniform(0.1, 0.9, (TEXELS, TEXELS, 3))
    png = path.endswith(".png")
    data = np.round(img * 255).astype(np.uint8) if png else img.astype(np.float32)
    out = oiio.ImageOutput.create(path)
    assert out is not None, oiio.geterror()
    assert out.open(path, oiio.ImageSpec(TEXELS, TEXELS, 3, "uint8" if png else "float"))
    assert out.write_image(data)
    out.close()
    return img


def _plane_xml(texture: str, size: int = SIZE, origin: str = f"0, 0, {DISTANCE}", ply: str | None = None) -> str:
    """A head-on textured diffuse plane (Mitsuba's rectangle, scaled to twice the view's half-width h) under a
    directional light along its normal, direct integrator.

    Pixel boundary j of the film sits at x = h (-1 + 2 j / size), i.e. at u = (x / 2h + 1) / 2 = 1/4 + j / (2 size)
    of the rectangle's uv (which runs over [0, 1]). With to_uv scaled by 2 the texture sees u' = 2u in [0.5, 1.5]
    (across the wrap at 1), and a 4-texel bitmap has its texel edges at u' = i / 4 (u = i / 8) and its texel centres
    (bilinear kinks) at u' = (2i + 1) / 8 (u = (2i + 1) / 16); a checkerboard with to_uv scaled by 4 has its edges at
    u = k / 8. Pixel boundaries lie on the grid u = 1/4 + j / (2 size), which holds every multiple of 1/16 when
    size is a multiple of 8: then every feature is on a pixel boundary. Another camera `origin`
    (still looking at the plane's centre) breaks that alignment: a realistic view. ply: a PLY mesh file in place of
    the rectangle (its own vertices)."""
    h = DISTANCE * math.tan(math.radians(FOV) / 2)
    shape = (f'<shape type="ply" id="plane"><string name="filename" value="{ply}"/>' if ply else
             f'<shape type="rectangle" id="plane"><transform name="to_world"><scale value="{2 * h!r}"/></transform>')
    return f"""<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="{FOV}"/>
        <transform name="to_world"><lookat origin="{origin}" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="{SPP}"/></sampler>
        <film type="hdrfilm"><integer name="width" value="{size}"/><integer name="height" value="{size}"/>
            <rfilter type="box"/></film>
    </sensor>
    <bsdf type="diffuse" id="textured">{texture}</bsdf>
    {shape}
        <ref id="textured"/>
    </shape>
    <emitter type="directional" id="sun">
        <vector name="direction" value="0, 0, -1"/>
        <rgb name="irradiance" value="{IRRADIANCE}"/>
    </emitter>
</scene>
"""


def _bitmap(filename: str, filter_type: str, wrap: str) -> str:
    return (f'<texture type="bitmap" name="reflectance"><string name="filename" value="{filename}"/>'
            f'<string name="filter_type" value="{filter_type}"/><string name="wrap_mode" value="{wrap}"/>'
            f'<transform name="to_uv"><scale x="2" y="2"/></transform></texture>')


CHECKER = ('<texture type="checkerboard" name="reflectance"><rgb name="color0" value="0.15, 0.3, 0.6"/>'
           '<rgb name="color1" value="0.8, 0.6, 0.25"/><transform name="to_uv"><scale x="4" y="4"/></transform>'
           '</texture>')

def _write_vertex_colour_quad(path: str) -> None:
    """The plane of _plane_xml as a two-triangle PLY quad whose vertex colours are one affine function of (x, y)
    (so the triangles interpolate it without a kink: the midpoint rule integrates every pixel exactly)."""
    s = 2 * DISTANCE * math.tan(math.radians(FOV) / 2)
    V = np.array([[-s, -s, 0.0], [s, -s, 0.0], [s, s, 0.0], [-s, s, 0.0]])
    C = np.array([0.5, 0.4, 0.3]) + V[:, :1] / s * np.array([0.1, -0.05, 0.08]) + V[:, 1:2] / s * np.array(
        [-0.07, 0.1, 0.05])
    head = ["ply", "format ascii 1.0", "element vertex 4"] + [f"property float {c}" for c in "xyzrgb"] + [
        "element face 2", "property list uchar int vertex_indices", "end_header"]
    rows = [" ".join(repr(float(x)) for x in (*v, *c)) for v, c in zip(V, C)]
    with open(path, "w") as fh:
        fh.write("\n".join(head + rows + ["3 0 1 2", "3 0 2 3"]) + "\n")


VERTEX_COLOUR = '<texture type="mesh_attribute" name="reflectance"><string name="name" value="vertex_color"/></texture>'

CASES = {
    "checkerboard": None,
    "mesh_attribute": "vertex_color",
    "bitmap-nearest-repeat-exr": ("nearest", "repeat", "tex.exr"),
    "bitmap-bilinear-repeat-png": ("bilinear", "repeat", "tex.png"),
    "bitmap-nearest-clamp-png": ("nearest", "clamp", "tex.png"),
    "bitmap-bilinear-clamp-exr": ("bilinear", "clamp", "tex.exr"),
}


def _write_case(tmp_path, case: str, size: int = SIZE) -> str:
    spec, ply = CASES[case], None
    if spec is None:
        tex = CHECKER
    elif spec == "vertex_color":
        ply = "quad.ply"
        _write_vertex_colour_quad(str(tmp_path / ply))
        tex = VERTEX_COLOUR
    else:
        filter_type, wrap, fname = spec
        _write_bitmap(str(tmp_path / fname))
        tex = _bitmap(fname, filter_type, wrap)
    path = tmp_path / f"{case}.xml"
    path.write_text(_plane_xml(tex, size, ply=ply))
    return str(path)


@pytest.mark.parametrize("case", sorted(CASES))
def test_textured_basis_matches_mitsubas_render_at_every_pixel(tmp_path, case):
    scene = load_scene(_write_case(tmp_path, case))
    ref = render_reference(scene, "direct", spp=SPP, batches=BATCHES, cache=None)
    ev = texture_evaluator(scene)
    assert ev is not None and set(ev.textures) == {"textured"}
    info = ev.textures["textured"]
    assert info.plugin == {None: "checkerboard", "vertex_color": "mesh_attribute"}.get(CASES[case], "bitmap")
    if info.plugin == "bitmap":
        assert info.file == str(tmp_path / CASES[case][2])  # the file itself, found from Mitsuba's name for it
    threads = dr.thread_count()
    basis = compute_basis(scene, SUPERSAMPLE, texture=ev)
    assert dr.thread_count() == threads  # drjit's own thread count is restored once the values are read
    assert np.all(basis.coverage[0] == 1.0)  # the plane fills the view
    caster = basis.diffuse[0] / math.pi  # K_D(x) = (1/pi) T(x): L = rho(x) E / pi
    zt = z_test(ref.mean, ref.variance, caster, BATCHES)
    assert zt.pass_fraction == 1.0, f"{case}: {int((~zt.passed).sum())} pixels fail, max |t| {np.abs(zt.t).max():.3g}"
    # every sample's Mitsuba hit was the caster's
    st = ev.stats
    assert st.samples == SIZE * SIZE * SUPERSAMPLE ** 2 and st.mismatches == 0 and st.rebuilt == 0
    # the test can fail: the texture's mean in place of T (today's scene._rgb) is far outside the noise
    D = compute_basis(scene, SUPERSAMPLE).diffuse[0]
    k_d = (ref.mean * D).sum(axis=(0, 1)) / (D * D).sum(axis=(0, 1))  # the best constant K_D, per channel
    assert z_test(ref.mean, ref.variance, k_d * D, BATCHES).pass_fraction < 0.5


def test_rebuilt_interaction_equals_mitsubas_own(tmp_path):
    """Where Mitsuba's ray and the caster disagree, T comes from the interaction rebuilt from the caster's hit. On
    rays where they agree, the rebuilt interaction must give Mitsuba's own value (to float32 uv rounding), on a
    triangle mesh (barycentrics from the caster's point) and on a sphere (t alone)."""
    _write_bitmap(str(tmp_path / "tex.exr"))
    xml = _plane_xml(_bitmap("tex.exr", "nearest", "repeat")).replace(
        '<emitter', '<shape type="sphere"><point name="center" value="0.3, 0.2, 0.3"/><float name="radius" '
                    'value="0.25"/><ref id="textured"/></shape>\n    <emitter')
    path = tmp_path / "mixed.xml"
    path.write_text(xml)
    scene = load_scene(str(path))
    ev = TextureEvaluator(scene)
    g = RayCaster(scene).primary(2)
    idx = np.nonzero(g.hit)[0]
    own = ev.evaluate(g, idx)
    rebuilt = ev.evaluate(g, idx, trace=False)
    assert ev.stats.mismatches == 0
    on_sphere = g.shape[idx] == 1
    assert on_sphere.sum() > 50 and (~on_sphere).sum() > 50
    # nearest filtering: a uv rounding difference can only flip a sample sitting on a texel edge
    agree = np.all(rebuilt == own, axis=1)
    assert agree[on_sphere].mean() > 0.99 and agree[~on_sphere].mean() > 0.99


# The end-to-end scene: the bilinear PNG bitmap on the plane seen from an oblique camera (no pixel alignment), lit
# obliquely. Measured when this test was written: k_d pi = (1.00004, 0.99993, 1.00001), model D, noise-only reduced
# chi-square 1.48; today's code (the texture replaced by its mean, texture_evaluator patched to None) gives
# k_d pi = (0.260, 0.308, 0.247), model D+S, noise-only reduced chi-square 6.4e4.
E2E = pipeline.ValidateConfig(scene=pipeline.SceneOptions(resolution=(48, 36)),
                              reference=pipeline.ReferenceOptions(spp=64, batches=8),
                              fit=pipeline.FitOptions(walkers=16, steps=1000))


def _oblique_scene(tmp_path) -> str:
    _write_bitmap(str(tmp_path / "tex.png"))
    xml = _plane_xml(_bitmap("tex.png", "bilinear", "repeat"), 48, origin="0.6, -0.9, 1.6")
    path = tmp_path / "oblique.xml"
    path.write_text(xml.replace('value="0, 0, -1"', 'value="0.3, 0.2, -1"'))
    return str(path)


def test_validate_fits_k_d_one_over_pi_on_a_textured_plane(tmp_path, monkeypatch):
    path = _oblique_scene(tmp_path)
    cfg = dataclasses.replace(E2E, reference=dataclasses.replace(E2E.reference, cache_dir=str(tmp_path / "cache")))
    r = pipeline.validate(path, str(tmp_path / "rep"), cfg)
    m = r.document["materials"]["textured"]
    # a textured diffuse BSDF: K_D(x) = k_d rho(x) with k_d = 1/pi (T is the reflectance itself)
    np.testing.assert_allclose(np.array(m["optimum"]["k_d"]), 1 / math.pi, rtol=KD_RTOL)
    assert m["model"] == "D"
    tex = m["k_d_texture"]
    assert tex["plugin"] == "bitmap" and tex["file"] == str(tmp_path / "tex.png") and tex["parameter"] == "reflectance"
    assert tex["evaluation"]["samples"] > 0 and tex["evaluation"]["shape_mismatches"] == 0
    mtl = (tmp_path / "rep" / "materials.mtl").read_text().splitlines()
    assert f"map_Kd {tmp_path / 'tex.png'}" in mtl
    kd = next(line for line in mtl if line.startswith("Kd ")).split()[1:]
    np.testing.assert_allclose([float(v) for v in kd], 1.0, rtol=KD_RTOL)  # Kd = pi k_d
    # today's code, the texture replaced by its mean: neither k_d = 1/pi nor model D
    for stage in (pipeline.stages, pipeline.spp_auto):  # where the fits look for the scene's textures
        monkeypatch.setattr(stage, "texture_evaluator", lambda *a, **k: None)
    flat = pipeline.fit(path, cfg).fits["textured"]
    off = np.abs(np.asarray(flat.params.k_d) * math.pi - 1)
    assert np.all(off > 10 * KD_RTOL) or flat.model != "D"
    assert flat.chi2["reduced_chi2_noise_only"] > 100 * m["chi2"]["reduced_chi2_noise_only"]


def test_untextured_scene_basis_is_unchanged_bit_for_bit():
    path = os.path.join(SCENES, "diffuse_sphere_point.xml")
    scene = load_scene(path, resolution=(40, 30))
    assert find_textures(scene) == {} and texture_evaluator(scene) is None
    plain = compute_basis(scene, 2)
    # the pipeline's basis (which asks for the texture evaluator) is today's, bit for bit
    ref = Reference(mean=np.full((30, 40, 3), 0.1), variance=np.full((30, 40, 3), 1e-4))
    cfg = pipeline.ValidateConfig(caster=pipeline.CasterOptions(supersample=2),
                                  fit=pipeline.FitOptions(posterior=False))
    run = pipeline.fit_scene(scene, ref, "direct", cfg)
    # an evaluator forced onto the untextured scene returns T = 1 and changes nothing either
    ev = TextureEvaluator(scene)
    forced = compute_basis(scene, 2, texture=ev)
    assert ev.stats.samples == 0
    for basis in (run.basis, forced):
        for f in dataclasses.fields(plain):
            a, b = getattr(plain, f.name), getattr(basis, f.name)
            if f.name == "specular_samples":
                assert all(np.array_equal(x, y) for pa, pb in zip(a, b) for x, y in zip(pa, pb))
            else:
                assert np.array_equal(np.asarray(a), np.asarray(b)), f.name


def test_detection_through_twosided_and_plastic(tmp_path):
    """A bitmap bound to a twosided roughplastic's diffuse_reflectance is found (a constant reflectance is not), and
    Mitsuba's eval_diffuse_reflectance there is the bitmap itself: T equals, bit for bit, that of the same bitmap on
    a diffuse plane seen by the same rays."""
    _write_bitmap(str(tmp_path / "tex.exr"))
    diffuse = _plane_xml(_bitmap("tex.exr", "bilinear", "repeat"))
    plastic = diffuse.replace('<bsdf type="diffuse" id="textured">', '<bsdf type="twosided" id="textured"><bsdf '
                              'type="roughplastic">').replace('name="reflectance"', 'name="diffuse_reflectance"')
    plastic = plastic.replace("</texture></bsdf>", "</texture></bsdf></bsdf>")
    plain = diffuse.replace(_bitmap("tex.exr", "bilinear", "repeat"), '<rgb name="reflectance" value="0.3"/>')
    paths = {}
    for name, xml in (("diffuse", diffuse), ("plastic", plastic), ("plain", plain)):
        paths[name] = tmp_path / f"{name}.xml"
        paths[name].write_text(xml)
    scenes = {n: load_scene(str(p)) for n, p in paths.items()}
    info = find_textures(scenes["plastic"])["textured"]
    assert (info.bsdf, info.parameter, info.plugin) == ("RoughPlastic", "diffuse_reflectance", "bitmap")
    assert scenes["plastic"].materials[0].twosided
    assert find_textures(scenes["plain"]) == {}
    g = RayCaster(scenes["diffuse"]).primary(2)
    t_diffuse = np.asarray(texture_evaluator(scenes["diffuse"])(g))
    t_plastic = np.asarray(texture_evaluator(scenes["plastic"])(g))
    assert np.ptp(t_diffuse) > 0.1 and np.array_equal(t_plastic, t_diffuse)
