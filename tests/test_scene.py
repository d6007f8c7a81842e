"""Loading Mitsuba XML into the scene model: values read back through Mitsuba, unit conventions, and errors."""

import math
import os
import warnings

import numpy as np
import pytest

from benchmarks.scenes import icosphere, write_ply
from phongval._mitsuba import isolated_file_resolver
from phongval.caster import camera_rays, pixel_samples
from phongval.errors import SceneError
from phongval.scene import DirectionalLight, PointLight, SpotLight, file_digest, load_scene, referenced_files

F32 = 1e-6  # Mitsuba stores scene values in float32

CAMERA = """<sensor type="perspective"><float name="fov" value="40"/>
  <transform name="to_world"><lookat origin="0, 2, 6" target="0, 0.5, 0" up="0, 1, 0"/></transform>
  <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/>{crop}</film></sensor>"""


def load(tmp_path, body, crop="", **kw):
    p = tmp_path / "s.xml"
    p.write_text(f'<scene version="3.0.0">{CAMERA.format(crop=crop)}{body}</scene>')
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        s = load_scene(str(p), **kw)
    return s, [str(x.message) for x in w]


def test_diffuse_gives_rho_over_pi(tmp_path):
    s, _ = load(tmp_path, '<shape type="sphere"><bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.5, 0.3"/>'
                          '</bsdf></shape>')
    m = s.materials[0]
    # a Lambertian BRDF is rho/pi: Phong's K_D (N.L) I_L equals its radiance when K_D = rho/pi; K_A likewise
    # because I_AL = pi L for a constant emitter of radiance L
    np.testing.assert_allclose(m.phong.k_d, np.array([0.7, 0.5, 0.3]) / math.pi, rtol=F32)
    np.testing.assert_allclose(m.phong.k_a, m.phong.k_d)
    assert m.fittable and not m.twosided and np.all(m.phong.k_s == 0)


def test_rough_conductor_starting_values(tmp_path):
    s, _ = load(tmp_path, '<shape type="sphere"><bsdf type="roughconductor"><float name="alpha" value="0.1"/>'
                          '<rgb name="eta" value="0.2, 0.4, 1.4"/><rgb name="k" value="3.9, 2.4, 1.6"/></bsdf></shape>')
    m = s.materials[0]
    eta, k = np.array([0.2, 0.4, 1.4]), np.array([3.9, 2.4, 1.6])
    f0 = ((eta - 1) ** 2 + k ** 2) / ((eta + 1) ** 2 + k ** 2)  # conductor Fresnel at normal incidence
    np.testing.assert_allclose(m.phong.k_s, f0 / (4 * math.pi * 0.01), rtol=1e-5)  # F D G/(4 cos) at the peak
    assert m.phong.shininess == pytest.approx((2 / 0.01 - 2) / 4, rel=1e-5)  # Walter: Blinn 2/a^2-2; mirror /4
    assert np.all(m.phong.k_d == 0)


def test_two_sided_and_not_fittable(tmp_path):
    s, msgs = load(tmp_path, '<shape type="sphere"><bsdf type="twosided"><bsdf type="diffuse"/></bsdf></shape>'
                             '<shape type="sphere"><point name="center" value="3, 0, 0"/><bsdf type="dielectric"/></shape>')
    a, b = s.materials
    assert a.twosided and a.fittable and a.bsdf == "diffuse"
    assert not b.fittable and "transmission" in b.reason
    assert any("not fittable" in msg for msg in msgs)


def test_lights_read_back(tmp_path):
    s, _ = load(tmp_path, """
      <shape type="sphere"/>
      <emitter type="point"><point name="position" value="1, 2, 3"/><rgb name="intensity" value="5, 6, 7"/></emitter>
      <emitter type="spot"><transform name="to_world"><lookat origin="0, 4, 0" target="0, 0, 0"/></transform>
        <rgb name="intensity" value="9"/><float name="cutoff_angle" value="30"/><float name="beam_width" value="10"/></emitter>
      <emitter type="directional"><vector name="direction" value="0, -2, 0"/><rgb name="irradiance" value="3"/></emitter>
      <emitter type="constant"><rgb name="radiance" value="0.25"/></emitter>""")
    point, spot, sun = s.lights
    assert isinstance(point, PointLight) and point.attenuation == (0.0, 0.0, 1.0)
    np.testing.assert_allclose(point.position, [1, 2, 3])
    np.testing.assert_allclose(point.intensity, [5, 6, 7], rtol=F32)
    assert isinstance(spot, SpotLight) and spot.falloff == "mitsuba"
    np.testing.assert_allclose(spot.direction, [0, -1, 0], atol=F32)
    assert spot.cutoff == pytest.approx(math.radians(30)) and spot.beam_width == pytest.approx(math.radians(10))
    assert isinstance(sun, DirectionalLight)
    np.testing.assert_allclose(sun.direction, [0, -1, 0], atol=F32)
    np.testing.assert_allclose(s.ambient, math.pi * 0.25, rtol=F32)  # I_AL = pi L


def test_area_light_patches_carry_the_whole_power(tmp_path):
    # a rectangle of half-size 0.5 (area 1) emitting L_e = 4: the patches' I_0 sum to L_e A = 4, each is a seed spot
    # with sd = 1 and a 90 degree cutoff along the normal, and every patch lies on the rectangle
    s, _ = load(tmp_path, '<shape type="rectangle" id="panel"><transform name="to_world"><scale value="0.5"/>'
                          '<translate y="3"/></transform><emitter type="area"><rgb name="radiance" value="4"/></emitter>'
                          '</shape>', area_light_samples=9)
    patches = [light for light in s.lights if isinstance(light, SpotLight)]
    assert len(patches) == 9
    np.testing.assert_allclose(sum(p.intensity for p in patches), [4, 4, 4], rtol=F32)
    for p in patches:
        assert p.falloff == "seed" and p.sd == 1 and p.cutoff == pytest.approx(math.pi / 2)
        np.testing.assert_allclose(p.direction, [0, 0, 1], atol=F32)
        assert abs(p.position[0]) <= 0.5 and abs(p.position[1] - 3) <= 0.5 and p.position[2] == pytest.approx(0)
    np.testing.assert_allclose(s.materials[0].phong.k_e, [4, 4, 4], rtol=F32)  # I_E of the emitting surface


def test_ply_mesh_with_normals(tmp_path):
    V, F = icosphere(2)
    write_ply(str(tmp_path / "m.ply"), V, F, V)
    s, _ = load(tmp_path, '<shape type="ply"><string name="filename" value="m.ply"/></shape>')
    m = s.meshes[0]
    assert m.faces.shape == (320, 3) and m.normals is not None
    np.testing.assert_allclose(np.linalg.norm(m.vertices, axis=1), 1, rtol=F32)
    assert str(tmp_path / "m.ply") in s.source_files  # referenced files feed the cache key


def test_unknown_plugin_names_plugin_and_file(tmp_path):
    with pytest.raises(SceneError, match=r'"phong".*not found|not found.*"phong"') as e:
        load(tmp_path, '<shape type="sphere"><bsdf type="phong"/></shape>')
    assert "s.xml" in str(e.value) and "\n" not in str(e.value)


def test_crop_window_rays_are_the_full_film_rays(tmp_path):
    s, _ = load(tmp_path, '<shape type="sphere"/>', crop='<integer name="crop_offset_x" value="5"/>'
                '<integer name="crop_offset_y" value="7"/><integer name="crop_width" value="10"/>'
                '<integer name="crop_height" value="6"/>')
    cam = s.camera
    assert (cam.width, cam.height, cam.full_width, cam.full_height, cam.crop_offset) == (10, 6, 32, 24, (5, 7))
    _, fx, fy = pixel_samples(cam, 1)
    assert fx[0] == 5.5 and fy[0] == 7.5  # the crop's first pixel centre is film pixel (5, 7)
    _, d, _, _ = camera_rays(cam, fx, fy)
    assert np.all(np.isfinite(d))


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="scene file not found"):
        load_scene(os.path.join(tmp_path, "none.xml"))


# ------------------------------------------------------------------------------- scene forms as Mitsuba reads them
PUBLIC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "reference_scenes", "public")
MITSUBA_DEFAULT_DEPTH = -1  # the path tracer's documented default max_depth: unbounded


@pytest.mark.parametrize("integrator, expected", [
    ('<integrator type="path"/>', {"max_depth": MITSUBA_DEFAULT_DEPTH, "hide_emitters": False}),
    ('<integrator type="path"><integer name="max_depth" value="5"/><boolean name="hide_emitters" value="true"/>'
     '</integrator>', {"max_depth": 5, "hide_emitters": True}),
    ('<integrator type="aov"><string name="aovs" value="dd:depth"/><integrator type="path"/></integrator>',
     {"max_depth": MITSUBA_DEFAULT_DEPTH, "nested": "path"}),
])
def test_integrator_parameters_are_mitsubas_own(tmp_path, integrator, expected):
    # the values written in the XML (or Mitsuba's documented defaults), never 4294967295 from an unsigned print
    s, _ = load(tmp_path, integrator + '<shape type="sphere"/>')
    for k, v in expected.items():
        assert s.integrator_params[k] == v, (k, s.integrator_params)


def test_referenced_files_follow_includes_paths_and_parameters(tmp_path):
    # main.xml includes inc/geo.xml, which includes more.xml beside it; the meshes are found through <path> and
    # named by $mesh, whose <default> a load-time parameter overrides
    (tmp_path / "inc").mkdir()
    (tmp_path / "assets").mkdir()
    V, F = icosphere(1)
    for name in ("a", "b", "c"):
        write_ply(str(tmp_path / "assets" / f"{name}.ply"), V, F, V)
    (tmp_path / "main.xml").write_text(
        f'<scene version="3.0.0"><default name="mesh" value="a"/><path value="assets"/>{CAMERA.format(crop="")}'
        '<include filename="inc/geo.xml"/></scene>')
    (tmp_path / "inc" / "geo.xml").write_text(
        '<scene version="3.0.0"><shape type="ply"><string name="filename" value="$mesh.ply"/></shape>'
        '<include filename="more.xml"/></scene>')
    (tmp_path / "inc" / "more.xml").write_text(
        '<scene version="3.0.0"><shape type="ply" id="second"><string name="filename" value="c.ply"/>'
        '<transform name="to_world"><translate x="3"/></transform></shape></scene>')
    xmls = [str(tmp_path / "main.xml"), str(tmp_path / "inc" / "geo.xml"), str(tmp_path / "inc" / "more.xml")]
    mesh = lambda n: str(tmp_path / "assets" / f"{n}.ply")  # noqa: E731
    s = load_scene(str(tmp_path / "main.xml"))
    assert sorted(s.source_files) == sorted(xmls + [mesh("a"), mesh("c")])
    t = load_scene(str(tmp_path / "main.xml"), parameters={"mesh": "b"})
    assert sorted(t.source_files) == sorted(xmls + [mesh("b"), mesh("c")]) and t.parameters == (("mesh", "b"),)
    assert referenced_files(str(tmp_path / "main.xml"), {"mesh": "b"}) == t.source_files
    # the bytes of a file named two includes deep are part of the digest the cache and run keys use
    d0 = file_digest(s.source_files)
    write_ply(mesh("c"), V * 1.001, F, V)
    assert file_digest(referenced_files(str(tmp_path / "main.xml"))) != d0
    # Mitsuba's global file resolver does not keep the scene's <path> afterwards
    import mitsuba as mi
    assert not any("assets" in str(mi.file_resolver()[i]) for i in range(len(mi.file_resolver())))


def _world_vertices(path):
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    return {s.id(): np.array(s.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3)
            for s in mi.load_file(path, optimize=False).shapes()}


def test_serialized_obj_and_ply_meshes_and_names_from_mesh_files():
    # the forms scene stores the Cornell box's floor as serialized, the back wall and large box as OBJ and the
    # small box as PLY; each must come back as the built-in rectangle and cube shapes of cornell_box.xml (the
    # independent source the files were written from) to float32 rounding
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = load_scene(os.path.join(PUBLIC, "cornell_box_forms", "scene.xml"))
    truth = _world_vertices(os.path.join(PUBLIC, "cornell_box.xml"))
    meshes = {m.name: m for m in s.meshes}
    for ours, theirs in (("floor", "floor"), ("back", "back"), ("largebox", "large-box"), ("smallbox", "small-box")):
        tri = meshes[ours].vertices[meshes[ours].faces]
        ref = truth[theirs]
        # the same set of vertex positions (OBJ and PLY loaders may reorder and deduplicate)
        dist = np.min(np.linalg.norm(tri.reshape(-1, 1, 3) - ref[None], axis=-1), axis=1)
        assert dist.max() < F32, ours
    names = {m.name: m for m in s.materials}
    # unnamed shapes with nested BSDFs are named after their mesh files, not shape5.bsdf
    assert {"smallbox", "largebox", "white", "green", "red_diffuse", "light"} == set(names)
    assert names["largebox"].twosided and names["white"].twosided and not names["smallbox"].twosided
    np.testing.assert_allclose(names["smallbox"].phong.k_d, np.array([0.885809, 0.698859, 0.666422]) / math.pi,
                               rtol=F32)
    assert s.integrator_params["max_depth"] == MITSUBA_DEFAULT_DEPTH and s.film_filter == "tent"
    assert s.sample_count == 64  # the <default name="spp" value="64"/>


def test_nested_bsdf_names(tmp_path):
    V, F = icosphere(1)
    write_ply(str(tmp_path / "pot.ply"), V, F, V)
    s, _ = load(tmp_path, '<shape type="sphere" id="ball"><bsdf type="diffuse"/></shape>'
                          '<shape type="sphere"><transform name="to_world"><translate x="3"/></transform>'
                          '<bsdf type="diffuse"/></shape>'
                          '<shape type="ply"><string name="filename" value="pot.ply"/><bsdf type="diffuse"/></shape>'
                          '<shape type="ply"><string name="filename" value="pot.ply"/><bsdf type="diffuse"/></shape>')
    assert [m.name for m in s.materials] == ["ball", "sphere1", "pot", "pot_2"]
    assert len({m.name for m in s.meshes + s.quadrics}) == 4


RHO0, RHO1, W = 0.7, 0.2, 0.25  # blend weights and reflectances of the wrapper tests


def test_wrappers(tmp_path):
    s, msgs = load(tmp_path, f"""
      <shape type="sphere" id="a"><bsdf type="mask"><float name="opacity" value="1"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="{RHO0}"/></bsdf></bsdf></shape>
      <shape type="sphere" id="b"><bsdf type="mask"><float name="opacity" value="0.5"/><bsdf type="diffuse"/></bsdf>
        </shape>
      <shape type="sphere" id="c"><bsdf type="blendbsdf"><float name="weight" value="{W}"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="{RHO0}"/></bsdf>
        <bsdf type="diffuse"><rgb name="reflectance" value="{RHO1}"/></bsdf></bsdf></shape>
      <shape type="sphere" id="d"><bsdf type="blendbsdf"><float name="weight" value="0.5"/><bsdf type="diffuse"/>
        <bsdf type="dielectric"/></bsdf></shape>
      <shape type="sphere" id="e"><bsdf type="twosided"><bsdf type="diffuse"/><bsdf type="roughplastic"/></bsdf>
        </shape>
      <shape type="sphere" id="f"><bsdf type="bumpmap"><texture type="checkerboard"/><bsdf type="diffuse"/></bsdf>
        </shape>
      <shape type="sphere" id="g"><bsdf type="twosided"><bsdf type="diffuse"><rgb name="reflectance"
        value="{RHO0}"/></bsdf></bsdf></shape>""")
    m = {x.name: x for x in s.materials}
    # mask of opacity 1 is its nested BSDF: a Lambertian rho/pi
    assert m["a"].fittable and m["a"].phong.k_d[0] == pytest.approx(RHO0 / math.pi, rel=F32)
    assert not m["b"].fittable and "see-through" in m["b"].reason
    # blendbsdf is (1 - w) f0 + w f1 and Phong is linear in K_D: exact for two diffuse children
    assert m["c"].fittable and m["c"].phong.k_d[0] == pytest.approx(((1 - W) * RHO0 + W * RHO1) / math.pi, rel=F32)
    assert not m["d"].fittable and "dielectric" in m["d"].reason
    assert not m["e"].fittable and "different back BSDF" in m["e"].reason
    assert not m["f"].fittable and "bumpmap" in m["f"].reason
    assert m["g"].fittable and m["g"].twosided and m["g"].phong.k_d[0] == pytest.approx(RHO0 / math.pi, rel=F32)
    for name in "bdef":
        assert any(f"material {name}: not fittable" in msg for msg in msgs)


def test_textured_reflectance_is_named_and_warned(tmp_path):
    from phongval.imageio import write_image

    texels = np.array([[[0.1, 0.2, 0.3], [0.3, 0.4, 0.5]], [[0.5, 0.6, 0.7], [0.7, 0.8, 0.9]]], dtype=np.float32)
    write_image(str(tmp_path / "t.exr"), texels)
    s, msgs = load(tmp_path, """
      <texture type="checkerboard" id="checks"><rgb name="color0" value="0.2"/><rgb name="color1" value="0.4"/>
      </texture>
      <shape type="sphere" id="board"><bsdf type="diffuse"><ref name="reflectance" id="checks"/></bsdf></shape>
      <shape type="sphere" id="photo"><bsdf type="diffuse"><texture type="bitmap" name="reflectance">
        <string name="filename" value="t.exr"/></texture></bsdf></shape>""")
    board, photo = s.materials
    # a checkerboard's area mean over whole periods is (color0 + color1) / 2; a bitmap's is its texel mean
    np.testing.assert_allclose(board.phong.k_d, 0.3 / math.pi, rtol=F32)
    np.testing.assert_allclose(photo.phong.k_d, texels.reshape(-1, 3).mean(axis=0) / math.pi, rtol=F32)
    assert "checkerboard texture 'checks'" in board.texture_notes[0] and "mean" in board.texture_notes[0]
    assert "bitmap texture" in photo.texture_notes[0]
    # a diffuse reflectance keeps its pattern in the fit (phongval.reference.textures); the mean is its starting value
    assert sum("is the starting value; the fit keeps the texture's pattern" in msg for msg in msgs) == 2
    assert str(tmp_path / "t.exr") in s.source_files


@pytest.mark.parametrize("shape, area", [
    ('<shape type="rectangle" id="lamp"><transform name="to_world"><scale value="0.5"/></transform>', 1.0),
    ('<shape type="ply" id="lamp"><string name="filename" value="m.ply"/>', None),
    ('<shape type="sphere" id="lamp"><float name="radius" value="0.5"/>', math.pi),
])
def test_area_lights_on_rectangles_meshes_and_spheres(tmp_path, shape, area):
    V, F = icosphere(2)
    write_ply(str(tmp_path / "m.ply"), V, F, V)
    if area is None:  # the mesh's own triangle area
        area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
    s, _ = load(tmp_path, shape + '<emitter type="area"><rgb name="radiance" value="4"/></emitter></shape>',
                area_light_samples=16)
    lamp = s.materials[0]
    assert not lamp.fittable and "area emitter" in lamp.reason
    # the patches carry L_e A in all; a sphere's patches sit on its 64-segment tessellation, whose area is
    # below 4 pi r^2 by the chord error (< 0.5% at 64 segments)
    total = sum(p.intensity for p in s.lights)
    np.testing.assert_allclose(total, 4 * area, rtol=5e-3 if "sphere" in shape else F32)


def test_hide_emitters_shows_no_emission(tmp_path):
    s, msgs = load(tmp_path, '<integrator type="path"><boolean name="hide_emitters" value="true"/></integrator>'
                             '<shape type="rectangle"><emitter type="area"><rgb name="radiance" value="3"/>'
                             '</emitter></shape>')
    assert np.all(s.materials[0].phong.k_e == 0) and len(s.lights) > 0  # not seen, still lighting the scene
    assert any("hide_emitters" in msg for msg in msgs)


@pytest.mark.parametrize("rfilter", ["gaussian", "tent"])
def test_non_box_filters_are_recorded(tmp_path, rfilter):
    s, msgs = load(tmp_path, '<shape type="sphere"/>', crop=f'<rfilter type="{rfilter}"/>')
    assert s.film_filter == rfilter and any(f"filter {rfilter}" in msg for msg in msgs)


def test_unknown_emitters_are_refused_in_one_line(tmp_path):
    # (instances of shape groups load: tests/test_instances.py)
    with pytest.raises(SceneError, match=r"emitter 'p' of type projector .* not supported"):
        load(tmp_path, '<shape type="sphere"/><emitter type="projector" id="p"/>')


def test_textured_spot_light_is_named_and_its_mean_used(tmp_path):
    from phongval.imageio import write_image

    texels = np.array([[[0.5, 0.5, 0.5], [1.0, 1.0, 1.0]], [[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]]], dtype=np.float32)
    write_image(str(tmp_path / "gobo.exr"), texels)
    s, msgs = load(tmp_path, '<shape type="sphere"/><emitter type="spot" id="gobo"><rgb name="intensity" value="8"/>'
                             '<texture name="texture" type="bitmap"><string name="filename" value="gobo.exr"/>'
                             '</texture></emitter>')
    # Mitsuba multiplies the intensity by the projected texture; its texel mean here is 0.75, so I_0 = 6
    np.testing.assert_allclose(s.lights[0].intensity, 8 * texels.reshape(-1, 3).mean(axis=0), rtol=F32)
    assert any("gobo.texture: bitmap texture: its mean" in msg and "the caster uses the mean throughout" in msg
               for msg in msgs)


def test_one_material_mitsuba_cannot_read_never_stops_the_scene(tmp_path, monkeypatch):
    import phongval.scene.bsdf_reading as bsdf_reading  # where read_material calls read_bsdf

    real = bsdf_reading.read_bsdf

    def failing(mi, bsdf, where="bsdf"):
        if where == "odd":
            raise RuntimeError("[bsdf.cpp:1] traversal failed")  # what Mitsuba raises
        return real(mi, bsdf, where)

    monkeypatch.setattr(bsdf_reading, "read_bsdf", failing)
    s, msgs = load(tmp_path, '<shape type="sphere" id="odd"><bsdf type="diffuse"/></shape>'
                             '<shape type="sphere" id="fine"><transform name="to_world"><translate x="3"/>'
                             '</transform><bsdf type="diffuse"/></shape>')
    odd, fine = s.materials
    assert not odd.fittable and "traversal failed" in odd.reason and "bsdf.cpp" not in odd.reason
    assert fine.fittable
    assert any("material odd: not fittable" in msg for msg in msgs)


def test_referenced_mesh_is_the_one_mitsuba_loads(tmp_path):
    # x.ply exists at three scales: beside the included file (Mitsuba does not look there), beside the scene and
    # in a <path> folder (searched first); the listed file must be the one whose mesh Mitsuba actually loads
    import mitsuba as mi

    V, F = icosphere(1)
    for folder, scale in (("inc", 1.0), ("", 2.0), ("extra", 3.0)):
        (tmp_path / folder).mkdir(exist_ok=True)
        write_ply(str(tmp_path / folder / "x.ply"), V * scale, F, V)
    (tmp_path / "inc" / "geo.xml").write_text('<scene version="3.0.0"><shape type="ply"><string name="filename" '
                                              'value="x.ply"/></shape></scene>')
    for path_tag, scale in (("", 2.0), ('<path value="extra"/>', 3.0)):
        main = tmp_path / "main.xml"
        main.write_text(f'<scene version="3.0.0">{path_tag}<include filename="inc/geo.xml"/></scene>')
        mi.set_variant("scalar_rgb")
        with isolated_file_resolver(mi):  # Mitsuba would keep the <path> in its global resolver
            loaded = float(mi.load_file(str(main), optimize=False).shapes()[0].bbox().max[0])
        listed = [f for f in referenced_files(str(main)) if f.endswith(".ply")]
        assert loaded == pytest.approx(scale, rel=F32)  # what Mitsuba read (the independent truth)
        assert listed == [os.path.join(str(tmp_path), *(["extra"] if path_tag else []), "x.ply")]


def test_emitter_registry_takes_a_new_kind(monkeypatch):
    # the hook environment maps drop into: one reader per Mitsuba emitter class, returning an EmitterReading
    import phongval.scene as scene_module

    def envmap(mi, em, params, name, options):
        assert "scale" in params.keys()  # the emitter's own traversed parameters are handed over
        sun = DirectionalLight(name=f"{name}#0", direction=np.array([0.0, -1.0, 0.0]), irradiance=np.ones(3))
        return scene_module.EmitterReading(lights=(sun,), notes=(f"{name}: one direction",))

    monkeypatch.setitem(scene_module.EMITTER_READERS, "EnvironmentMapEmitter", envmap)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        s = load_scene(os.path.join(PUBLIC, "cornell_box_envmap.xml"))
    assert [light.name for light in s.lights] == ["sky#0"]
    assert any("sky: one direction" in str(x.message) for x in w) and "sky: one direction" in s.warnings


def test_spectrum_files_are_referenced(tmp_path, monkeypatch):
    # Mitsuba reads <spectrum filename=.../> while parsing (its state keeps only the values); the file is still
    # part of the scene's bytes, with $name resolved from the <default> or the load-time value. (Mitsuba 3.9 looks
    # for it in its search paths before it adds the scene's folder, so the scene is loaded from its own folder.)
    monkeypatch.chdir(tmp_path)
    for name, value in (("a", 0.5), ("b", 0.25)):
        (tmp_path / f"{name}.spd").write_text("".join(f"{w} {value}\n" for w in (360, 500, 830)))
    s, _ = load(tmp_path, '<default name="spd" value="a"/><shape type="sphere"><bsdf type="diffuse">'
                          '<spectrum name="reflectance" filename="$spd.spd"/></bsdf></shape>')
    assert str(tmp_path / "a.spd") in s.source_files
    t, _ = load(tmp_path, '<default name="spd" value="a"/><shape type="sphere"><bsdf type="diffuse">'
                          '<spectrum name="reflectance" filename="$spd.spd"/></bsdf></shape>', parameters={"spd": "b"})
    assert str(tmp_path / "b.spd") in t.source_files and str(tmp_path / "a.spd") not in t.source_files
    assert t.materials[0].phong.k_d[1] < s.materials[0].phong.k_d[1]  # Mitsuba read b.spd, the darker one
