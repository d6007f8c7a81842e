"""Environment emitters (phongval.scene.envmap): Mitsuba's lookup, the median-cut quadrature against closed forms, and
the caster against Mitsuba under an envmap."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy import stats

from benchmarks.bench_envmap import env_scene_xml, map_directions, sky_map, write_map
from phongval.analysis import lighting_error
from phongval.caster import compute_basis, render
from phongval.errors import InputError, SceneError
from phongval.reference import render_reference
from phongval.scene import load_scene
from phongval.scene.envmap import DEFAULT_ENV_LIGHTS, EnvironmentMap, cell_power, median_cut
from phongval.scene.xml import white_lambertian_xml

# Mitsuba evaluates the map in float32: texels, the direction transform and the bilinear weights each round to
# ~6e-8; 1e-5 of the largest value bounds what that gives over the directions tested.
FLOAT32_RTOL = 1e-5
# float64 sums of closed-form cell integrals against a 12-node Gauss-Legendre rule of the same bilinear function
EXACT_RTOL = 1e-12
# the geometry comes from Mitsuba in float32 (the rectangle's vertices, hence its normal): ~1e-7 relative
GEOMETRY_RTOL = 1e-6
# two estimates that differ by the reference's noise alone: each pixel's (a - b)^2 / var_b, var_b from B batches,
# follows F(1, B - 1); its median over N independent pixels is F's median +- 1 / (2 f(median) sqrt(N)) (the sample
# median's standard error), and the test allows NOISE_SIGMAS of them. A sum over pixels is no test here: on a sky
# 1% of the pixels carry 60-70% of the squared difference, and that ratio ranged 0.65-1.17 over eight seeds.
NOISE_SIGMAS = 5.0
# the lighting error (noise removed) of the default N = 64 on the benchmark's sky: 0.0095 at 160x120, k = 4
# (benchmarks/bench_envmap.py (a), 4096 spp); 0.0188 at this test's 48x36, k = 2, where shadow-edge pixels weigh
# more (measured once, 512 spp). The bound is 1.6x the latter; N = 16 gives 0.088 here, N = 4 0.137.
LIGHTING_ERROR_BOUND = 0.03


def _mitsuba_env(xml: str):
    from phongval._mitsuba import mitsuba

    mi = mitsuba("scalar_rgb")
    return mi, mi.load_file(xml, optimize=False).environment()


def _mitsuba_eval(xml: str, dirs: np.ndarray) -> np.ndarray:
    """Mitsuba's envmap.eval for rays travelling along dirs (N, 3): si.wi = -d."""
    import drjit as dr

    mi, em = _mitsuba_env(xml)
    out = np.empty((len(dirs), 3))
    for i, d in enumerate(dirs):
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.wi = mi.Vector3f(*(-d))
        out[i] = np.array(em.eval(si))
    return out


def _bilinear(texels: np.ndarray, scale: float, theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """The test's own float64 version of Mitsuba's documented lookup in the map's frame: texel-centred in phi
    (periodic), rows on theta = pi j / (H - 1)."""
    H, W, _ = texels.shape
    x = (phi / (2 * np.pi)) % 1.0 * W - 0.5
    y = np.clip(theta / np.pi, 0, 1) * (H - 1)
    x0, y0 = np.floor(x).astype(int), np.minimum(np.floor(y).astype(int), H - 1)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    y1 = np.minimum(y0 + 1, H - 1)
    t = lambda yy, xx: texels[yy, xx % W]  # noqa: E731
    return scale * ((1 - fy) * ((1 - fx) * t(y0, x0) + fx * t(y0, x0 + 1))
                    + fy * ((1 - fx) * t(y1, x0) + fx * t(y1, x0 + 1)))


def _cell_nodes(H: int, W: int, nodes: int):
    """Gauss-Legendre nodes on every cell (theta rows j..j+1, phi between texel centres): theta, phi, weight
    (with sin theta), flattened."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    s, w = 0.5 * (x + 1), 0.5 * w
    dth, dph = np.pi / (H - 1), 2 * np.pi / W
    th = ((np.arange(H - 1)[:, None] + s[None, :]) * dth).reshape(-1)
    wt = (np.repeat(w[None, :], H - 1, 0) * dth).reshape(-1) * np.sin(th)
    ph = ((np.arange(W)[:, None] + 0.5 + s[None, :]) * dph).reshape(-1)
    wp = (np.repeat(w[None, :], W, 0) * dph).reshape(-1)
    T, P = np.meshgrid(th, ph, indexing="ij")
    return T.reshape(-1), P.reshape(-1), np.outer(wt, wp).reshape(-1)


def _dirs(theta, phi):
    return np.stack([np.sin(phi) * np.sin(theta), np.cos(theta), -np.cos(phi) * np.sin(theta)], -1)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return str(tmp_path_factory.mktemp("envmap"))


def _write_random_map(folder, name, H, W, seed=1):
    img = np.random.default_rng(seed).uniform(0.1, 2.0, (H, W, 3)).astype(np.float32)
    return write_map(os.path.join(folder, name), img), img


def test_lookup_is_mitsubas_eval(folder):
    # a random 12x7 map under a rotation and a scale: phongval's lookup against Mitsuba's emitter.eval
    path, _ = _write_random_map(folder, "random.exr", 7, 12)
    em = """<emitter type="envmap" id="env"><string name="filename" value="random.exr"/>
      <float name="scale" value="2.5"/><transform name="to_world">
      <rotate x="0.2672612419124244" y="0.5345224838248488" z="0.8017837257372732" angle="40"/></transform>
    </emitter>"""  # Mitsuba's rotate does not normalise its axis: a unit axis keeps to_world a rotation
    xml = env_scene_xml(folder, path, shapes="none", emitter=em, name="lookup.xml")
    with pytest.warns(RuntimeWarning, match="no shapes"):
        scene = load_scene(xml)
    d = np.random.default_rng(2).normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    want = _mitsuba_eval(xml, d)
    got = scene.environment.radiance(d)
    assert np.abs(got - want).max() <= FLOAT32_RTOL * np.abs(want).max()


def test_miss_rays_match_a_mitsuba_render(folder):
    # an empty scene under a smooth sky, brighter towards +x so that azimuth matters: every camera ray misses; the
    # caster (k = 8 strata) against Mitsuba's render (64 spp, pixel jitter is its only noise) differ by noise alone
    sky = sky_map(64, 33, sun=False) * (1 + 0.5 * map_directions(64, 33)[..., :1])
    path = write_map(os.path.join(folder, "sky_nosun.exr"), sky)
    xml = env_scene_xml(folder, path, shapes="none", width=64, height=48, rotate_y=25, name="empty.xml",
                        origin=(0, 1, 0), target=(1, 1.4, -1))
    with pytest.warns(RuntimeWarning, match="no shapes"):
        scene = load_scene(xml)
    batches = 8
    ref = render_reference(scene, "direct", spp=64, batches=batches)
    img = render(scene, supersample=8)
    q = ((img - ref.mean) ** 2 / ref.variance)[..., 1].ravel()  # one channel: the three share each pixel's jitter
    want = stats.f.median(1, batches - 1)
    se = 1.0 / (2.0 * stats.f.pdf(want, 1, batches - 1) * math.sqrt(q.size))
    assert abs(np.median(q) - want) <= NOISE_SIGMAS * se, (np.median(q), want, se)


ENV_MEAN_TOL = 5e-3  # issue 25 item 1: the environment's lighting within 0.5% of the closed form, over the image
CONVERGENCE = 4.0  # k = 1 -> 8 gives each pixel 64x the directions per region: its error must fall at least 4x


@pytest.mark.parametrize("n", [8, 64])
def test_constant_map_lights_a_plane_like_the_closed_form(folder, n):
    # a constant map of radiance L over a diffuse plane facing the map's pole: an unoccluded Lambertian
    # surface returns rho L (int over the hemisphere of L cos = pi L, times rho / pi); the constant emitter of the
    # same L gives the same through K_A I_AL = (rho / pi) (pi L), exactly. The map is a quadrature of sampled
    # directions (envmap.region_samples, a pixel's k x k samples taking a run of each region's): unbiased, so the
    # image's mean is rho L to the table's own quadrature error, and each pixel's error falls as k grows
    L = np.array([0.8, 1.0, 1.2])
    rho = 0.5
    path = write_map(os.path.join(folder, "constant.exr"), np.broadcast_to(L, (9, 16, 3)).astype(np.float32))
    view = dict(shapes="plane", width=24, height=16, origin=(0, 3, 0), target=(0, 0, 0), up=(0, 0, -1), fov=60)
    env = load_scene(env_scene_xml(folder, path, name="constant_env.xml", **view), env_lights=n)
    const = load_scene(env_scene_xml(
        folder, path, name="constant_emitter.xml",
        emitter=f'<emitter type="constant"><rgb name="radiance" value="{L[0]}, {L[1]}, {L[2]}"/></emitter>', **view))
    want = rho * L
    assert np.abs(render(const) - want).max() <= GEOMETRY_RTOL * want.max()
    rms = {}
    for k in (1, 8):
        rel = render(env, supersample=k) / want - 1
        rms[k] = float(np.sqrt(np.mean(rel ** 2)))
        if n == 64:
            assert abs(rel.mean()) <= ENV_MEAN_TOL, (k, rel.mean())
    assert rms[8] * CONVERGENCE <= rms[1], rms


def test_bright_patch_lights_the_plane_by_its_moment_and_the_sphere_as_mitsuba_does(folder):
    # a black 32x17 map with a 2x2-texel bright patch 50 degrees from the pole, turned 35 degrees about the pole:
    # over a plane facing the pole the caster must give rho / pi n . int L w dw (the patch lies wholly above the
    # horizon), computed here by integrating Mitsuba's own eval on Gauss-Legendre nodes mapped to the world by
    # Mitsuba's to_world: to ENV_MEAN_TOL over the image, at N = 1 and 4. The patch is 22 degrees across, so a
    # sphere on the plane casts a soft shadow, which one directional light of its moment could not give: against
    # Mitsuba's own direct render (analysis.lighting_error), the caster's bias stays within ENV_MEAN_TOL
    H, W = 17, 32
    img = np.zeros((H, W, 3), np.float32)
    img[4:6, 10:12] = (1000.0, 800.0, 600.0)
    path = write_map(os.path.join(folder, "patch.exr"), img)
    em = """<emitter type="envmap" id="env"><string name="filename" value="patch.exr"/>
      <transform name="to_world"><rotate y="1" angle="35"/></transform></emitter>"""
    xml = env_scene_xml(folder, path, shapes="plane", emitter=em, name="patch_plane.xml", width=24, height=16,
                        origin=(0, 3, 0), target=(0, 0, 0), up=(0, 0, -1), fov=60)
    th, ph, w = _cell_nodes(H, W, 8)
    mi, env = _mitsuba_env(xml)
    to_world = np.array(mi.traverse(env)["to_world"].matrix, np.float64).reshape(4, 4)[:3, :3]
    dirs = _dirs(th, ph) @ to_world.T
    vals = _mitsuba_eval(xml, dirs)
    moment = np.einsum("n,nc,nk->ck", w, vals, dirs)  # int L_c w dw
    rho = 0.5
    want = rho / np.pi * moment[:, 1]  # n = +Y
    for n in (1, 4):
        got = render(load_scene(xml, env_lights=n), supersample=4)
        assert abs(float(np.mean(got / want - 1))) <= ENV_MEAN_TOL, n
    sphere = env_scene_xml(folder, path, emitter=em, name="patch_sphere.xml", width=40, height=30)
    err = lighting_error(load_scene(sphere, env_lights=1), supersample=4, spp=256, batches=8)
    assert abs(err.bias) <= ENV_MEAN_TOL, err.to_dict()


def test_quadrature_power_is_the_maps_integral(folder):
    # sum over the lights of int L dw = int over the sphere of the bilinear map: against the test's own bilinear
    # function on 12-node Gauss-Legendre cells, and the constant map's 4 pi L
    H, W, scale = 9, 14, 1.75  # exact in float32, as Mitsuba holds it
    path, texels = _write_random_map(folder, "power.exr", H, W, seed=3)
    em = f"""<emitter type="envmap" id="env"><string name="filename" value="power.exr"/>
      <float name="scale" value="{scale}"/></emitter>"""
    with pytest.warns(RuntimeWarning, match="no shapes"):
        env = load_scene(env_scene_xml(folder, path, shapes="none", emitter=em, name="power.xml")).environment
    th, ph, w = _cell_nodes(H, W, 12)
    want = np.einsum("n,nc->c", w, _bilinear(texels.astype(np.float64), scale, th, ph))
    for n in (1, 7, 50, (H - 1) * W):
        q = median_cut(env, n, "power")
        assert len(q.irradiance) == n
        assert np.abs(q.irradiance.sum(axis=0) - want).max() <= EXACT_RTOL * want.max()
        assert np.abs(q.power.sum(axis=0) - want).max() <= EXACT_RTOL * want.max()
        assert abs(q.solid_angle.sum() - 4 * np.pi) <= EXACT_RTOL * 4 * np.pi
    const = EnvironmentMap(name="c", data=np.ones((5, 8, 3)), scale=2.0, to_world=np.eye(4))
    assert np.abs(cell_power(const).sum(axis=(0, 1)) - 8 * np.pi).max() <= EXACT_RTOL * 8 * np.pi


def test_sphere_under_envmap_agrees_with_mitsuba_within_the_lighting_error(folder):
    # the benchmark's scene (a diffuse sphere on a plane under a sun and sky) at 48x36: the caster with
    # K_D = rho / pi against Mitsuba's direct render departs by the lighting error alone, which lighting_error
    # measures on the white-Lambertian version of the scene
    path = write_map(os.path.join(folder, "sky.exr"), sky_map())
    scene = load_scene(env_scene_xml(folder, path, width=48, height=36, name="sky_scene.xml"))
    assert sum(lt.name.startswith("sky#env") for lt in scene.lights) == DEFAULT_ENV_LIGHTS
    err = lighting_error(scene, supersample=2, spp=512, batches=8)
    assert err.excess <= LIGHTING_ERROR_BOUND
    ref = render_reference(scene, "direct", spp=512, batches=8)
    img = render(scene, supersample=2)
    m = err.mask
    r, c, v = ref.mean[m], img[m], ref.variance[m]
    signal = np.sum(r * r)
    excess = math.sqrt(max(np.sum((c - r) ** 2) - np.sum(v), 0.0) / signal)
    assert excess <= LIGHTING_ERROR_BOUND
    # the coloured scene's departure is the white scene's lighting error: the two agree to within the
    # uncertainty of each excess (its noise part is known to sqrt(2 / values) relative)
    spread = 3 * math.sqrt(2 / r.size) * (err.noise ** 2 + np.sum(v) / signal) / max(err.excess, 1e-3)
    assert abs(excess - err.excess) <= 0.2 * err.excess + spread


def test_basis_and_render_show_the_same_environment(folder):
    # the fused lit kernel and the basis (fit path) must show the same misses and the same env lighting
    path = write_map(os.path.join(folder, "sky_small.exr"), sky_map(64, 33))
    scene = load_scene(env_scene_xml(folder, path, width=32, height=24, name="paths.xml"), env_lights=16)
    img = render(scene, supersample=2)
    basis = compute_basis(scene, supersample=2)
    again = basis.radiance([m.phong for m in scene.materials])
    assert basis.miss.max() > 0.5  # some pixels see the sky
    assert np.abs(img - again).max() <= 1e-12 * img.max()


def test_white_lambertian_xml_replaces_every_bsdf(folder):
    # top-level, referenced, two-sided, missing and included BSDFs all become white Lambertians
    inc = os.path.join(folder, "inc.xml")
    with open(inc, "w") as f:
        f.write('<scene version="3.0.0"><shape type="sphere" id="b"><point name="center" value="3, 0, 0"/>'
                '<bsdf type="roughplastic"/></shape></scene>')
    src = os.path.join(folder, "mixed.xml")
    with open(src, "w") as f:
        f.write('<scene version="3.0.0"><bsdf type="conductor" id="metal"/>'
                '<shape type="sphere" id="a"><ref id="metal"/></shape>'
                '<shape type="rectangle" id="c"><bsdf type="twosided"><bsdf type="plastic"/></bsdf></shape>'
                '<shape type="disk" id="d"/><include filename="inc.xml"/></scene>')
    out = os.path.join(folder, "sub", "white.xml")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        f.write(white_lambertian_xml(src))
    from phongval._mitsuba import mitsuba

    mi = mitsuba("scalar_rgb")
    ms = mi.load_file(out, optimize=False)
    kinds = {}
    for shape in ms.shapes():
        b = shape.bsdf()
        kinds[shape.id()] = b.class_name()
        inner = b if b.class_name() == "SmoothDiffuse" else None
        if inner is None:
            p = mi.traverse(b)
            refl = [k for k in p.keys() if k.endswith("reflectance.value")]
            assert refl and all(np.allclose(np.array(p[k]), 1.0) for k in refl)
        else:
            assert np.allclose(np.array(mi.traverse(b)["reflectance.value"]), 1.0)
    assert kinds == {"a": "SmoothDiffuse", "b": "SmoothDiffuse", "c": "TwoSidedBRDF", "d": "SmoothDiffuse"}
    assert ET.fromstring(white_lambertian_xml(src)).find("include") is None


def test_bad_environment_input(folder):
    path, _ = _write_random_map(folder, "bad.exr", 5, 8)
    em = """<emitter type="envmap" id="env"><string name="filename" value="bad.exr"/>
      <transform name="to_world"><scale value="2"/></transform></emitter>"""
    with pytest.raises(SceneError, match="to_world has a scale"):
        load_scene(env_scene_xml(folder, path, shapes="plane", emitter=em, name="scaled.xml"))
    ok = env_scene_xml(folder, path, shapes="plane", name="ok.xml")
    for n in (0, 4 * 8 + 1):
        with pytest.raises(InputError, match="--env-lights: expected an integer from 1 to 32"):
            load_scene(ok, env_lights=n)


def test_diffuse_sphere_under_envmap_is_fitted_to_rho_over_pi_within_the_lighting_error(folder):
    """A known answer under an environment map (issues 23 item 5, 25 item 1): the benchmark's sky scene at 48x36,
    its sphere Lambertian (rho (0.7, 0.5, 0.3)) under Mitsuba's direct integrator, where the Phong answer is K_D = rho / pi
    and no specular term. The fitted K_D departs from it by at most what the report states of the caster's light
    transport: the lighting error's |bias| + excess (lighting_error, measured on the white-Lambertian scene; the
    default 64 directional lights from the map)."""
    from phongval import fitting as F

    path = write_map(os.path.join(folder, "sky_fit.exr"), sky_map())
    scene = load_scene(env_scene_xml(folder, path, width=48, height=36, name="sky_fit.xml"))
    err = lighting_error(scene, supersample=2, spp=512, batches=8)
    ref = render_reference(scene, "direct", spp=512, batches=8)
    data = F.material_data(scene, compute_basis(scene, supersample=2), ref, "clay", "direct")
    r = F.fit_material(data, F.FitConfig(posterior=False))
    assert "D" in r.model and "S" not in r.model, r.model
    rel = np.asarray(r.params.k_d) / (np.array([0.7, 0.5, 0.3]) / math.pi) - 1
    bound = abs(err.bias) + err.excess
    print(f"K_D / (rho / pi) - 1 = {rel}, lighting error |bias| + excess = {bound:.4f}, model {r.model}")
    assert np.all(np.abs(rel) <= bound), (rel, err.to_dict())
    # and within issue 25's 0.5% (with one fixed direction per region it read 3.7-6.7% high)
    assert np.all(np.abs(rel) <= ENV_MEAN_TOL), rel


SAMPLED_POWER_TOL = 0.02  # 256 directions per region, stratified over its cells: measured 0.01-0.9% on these maps


@pytest.mark.parametrize("kind", ["random", "pole_row", "pole_texel"])
def test_region_samples_integrate_the_maps_power(kind):
    # the mean of a region's estimates L / pdf is an unbiased estimate of int L dw over it (envmap.region_samples),
    # so their sum over the regions is the map's closed-form power (cell_power), to the sampling error: also where
    # the light sits on the pole row, whose solid angle vanishes at one edge (a linear density in theta there drew
    # nothing, or had an unbounded ratio)
    from phongval.scene.envmap import region_samples

    data = {"random": np.random.default_rng(3).random((9, 16, 3)) + 0.1,
            "pole_row": np.zeros((9, 16, 3)), "pole_texel": np.zeros((9, 16, 3))}[kind]
    if kind == "pole_row":
        data[0] = 1.0
    if kind == "pole_texel":
        data[0, 3] = 5.0
    env = EnvironmentMap(name="m", data=data, scale=1.0, to_world=np.eye(4))
    quad = median_cut(env, 8 if kind == "random" else 1)
    dirs, irr = region_samples(env, quad)
    assert np.allclose(np.linalg.norm(dirs, axis=-1), 1.0)
    est = irr.mean(axis=1).sum(axis=0)
    np.testing.assert_allclose(est, cell_power(env).sum(axis=(0, 1)), rtol=SAMPLED_POWER_TOL)
