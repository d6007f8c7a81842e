"""The fused lit path of `render` against the general path (G-buffer -> sample_terms -> shade_samples): the same
formula evaluated in two orders, so they must agree to float64 rounding (PATH_TOL)."""

import glob
import os

import numpy as np
import pytest

from phongval.caster import RayCaster, render, sample_terms, shade_samples
from phongval.scene import load_scene

PATH_TOL = 1e-12  # relative to the image maximum: summation order only
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = sorted(glob.glob(os.path.join(ROOT, "reference_scenes", "*.xml")))

MIXED = """<scene version="3.0.0">
  <sensor type="perspective"><float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, 3, 7" target="0, 0.7, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="36"/>
      <rfilter type="box"/></film></sensor>
  <bsdf type="twosided" id="floor"><bsdf type="diffuse"><rgb name="reflectance" value="0.4, 0.5, 0.6"/></bsdf></bsdf>
  <shape type="rectangle"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="5"/></transform>
    <ref id="floor"/></shape>
  <shape type="sphere"><point name="center" value="-1, 1, 0"/><float name="radius" value="0.8"/>
    <bsdf type="roughplastic"><float name="alpha" value="0.2"/></bsdf></shape>
  <shape type="cylinder"><point name="p0" value="1.2, 0, 0"/><point name="p1" value="1.2, 1.5, 0"/>
    <float name="radius" value="0.4"/><bsdf type="roughconductor"><float name="alpha" value="0.3"/></bsdf></shape>
  <shape type="disk"><transform name="to_world"><scale value="0.5"/><rotate x="1" angle="90"/>
    <translate x="0.2" y="2.5" z="1"/></transform>
    <emitter type="area"><rgb name="radiance" value="4"/></emitter></shape>
  <emitter type="point"><point name="position" value="2, 4, 3"/><rgb name="intensity" value="20"/></emitter>
  <emitter type="spot"><transform name="to_world"><lookat origin="-2, 5, 2" target="-1, 0, 0"/></transform>
    <rgb name="intensity" value="60"/></emitter>
  <emitter type="directional"><vector name="direction" value="1, -2, -1"/><rgb name="irradiance" value="0.7"/></emitter>
  <emitter type="constant"><rgb name="radiance" value="0.1"/></emitter>
</scene>"""


def general_path(scene, supersample, shadows):
    caster = RayCaster(scene)
    g = caster.primary(supersample)
    vals = shade_samples(scene, sample_terms(caster, g, shadows))
    cam = scene.camera
    return vals.reshape(cam.height * cam.width, supersample ** 2, 3).mean(axis=1).reshape(cam.height, cam.width, 3)


@pytest.mark.parametrize("path", SCENES + ["MIXED"], ids=lambda p: os.path.basename(p))
@pytest.mark.parametrize("supersample,shadows", [(1, True), (2, True), (2, False)])
def test_fused_lit_path_equals_general_path(tmp_path, path, supersample, shadows):
    if path == "MIXED":
        path = tmp_path / "mixed.xml"
        path.write_text(MIXED)
    scene = load_scene(str(path), resolution=(48, 36), area_light_samples=4)
    fused = render(scene, "lit", supersample=supersample, shadows=shadows, tile_samples=1 << 10)
    general = general_path(scene, supersample, shadows)
    assert np.all(np.isfinite(fused))
    scale = max(float(np.abs(general).max()), 1e-300)
    assert np.abs(fused - general).max() <= PATH_TOL * scale
    assert general.max() > 0  # the scene is actually lit


def test_tiling_does_not_change_the_image():
    # tiles of 1 row, of a few rows and the whole image give bit-for-bit the same pixels (each pixel is computed
    # from its own samples only)
    scene = load_scene(SCENES[0], resolution=(40, 30))
    a = render(scene, supersample=2, tile_samples=1)
    b = render(scene, supersample=2, tile_samples=700)
    c = render(scene, supersample=2, tile_samples=1 << 20)
    assert np.array_equal(a, b) and np.array_equal(b, c)


def test_basis_reshades_to_the_lit_render(tmp_path):
    # The per-term basis (coverage, emission, diffuse, specular(n)) recombined with any Phong parameters equals
    # the lit render with those parameters: the model is linear in K_E, K_A, K_D, K_S for fixed n.
    from phongval.caster import compute_basis
    from phongval.scene import PhongParams

    path = tmp_path / "mixed.xml"
    path.write_text(MIXED)
    scene = load_scene(str(path), resolution=(40, 30), area_light_samples=4)
    basis = compute_basis(scene, supersample=2, tile_samples=500)
    rng = np.random.default_rng(3)
    for n in (1.0, 37.0, 2e4):
        params = [PhongParams(k_e=rng.uniform(0, 1, 3), k_a=rng.uniform(0, 0.3, 3), k_d=rng.uniform(0, 0.3, 3),
                              k_s=rng.uniform(0, 2, 3), shininess=n) for _ in scene.materials]
        lit = render(scene, "lit", params={m.name: p for m, p in zip(scene.materials, params)}, supersample=2)
        again = basis.radiance(params)
        np.testing.assert_allclose(again, lit, rtol=1e-10, atol=1e-12 * lit.max())
    # pure pixels: all k*k samples on one material
    assert basis.pure.sum() > 0 and np.all(basis.coverage[basis.pure] <= 1)
