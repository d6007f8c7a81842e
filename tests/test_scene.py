"""Loading Mitsuba XML into the scene model: values read back through Mitsuba, unit conventions, and errors."""

import math
import os
import warnings

import numpy as np
import pytest

from benchmarks.scenes import icosphere, write_ply
from phongval.errors import SceneError
from phongval.raycast import camera_rays, pixel_samples
from phongval.scene import DirectionalLight, PointLight, SpotLight, load_scene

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
