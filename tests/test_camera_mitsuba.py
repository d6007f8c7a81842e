"""Camera rays of the ray caster against Mitsuba's own sensor.sample_ray, for every fov_axis and both aspect
ratios. Mitsuba computes in float32, so directions agree to float32 rounding (~1e-7); we allow RAY_TOL."""

import math

import numpy as np
import pytest

from phongval._mitsuba import mitsuba
from phongval.caster import camera_rays
from phongval.scene import load_scene, x_fov_from

RAY_TOL = 2e-6  # float32 rounding of Mitsuba's ray directions and near-plane origins, with margin

SENSOR = """<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="{fov}"/> <string name="fov_axis" value="{axis}"/>
    <float name="near_clip" value="0.05"/>
    <transform name="to_world"><lookat origin="1, 2, 7" target="0.3, 0.5, 0" up="0.1, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/>
      <rfilter type="box"/></film>
  </sensor>
  <shape type="sphere"/>
</scene>"""


@pytest.mark.parametrize("axis", ["x", "y", "diagonal", "smaller", "larger"])
@pytest.mark.parametrize("size", [(40, 24), (24, 40)])
def test_camera_rays_match_mitsuba_sample_ray(tmp_path, axis, size):
    w, h = size
    path = tmp_path / "cam.xml"
    path.write_text(SENSOR.format(fov=37.5, axis=axis, w=w, h=h))
    scene = load_scene(str(path))
    cam = scene.camera
    # our own fov conversion agrees with the x_fov Mitsuba reports (read back by load_scene)
    assert x_fov_from(37.5, axis, w, h) == pytest.approx(cam.x_fov, rel=1e-6)
    mi = mitsuba("scalar_rgb")
    ms = mi.load_file(str(path))
    sensor = ms.sensors()[0]
    rng = np.random.default_rng(7)
    fx = np.concatenate([[0.5, w - 0.5, 0.5, w - 0.5, w / 2], rng.uniform(0, w, 40)])
    fy = np.concatenate([[0.5, 0.5, h - 0.5, h - 0.5, h / 2], rng.uniform(0, h, 40)])
    o, d, tnear, _ = camera_rays(cam, fx, fy)
    for i in range(len(fx)):
        ray, _ = sensor.sample_ray(0.0, 0.0, mi.Point2f(fx[i] / w, fy[i] / h), mi.Point2f(0.5, 0.5))
        md = np.array(ray.d, dtype=np.float64)
        mo = np.array(ray.o, dtype=np.float64)
        assert np.abs(d[i] - md).max() < RAY_TOL, (i, d[i], md)
        # Mitsuba starts the ray on the near plane: o + d * near / cos
        assert np.abs(o[i] + d[i] * tnear[i] - mo).max() < RAY_TOL * 10, (i, o[i] + d[i] * tnear[i], mo)


def test_fov_conversion_closed_forms():
    # y axis: tan(x/2) = tan(y/2) * W/H; diagonal: tan(x/2) = tan(diag/2) * W / sqrt(W^2 + H^2)
    assert x_fov_from(30, "y", 200, 100) == pytest.approx(math.degrees(2 * math.atan(2 * math.tan(math.radians(15)))))
    assert x_fov_from(30, "diagonal", 300, 400) == pytest.approx(
        math.degrees(2 * math.atan(math.tan(math.radians(15)) * 300 / 500)))
    assert x_fov_from(30, "smaller", 100, 200) == 30  # portrait: x is the smaller axis
    assert x_fov_from(30, "larger", 200, 100) == 30
