"""Mitsuba references: correspondence with the caster, honest noise, the cache, variants, and the regression
check of the caster (which must pass on Phong-exact scenes and must fail when the caster is wrong)."""

import dataclasses
import os
import subprocess
import warnings

import numpy as np
import pytest

import phongval._mitsuba as pm
from phongval import regress
from phongval.caster import render
from phongval.errors import InputError, PhongvalError
from phongval.imageio import write_image
from phongval.reference import ReferenceCache, check_correspondence, load_reference, render_reference, save_reference
from phongval.scene import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
# The worst correspondence of each bundled scene at its own resolution, as `python tests/correspondence_figures.py`
# printed it (Mitsuba 3 llvm_ad_rgb; scene: (hit position error relative to the scene size, sign-aware normal error
# 1 - n.n')); no scene has a mask, shape or edge-tie mismatch nor a flipped normal. The test allows CORR_MARGIN
# times each: float32 rounding in Mitsuba moves with its version and JIT back-end, not by orders of magnitude.
CORR_WORST = {
    "area_light_room.xml": (1.01e-06, 7.03e-11), "conductor_copper_directional.xml": (2.67e-07, 1.04e-11),
    "conductor_gold_directional.xml": (2.67e-07, 1.04e-11), "diffuse_directional.xml": (2.67e-07, 1.04e-11),
    "diffuse_mesh_two_lights.xml": (2.37e-07, 5.59e-12), "diffuse_room_point.xml": (1.01e-06, 7.03e-11),
    "diffuse_sphere_point.xml": (2.67e-07, 1.04e-11), "diffuse_spot.xml": (2.67e-07, 1.04e-11),
    "glass_mirror.xml": (6.31e-07, 1.18e-10), "plastic_and_clay_room.xml": (2.72e-06, 6.62e-10),
    "plastic_beckmann_a0.05.xml": (2.67e-07, 1.04e-11), "plastic_beckmann_a0.15.xml": (2.67e-07, 1.04e-11),
    "plastic_beckmann_a0.30.xml": (2.67e-07, 1.04e-11), "plastic_ggx_a0.05.xml": (2.67e-07, 1.04e-11),
    "plastic_ggx_a0.15.xml": (2.67e-07, 1.04e-11), "plastic_ggx_a0.30.xml": (2.67e-07, 1.04e-11),
    "principled_point.xml": (2.67e-07, 1.04e-11), "roughconductor_directional.xml": (2.67e-07, 1.04e-11),
    "roughplastic_sphere_spot.xml": (2.67e-07, 1.04e-11), "several_lights.xml": (5.56e-07, 5.57e-11),
}
# the cropped mixed-shape scene below, measured the same way (check_correspondence on it): 2.34e-6 and 3.5e-9
MIXED_CROP_WORST = (2.34e-06, 3.53e-09)
CORR_MARGIN = 2.0


def scene_path(name):
    return os.path.join(SCENES, name)


def test_every_bundled_scene_has_a_measured_worst_case():
    assert set(CORR_WORST) == {f for f in os.listdir(SCENES) if f.endswith(".xml")}


@pytest.mark.parametrize("name", sorted(CORR_WORST))
def test_correspondence_on_bundled_scenes(name):
    c = check_correspondence(load_scene(scene_path(name)))
    assert c.mask_mismatches == 0 and c.shape_mismatches == 0 and c.edge_ties == 0 and c.normal_flips == 0
    pos, nrm = CORR_WORST[name]
    assert c.max_position_error <= CORR_MARGIN * pos and c.max_normal_error <= CORR_MARGIN * nrm, c
    assert c.hit_pixels > 0 and c.passed


def test_correspondence_with_analytic_shapes_and_crop(tmp_path):
    from test_render_paths import MIXED

    xml = MIXED.replace('<integer name="height" value="36"/>', '<integer name="height" value="36"/>'
                        '<integer name="crop_offset_x" value="6"/><integer name="crop_offset_y" value="4"/>'
                        '<integer name="crop_width" value="30"/><integer name="crop_height" value="25"/>')
    p = tmp_path / "mixed.xml"
    p.write_text(xml)
    scene = load_scene(str(p))
    assert (scene.camera.width, scene.camera.height) == (30, 25)
    c = check_correspondence(scene)
    assert c.mask_mismatches == 0 and c.shape_mismatches == 0
    assert c.max_position_error <= CORR_MARGIN * MIXED_CROP_WORST[0], c
    assert c.max_normal_error <= CORR_MARGIN * MIXED_CROP_WORST[1], c


def flipped_normals(scene, material):
    """The caster's pixel-centre G-buffer with the shading normals of one material's samples reversed."""
    from phongval.caster import RayCaster

    caster = RayCaster(scene)
    g = caster.primary(1)
    on = (g.material == scene.material_index(material))[:, None]
    return caster, dataclasses.replace(g, n_sh=np.where(on, -g.n_sh, g.n_sh)), int(on.sum())


def test_a_flipped_one_sided_normal_fails_the_correspondence():
    # clay is one-sided: a reversed normal turns its front away from the camera (the caster would shade it black)
    scene = load_scene(scene_path("diffuse_sphere_point.xml"), resolution=(40, 30))
    caster, g, flipped = flipped_normals(scene, "clay")
    c = check_correspondence(scene, caster=caster, gbuffer=g)
    assert flipped > 0 and c.max_normal_error == pytest.approx(2.0, abs=1e-9) and not c.passed
    assert c.mismatched_pixels == flipped and c.normal_flips == 0  # each flipped pixel left out, none excused


def test_a_few_disagreeing_pixels_are_left_out_and_the_check_passes_up_to_the_stated_share():
    # issue 25: 51 pixels of a public OBJ with opposite normals rejected a whole scene. Flip the normals of k of
    # clay's pixels: up to DISAGREE_SHARE of the hit pixels they are left out and the check passes; beyond it fails
    from phongval.caster import RayCaster
    from phongval.reference.correspondence import DISAGREE_SHARE

    scene = load_scene(scene_path("diffuse_sphere_point.xml"), resolution=(40, 30))
    caster = RayCaster(scene)
    g = caster.primary(1)
    clay = np.nonzero(g.material == scene.material_index("clay"))[0]
    hits = check_correspondence(scene, caster=caster, gbuffer=g).hit_pixels
    for k, ok in ((int(DISAGREE_SHARE * hits), True), (int(DISAGREE_SHARE * hits) + 1, False)):
        on = np.zeros(len(g.n_sh), bool)
        on[clay[:k]] = True
        c = check_correspondence(scene, caster=caster, gbuffer=dataclasses.replace(
            g, n_sh=np.where(on[:, None], -g.n_sh, g.n_sh)))
        assert c.mismatched_pixels == k and c.max_normal_error == pytest.approx(2.0, abs=1e-9), c.to_dict()
        assert c.passed is ok and c.to_dict()["disagree_share"] == pytest.approx(k / hits, rel=1e-12)


def test_a_flipped_two_sided_normal_is_counted_not_failed():
    # walls is twosided: the caster orients its normal towards the viewer, so a flip changes no pixel; it is counted
    scene = load_scene(scene_path("diffuse_room_point.xml"), resolution=(40, 30))
    caster, g, flipped = flipped_normals(scene, "walls")
    c = check_correspondence(scene, caster=caster, gbuffer=g)
    assert flipped > 0 and c.normal_flips == flipped and c.passed, c
    assert c.max_normal_error <= CORR_MARGIN * CORR_WORST["diffuse_room_point.xml"][1]


@pytest.mark.parametrize("name", regress.PHONG_EXACT_SCENES)
def test_caster_agrees_with_mitsuba_where_phong_is_exact(tmp_path, name):
    zt, info = regress.regress_scene(scene_path(name), cache=ReferenceCache(str(tmp_path)))
    assert zt.ok and info["failed_pixels"] == 0, info  # every pixel (issue 12)


@pytest.fixture(scope="module")
def sphere_reference(tmp_path_factory):
    """diffuse_sphere_point.xml at its own 160x120: the scene, its direct reference (256 spp, 16 batches) and the
    caster's correct image (k = 8), as regress renders them."""
    scene = load_scene(scene_path("diffuse_sphere_point.xml"))
    ref = render_reference(scene, "direct", spp=256, batches=16,
                           cache=ReferenceCache(str(tmp_path_factory.mktemp("sphere"))))
    return scene, ref, render(scene, supersample=8)


def test_regression_check_can_fail(tmp_path, sphere_reference):
    # K_D 2% too large on the sphere: a systematic error the t-test must see in far more than 0.5% of pixels
    scene, ref, _ = sphere_reference
    clay = scene.materials[scene.material_index("clay")].phong
    wrong = render(scene, supersample=8, params={"clay": dataclasses.replace(clay, k_d=clay.k_d * 1.02)})
    assert not regress.z_test(ref.mean, ref.variance, wrong, 16).ok
    # and the seed's (D.L)^sd falloff is not Mitsuba's spot
    spot = load_scene(scene_path("diffuse_spot.xml"), spot_falloff="seed")
    ref = render_reference(spot, "direct", spp=256, batches=16, cache=ReferenceCache(str(tmp_path)))
    assert not regress.z_test(ref.mean, ref.variance, render(spot, supersample=8), 16).ok


OLD_PASS_FRACTION = 0.995  # what regress allowed before issue 12: 0.5% of pixels arbitrarily wrong (96 at 160x120)


def eroded_outline(img, mask, part):
    """img with the pixels of mask's outline (mask pixels with a 4-neighbour outside it) where `part` (H, W) is
    True replaced by an outside 4-neighbour's value: the object's silhouette eroded by one pixel there."""
    from scipy import ndimage

    out = img.copy()
    edge = mask & ~ndimage.binary_erosion(mask) & part
    H, W = mask.shape
    for y, x in zip(*np.nonzero(edge)):
        for dy, dx in ((0, -1), (0, 1), (-1, 0), (1, 0)):
            if 0 <= y + dy < H and 0 <= x + dx < W and not mask[y + dy, x + dx]:
                out[y, x] = img[y + dy, x + dx]
                break
    return out, int(edge.sum())


def test_a_one_pixel_silhouette_bug_fails_every_pixel_but_passed_the_old_allowance(sphere_reference):
    # the caster's image with the left half of the sphere's outline eroded by one pixel (the floor's value seen
    # where the ball's edge pixels should be): 100 pixels changed, of which 51 fail the z-test (measured with this
    # test's own z_test; thin-coverage edge pixels stay within the noise); 51 of 19200 is 0.27%, inside the old
    # 0.5% allowance, while the whole outline (200 pixels, 126 failing) would have failed either rule
    from phongval.caster import RayCaster

    scene, ref, img = sphere_reference
    H, W = img.shape[:2]
    g = RayCaster(scene).primary(1)
    ball = (g.material == scene.material_index("clay")).reshape(H, W)
    left = np.broadcast_to(np.arange(W)[None, :] < np.nonzero(ball)[1].mean(), (H, W))
    bug, changed = eroded_outline(img, ball, left)
    assert 50 <= changed <= 150
    assert regress.z_test(ref.mean, ref.variance, img, 16).ok  # the correct image passes
    zt = regress.z_test(ref.mean, ref.variance, bug, 16)
    assert 10 <= zt.failed_pixels < (1 - OLD_PASS_FRACTION) * H * W, zt.failed_pixels  # some tens of pixels
    assert zt.pass_fraction >= OLD_PASS_FRACTION  # the old rule would have passed it
    assert not zt.ok  # every pixel must pass now
    # regress's floor (the integrand's spread over each pixel / spp, from a correct caster) leaves the bug failing
    from phongval.caster import compute_basis

    floor = regress.pixel_spread(scene, compute_basis(scene, 8)) / 256
    zt = regress.z_test(ref.mean, ref.variance, bug, 16, floor=floor)
    assert 10 <= zt.failed_pixels and not zt.ok, zt.failed_pixels
    assert regress.z_test(ref.mean, ref.variance, img, 16, floor=floor).ok


# with delta lights and the direct integrator the only noise of a pixel is where its camera samples land, so its
# variance of the mean is the integrand's spread over the pixel / spp: Mitsuba's batch variances estimate it (15 dof
# each: the ratio's median is chi2_15's median / 15 = 0.956 for an exact spread; measured 0.94 over 630 edge pixels,
# the caster's 64 strata per pixel estimating the spread); SPREAD_RATIO allows for both estimates' noise
SPREAD_RATIO = (0.75, 1.25)


def test_pixel_spread_predicts_mitsubas_variance_at_edges(sphere_reference):
    from phongval.caster import compute_basis

    scene, ref, _ = sphere_reference
    spread = regress.pixel_spread(scene, compute_basis(scene, 8))
    edge = spread[..., 1] > 1e-3 * spread[..., 1].max()
    ratio = ref.variance[..., 1][edge] * 256 / spread[..., 1][edge]
    assert edge.sum() >= 300 and SPREAD_RATIO[0] <= np.median(ratio) <= SPREAD_RATIO[1], (edge.sum(), np.median(ratio))


def test_noise_estimate_is_honest():
    # Two independent references of a path-traced rough plastic scene (different seeds): if the variance of each
    # mean is unbiased, E[(m1 - m2)^2] = E[v1 + v2], so the ratio of the sums over all pixels is ~1 (`pytest -s`
    # prints it); NOISE_TOL covers the scatter of heavy-tailed path-tracing noise between seed pairs, while a
    # variance missing its 1/B (B = 16) would give 1/16.
    NOISE_TOL = 0.1
    scene = load_scene(scene_path("roughplastic_sphere_spot.xml"), resolution=(80, 60))
    a = render_reference(scene, "path", spp=256, batches=16, seed=0, max_depth=3)
    b = render_reference(scene, "path", spp=256, batches=16, seed=500, max_depth=3)
    ratio = ((a.mean - b.mean) ** 2).sum() / (a.variance + b.variance).sum()
    print(f"noise estimate: sum (m1 - m2)^2 / sum (v1 + v2) = {ratio:.4f} (seeds 0 and 500, 256 spp, 16 batches)")
    assert abs(ratio - 1) < NOISE_TOL
    assert np.mean(a.variance > 0) > 0.5  # noise is measured where the scene is lit


def test_cache_hit_corruption_and_keys(tmp_path):
    cache = ReferenceCache(str(tmp_path))
    scene = load_scene(scene_path("diffuse_spot.xml"), resolution=(40, 30))
    first = render_reference(scene, "direct", spp=16, batches=4, cache=cache)
    assert first.meta.get("cache") != "hit"
    entries = os.listdir(cache.root)
    assert len(entries) == 1 and entries[0].endswith(".exr")  # one entry, no temporary files left
    second = render_reference(scene, "direct", spp=16, batches=4, cache=cache)
    assert second.meta["cache"] == "hit"
    np.testing.assert_array_equal(second.mean, first.mean.astype(np.float32))
    # a truncated entry is detected, removed and rendered again
    path = cache.path(first.meta["key"])
    with open(path, "r+b") as f:
        f.truncate(os.path.getsize(path) // 3)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        third = render_reference(scene, "direct", spp=16, batches=4, cache=cache)
    assert any("corrupt" in str(x.message) for x in w)
    assert third.meta.get("cache") != "hit" and np.allclose(third.mean, first.mean)
    assert load_reference(path).meta["key"] == first.meta["key"]
    # every setting is part of the key
    other = render_reference(scene, "direct", spp=32, batches=4, cache=cache)
    assert other.meta["key"] != first.meta["key"]


def test_referenced_files_change_the_key(tmp_path):
    import shutil

    for f in ("diffuse_mesh_two_lights.xml", "meshes/icosphere3.ply"):
        os.makedirs(tmp_path / os.path.dirname(f), exist_ok=True)
        shutil.copy(scene_path(f), tmp_path / f)
    from phongval.reference import request_key
    from phongval.reference.render import reference_request

    key = lambda: request_key(reference_request(load_scene(str(tmp_path / "diffuse_mesh_two_lights.xml")),  # noqa: E731
                                                "direct", 8, 2, 0, 8, "llvm_ad_rgb"))
    k0 = key()
    from benchmarks.scenes import icosphere, write_ply

    V, F = icosphere(3)
    write_ply(str(tmp_path / "meshes/icosphere3.ply"), V * 1.001, F, V)  # the same mesh, 0.1% larger
    assert key() != k0


def test_overrides_are_recorded(tmp_path):
    p = tmp_path / "g.xml"
    p.write_text(open(scene_path("diffuse_sphere_point.xml")).read()
                 .replace('<rfilter type="box"/>', '<rfilter type="gaussian"/>')
                 .replace('<sampler type="independent">', '<sampler type="stratified">'))
    ref = render_reference(load_scene(str(p), resolution=(20, 15)), "direct", spp=8, batches=2)
    text = " ".join(ref.meta["overrides"])
    assert "GaussianFilter replaced by box" in text and "StratifiedSampler replaced by independent" in text


def test_variant_falls_back_to_scalar_with_a_warning(monkeypatch):
    monkeypatch.setattr(pm, "probe_variant", lambda v: v.startswith("scalar"))
    with pytest.warns(RuntimeWarning, match="falling back"):
        assert pm.choose_variant() == "scalar_rgb"
    with pytest.raises(InputError, match="not a Mitsuba variant"):
        pm.choose_variant("llvm_nonsense")


def test_llvm_probe_runs_here():
    # the project's set-up installs libllvm19; the llvm variant must then work (and be chosen by default)
    assert pm.probe_variant("llvm_ad_rgb")


def test_scalar_variant_renders_the_same_reference():
    scene = load_scene(scene_path("diffuse_directional.xml"), resolution=(12, 9))
    s = render_reference(scene, "direct", spp=4, batches=2, variant="scalar_rgb")
    assert s.meta["variant"] == "scalar_rgb" and np.all(np.isfinite(s.mean))
    # directional light on diffuse surfaces is deterministic per sample: both variants measure the same radiance
    # (up to the pixel jitter, which the box-filter estimate of 4 samples leaves in silhouette pixels)
    ll = render_reference(scene, "direct", spp=4, batches=2, variant="llvm_ad_rgb")
    assert np.median(np.abs(s.mean - ll.mean)) < 1e-6


def test_nonfinite_and_wrong_size_references(tmp_path):
    mean = np.ones((6, 8, 3))
    mean[2, 5, 1] = np.nan
    p = tmp_path / "r.exr"
    save_reference(str(p), dataclasses.replace(render_reference.__globals__["Reference"](mean=mean,
                                                                                         variance=mean * 0 + 1e-4)))
    ref = load_reference(str(p))
    with pytest.raises(PhongvalError, match=r"1 pixels are NaN or Inf \(first at x=5, y=2\)"):
        ref.check_finite(str(p))
    with pytest.raises(InputError, match="reference is 8x6, the scene renders 10x6"):
        load_reference(str(p), expect_shape=(6, 10))
    plain = tmp_path / "plain.exr"
    write_image(str(plain), mean)
    with pytest.raises(InputError, match="lacks channel var.R"):
        load_reference(str(plain))


def test_golden_arrays_match():
    for name in regress.GOLDEN_SCENES:
        g = regress.golden_check(name)
        assert g["ok"], g


def test_cli_reference(tmp_path):
    # the command line's entry point in this process (cli_here): its output, cache hits and one-line errors
    from cli_here import run_here

    out = tmp_path / "ref.exr"
    env = {**os.environ, "PHONGVAL_CACHE": str(tmp_path / "cache")}
    cmd = ["reference", scene_path("diffuse_spot.xml"), "--integrator", "direct", "--spp", "16", "--batches", "4",
           "--resolution", "40x30", "--out", str(out)]
    r1 = run_here(cmd, tmp_path, env)
    assert r1.returncode == 0, r1.stderr
    assert "rendered in" in r1.stdout and "override: sample count 64 replaced by 16" in r1.stdout
    r2 = run_here(cmd, tmp_path, env)
    assert r2.returncode == 0 and "cache hit" in r2.stdout
    ref = load_reference(str(out), expect_shape=(30, 40))
    assert ref.meta["integrator"] == "direct" and ref.meta["spp"] == 16 and ref.meta["batches"] == 4
    bad = run_here(["reference", str(tmp_path / "none.xml"), "--out", str(tmp_path / "x.exr")], tmp_path, env)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "none.xml" in bad.stderr


def test_cli_regress_passes(tmp_path):
    from cli_here import run_here

    r = run_here(["regress", "--no-cache"], tmp_path, dict(os.environ))
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count("PASS") == len(regress.PHONG_EXACT_SCENES) + len(regress.GOLDEN_SCENES)


# ------------------------------------------------------------------------------- scene forms in the reference
EMITTER_RADIANCE = 3.0  # L_e of the panel below: what a camera sees of an unhidden emitter
SMALL = ('<scene version="3.0.0"><default name="L" value="{L}"/>{integrator}<sensor type="perspective">'
         '<float name="fov" value="30"/><transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" '
         'up="0, 1, 0"/></transform><film type="hdrfilm"><integer name="width" value="8"/>'
         '<integer name="height" value="6"/><rfilter type="box"/></film></sensor>'
         '<shape type="rectangle" id="panel"><emitter type="area"><rgb name="radiance" value="$L"/></emitter>'
         '</shape></scene>')


def _small(tmp_path, integrator="", L=EMITTER_RADIANCE):
    p = tmp_path / "small.xml"
    p.write_text(SMALL.format(integrator=integrator, L=L))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return str(p)


def test_path_tracer_at_mitsubas_default_depth(tmp_path):
    # <integrator type="path"/> has max_depth -1 (unbounded); it used to reach Mitsuba as 4294967295 and crash
    scene = load_scene(_small(tmp_path, '<integrator type="path"/>'))
    ref = render_reference(scene, "path", spp=2, batches=2)
    assert ref.meta["max_depth"] == -1
    # the camera looks straight at the one-sided panel, which emits L_e towards it (nothing else is lit)
    np.testing.assert_allclose(ref.mean[3, 4], EMITTER_RADIANCE, rtol=1e-6)


@pytest.mark.parametrize("integrator", ["path", "direct"])
def test_hide_emitters_is_honoured(tmp_path, integrator):
    scene = load_scene(_small(tmp_path, f'<integrator type="{integrator}"><boolean name="hide_emitters" '
                                        f'value="true"/></integrator>'))
    ref = render_reference(scene, integrator, spp=2, batches=2)
    # hidden: the camera sees no emission, and the panel's black default BSDF reflects nothing
    assert ref.meta["hide_emitters"] is True and np.all(ref.mean == 0)


def test_load_time_parameters_reach_mitsuba_and_the_key(tmp_path):
    path = _small(tmp_path)
    a = render_reference(load_scene(path), "direct", spp=2, batches=2)
    b = render_reference(load_scene(path, parameters={"L": 5}), "direct", spp=2, batches=2)
    np.testing.assert_allclose(a.mean[3, 4], EMITTER_RADIANCE, rtol=1e-6)  # the <default>
    np.testing.assert_allclose(b.mean[3, 4], 5.0, rtol=1e-6)  # the parameter given at load time
    assert a.meta["key"] != b.meta["key"] and b.meta["parameters"] == [["L", "5"]]


def test_fallback_warning_shows_the_probe_stderr(monkeypatch):
    # a probe that dies the way drjit does on an unsuitable libLLVM: its signal and stderr reach the warning
    def fake_run(*args, **kwargs):
        return subprocess.CompletedProcess(args, -6, stdout="", stderr="noise\nLLVM ERROR: unsupported target\n")

    pm.probe_variant.cache_clear()
    monkeypatch.setattr(pm.subprocess, "run", fake_run)
    try:
        with pytest.warns(RuntimeWarning, match=r"falling back .*signal 6.*LLVM ERROR: unsupported target"):
            assert pm.choose_variant() == "scalar_rgb"
    finally:
        pm.probe_variant.cache_clear()  # the real probe runs again for the next test


SKY_SCENE = """<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world"><lookat origin="0, 0, 6" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="12"/></film>
    </sensor>
    <shape type="sphere"><float name="radius" value="0.5"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.6"/></bsdf></shape>
    <emitter type="constant"><rgb name="radiance" value="0.7, 0.5, 0.3"/></emitter>
</scene>
"""
SKY_RADIANCE = (0.7, 0.5, 0.3)  # the constant emitter's radiance in SKY_SCENE


@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_rgb"])
def test_direct_reference_shows_the_environment_where_rays_miss(tmp_path, variant):
    # camera rays that miss see the environment's radiance, exactly (a constant emitter: no sampling involved).
    # scalar variants once crashed here: `~valid` of a Python bool is an int, which Emitter.eval rejects
    path = tmp_path / "sky.xml"
    path.write_text(SKY_SCENE)
    ref = render_reference(load_scene(str(path)), "direct", spp=4, batches=2, variant=variant)
    corner = ref.mean[0, 0]  # the sphere (radius 0.5 at 6 units, fov 30) covers the centre only
    np.testing.assert_allclose(corner, SKY_RADIANCE, rtol=1e-6)


BUMPED_SCENE = """<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="30"/>
        <transform name="to_world"><lookat origin="0, 0, 6" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="24"/><integer name="height" value="18"/></film>
    </sensor>
    <texture type="bitmap" id="bumps"><string name="filename" value="bumps.exr"/><boolean name="raw" value="true"/>
    </texture>
    <shape type="sphere" id="bumped"><point name="center" x="-0.8" y="0" z="0"/><float name="radius" value="0.7"/>
        <bsdf type="bumpmap"><ref id="bumps"/><float name="scale" value="2"/><bsdf type="diffuse"/></bsdf></shape>
    <shape type="sphere" id="plain"><point name="center" x="0.8" y="0" z="0"/><float name="radius" value="0.7"/>
        <bsdf type="diffuse"/></shape>
    <emitter type="point"><point name="position" x="0" y="0" z="5"/></emitter>
</scene>
"""


def test_bump_mapped_normals_are_counted_not_compared(tmp_path):
    # Mitsuba's shading normals on a bump-mapped material are perturbed by design (the material is not fitted);
    # they failed the whole scene's correspondence. They are not compared but counted: the pixels whose caster
    # material is the bump-mapped one (counted here from the caster's own G-buffer), the plain sphere's normals are
    # still compared at the usual tolerance.
    from phongval.caster import RayCaster

    path = tmp_path / "bumped.xml"
    path.write_text(BUMPED_SCENE)
    height = np.random.default_rng(1).random((16, 16, 1))  # a rough height field
    write_image(str(tmp_path / "bumps.exr"), np.repeat(height, 3, axis=2))
    scene = load_scene(str(path))
    g = RayCaster(scene).primary(1)
    bumped = scene.material_index("bumped")
    mats = np.array([m.material for m in scene.meshes] + [q.material for q in scene.quadrics] + [-1])
    expected = int((mats[g.shape] == bumped).sum())
    c = check_correspondence(scene)
    assert expected > 20 and c.perturbed_normals == expected
    assert c.passed and c.max_normal_error <= 1e-5 and c.mask_mismatches == 0


ROOF_OBJ = """v -1 -1 0
v 0 -1 0.6
v 0 1 0.6
v -1 1 0
v 1 -1 0
v 1 1 0
f 1 2 3
f 1 3 4
f 2 5 6
f 2 6 3
"""
ROOF_XML = """<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="33"/><integer name="height" value="25"/>
            <rfilter type="box"/></film>
    </sensor>
    <bsdf type="diffuse" id="clay"><rgb name="reflectance" value="0.5"/></bsdf>
    <shape type="obj"><string name="filename" value="roof.obj"/><boolean name="face_normals" value="true"/>
        <ref id="clay"/></shape>
    <emitter type="point"><point name="position" x="2" y="1" z="4"/><rgb name="intensity" value="20"/></emitter>
</scene>
"""


def test_a_flat_shaded_meshs_ridge_through_pixel_centres_is_an_edge_tie(tmp_path):
    # A flat-shaded roof (two faces meeting at a ridge on x = 0, z = 0.6) seen from straight above through a
    # 33 x 25 film: the centre column's pixel centres (x = 0 exactly, odd width) lie on the ridge, where the normal
    # jumps and each renderer may take either face's normal (before the tie rule: 17 such pixels with
    # 1 - n.n' = 0.53, a failed correspondence). Where those pixels can be, independently of the code: column 16,
    # and rows 12 +- 10, since a centre-column ray meets z = 0.6 at y = 4.4 k (2 tan 20deg / 33) for row 12 - k,
    # inside the ridge's |y| <= 1 for |k| <= 10.
    (tmp_path / "roof.obj").write_text(ROOF_OBJ)
    (tmp_path / "roof.xml").write_text(ROOF_XML)
    c = check_correspondence(load_scene(str(tmp_path / "roof.xml")))
    assert c.passed and c.mask_mismatches == 0 and c.shape_mismatches == 0
    ys, xs = np.nonzero(c.mismatch)
    assert 1 <= c.edge_ties <= 21 and len(ys) == c.edge_ties
    assert set(xs.tolist()) == {16} and ys.min() >= 2 and ys.max() <= 22


def test_a_black_reference_pixel_allows_only_an_unsampled_part(sphere_reference):
    # a pixel all 256 of whose samples were black: the caster may show a part c < ln(values / alpha) / 256 of the
    # pixel lit at most as brightly as its neighbourhood (the binomial chance of missing it stays above alpha /
    # values), and no more
    import math

    scene, ref, img = sphere_reference
    quiet = np.all((ref.mean == 0) & (ref.variance == 0), axis=-1)
    from scipy import ndimage

    near = quiet & (ndimage.maximum_filter(img[..., 1], size=3) > 0.05 * img[..., 1].max())
    y, x = np.argwhere(near)[0]
    bright = ndimage.maximum_filter(img, size=(3, 3, 1), mode="nearest")[y, x]
    c = math.log(ref.mean.size / regress.ALPHA) / 256
    for share, ok in ((0.5, True), (2.0, False)):
        test = img.copy()
        test[y, x] = share * c * bright
        assert regress.z_test(ref.mean, ref.variance, test, 16, spp=256).ok == ok, share
        assert not regress.z_test(ref.mean, ref.variance, test, 16).ok  # without spp: ABS_TOL alone
