"""The seed's Phong as a Mitsuba BSDF (phongval.reference.phong_bsdf): eval against the closed forms, sample against
eval and pdf and the sampled lobe's moment, Mitsuba's chi-square sampling test, the directional albedo and a
white-furnace check of the normalised variant, the export of fitted materials, and Mitsuba with the plugin against
the caster under delta lights."""

import math
import os
import subprocess
import sys

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
from mitsuba.chi2 import BSDFAdapter, ChiSquareTest

from phongval.caster import render
from phongval.errors import InputError
from phongval.reference import ReferenceCache, render_reference
from phongval.reference import phong_albedo as pa
from phongval.reference import phong_bsdf as mp
from phongval.regress import PHONG_EXACT_SCENES, z_test
from phongval.scene import PhongParams, load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")

EVAL_RTOL = 1e-5  # float32 evaluation (scalar_rgb) of exp(n log1p(-h)) with n <= 40: n x the float32 error of h
EVAL_RTOL_SHARP = 1e-4  # n = 1e4 half a degree off the mirror: h = 3.8e-5 from float32 vectors, relative 1.4e-5
CHI2_SAMPLES = 1_000_000
CHI2_RES = 101  # rows of the lobe-centred domain (and res / 2 columns in phi)
CHI2_IRES = 8  # trapezoid points per cell side: 4 leaves an integration bias at the horizon, which cuts the cells
CHI2_ALPHA = 0.01  # Mitsuba's default significance, Sidak-corrected over the tests below
ALBEDO_Z = 4.0  # standard errors allowed between Mitsuba's sampled albedo and the closed form
ALBEDO_F32 = 2e-5  # float32 accumulation of a million sample weights in Mitsuba (relative)
QUAD_TOL = 5e-5  # brute-force midpoint quadrature of the albedo on a 600 x 1200 grid against the closed form
F32 = np.float32
F32_REL = 1e-6  # a parameter stored by Mitsuba as float32, read back


# ------------------------------------------------------------------------------------------------ registration
def test_register_is_idempotent_and_covers_phongval_variants():
    first = mp.register()
    assert set(mp.DEFAULT_VARIANTS) <= set(first)
    assert mp.register() == first and mp.register("scalar_rgb") == ("scalar_rgb",)
    assert set(mp.registered_variants()) >= set(mp.DEFAULT_VARIANTS)
    with pytest.raises(InputError, match="RGB variant"):
        mp.register("scalar_spectral")
    with pytest.raises(InputError, match="not a Mitsuba variant"):
        mp.register("no_such_variant")


def test_bad_plugin_parameters_are_named():
    mi.set_variant("scalar_rgb")
    with pytest.raises(RuntimeError, match="variant: expected one of classic, normalized, blinn"):
        mi.load_dict({"type": mp.PLUGIN_NAME, "variant": "ward"})
    with pytest.raises(RuntimeError, match="n: expected a finite number >= 0"):
        mi.load_dict({"type": mp.PLUGIN_NAME, "n": -1.0})


# -------------------------------------------------------------------------------------------------------- eval
def _dirs(theta_v, theta_l):
    """V at theta_v on the +x side, L at theta_l on the -x side, in the shading frame (degrees)."""
    tv, tl = math.radians(theta_v), math.radians(theta_l)
    return [math.sin(tv), 0.0, math.cos(tv)], [-math.sin(tl), 0.0, math.cos(tl)]


def _eval(params, wi, wo, variant="scalar_rgb"):
    mi.set_variant(variant)
    bsdf = mi.load_dict({"type": mp.PLUGIN_NAME, **params})
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(wi)
    ctx = mi.BSDFContext()
    wo = mi.Vector3f(wo)
    return np.array(bsdf.eval(ctx, si, wo), dtype=np.float64).reshape(3), float(np.ravel(bsdf.pdf(ctx, si, wo))[0])


K_D = [0.12, 0.08, 0.05]
K_S = [0.6, 0.5, 0.4]


@pytest.mark.parametrize("theta_l", [0.0, 25.0, 60.0])  # the seed lecture's angles
@pytest.mark.parametrize("offset", [0.0, 10.0])  # viewer at the mirror direction, and 10 degrees off it
def test_eval_matches_the_seed_formula(theta_l, offset):
    # V and L in one plane on either side of N: V.R = cos(theta_v - theta_l) (R = mirror of L), and the half vector
    # lies at (theta_v - theta_l) / 2 from N, so N.H = cos((theta_v - theta_l) / 2)
    n = 40.0
    wi, wo = _dirs(theta_l + offset, theta_l)
    cos_l = math.cos(math.radians(theta_l))
    alpha = math.radians(offset)
    kd, ks = np.array(K_D), np.array(K_S)
    expected = {
        "classic": kd * cos_l + ks * math.cos(alpha) ** n,
        "normalized": kd / math.pi * cos_l + ks * (n + 2) / (2 * math.pi) * math.cos(alpha) ** n * cos_l,
        "blinn": kd * cos_l + ks * math.cos(alpha / 2) ** n,
    }
    for variant, want in expected.items():
        got, _ = _eval({"k_d": {"type": "rgb", "value": K_D}, "k_s": {"type": "rgb", "value": K_S}, "n": n,
                        "variant": variant}, wi, wo)
        np.testing.assert_allclose(got, want, rtol=EVAL_RTOL, err_msg=variant)


def test_eval_is_stable_for_a_sharp_lobe_in_both_variants():
    # n = 1e4, viewer half a degree off the mirror: (V.R)^n = cos(0.5 deg)^1e4 = exp(1e4 log cos(0.5 deg)) = 0.683
    n = 1e4
    wi, wo = _dirs(30.5, 30.0)
    want = 1.0 * math.cos(math.radians(0.5)) ** n
    for variant in mp.DEFAULT_VARIANTS:
        got, _ = _eval({"k_d": 0.0, "k_s": 1.0, "n": n}, wi, wo, variant)
        np.testing.assert_allclose(got, want, rtol=EVAL_RTOL_SHARP, err_msg=variant)


def test_eval_is_one_sided_and_clamped():
    p = {"k_d": 0.2, "k_s": 0.5, "n": 1.0}
    wi, wo = _dirs(30.0, 30.0)
    below = [wo[0], wo[1], -wo[2]]
    assert np.all(_eval(p, wi, below)[0] == 0) and _eval(p, wi, below)[1] == 0  # light below the surface
    assert np.all(_eval(p, [wi[0], wi[1], -wi[2]], wo)[0] == 0)  # viewer behind the surface
    # V.R < 0 (viewer 120 degrees from the mirror direction): the lobe is 0, the diffuse term stays
    wi2, wo2 = _dirs(-60.0, 60.0)
    got, _ = _eval(p, wi2, wo2)
    np.testing.assert_allclose(got, 0.2 * math.cos(math.radians(60)), rtol=EVAL_RTOL)
    # n = 0: (V.R)^0 = 1 wherever V.R > 0 (the caster's convention)
    got, _ = _eval({"k_d": 0.0, "k_s": 0.5, "n": 0.0}, wi, _dirs(0, 50)[1])
    np.testing.assert_allclose(got, 0.5, rtol=EVAL_RTOL)


def test_textured_k_d_is_evaluated_at_the_hit():
    # a 2x1 raw bitmap: u < 0.5 reads the left texel; nearest filtering, so the value is the texel's exactly
    mi.set_variant("scalar_rgb")
    tex = {"type": "bitmap", "raw": True, "filter_type": "nearest",
           "data": mi.TensorXf(np.array([[[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]], dtype=np.float32))}
    bsdf = mi.load_dict({"type": mp.PLUGIN_NAME, "k_d": tex, "k_s": 0.0})
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(0, 0, 1)
    for u, want in ((0.25, [0.1, 0.2, 0.3]), (0.75, [0.4, 0.5, 0.6])):
        si.uv = mi.Point2f(u, 0.5)
        got = np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(0, 0, 1)), dtype=np.float64)
        np.testing.assert_allclose(got, want, rtol=EVAL_RTOL)
    # read back (as phongval.scene does) as the mean texel: ((0.1 + 0.4) / 2, (0.2 + 0.5) / 2, (0.3 + 0.6) / 2)
    variant, k_d, k_s, n = mp.phong_params_of(bsdf)
    np.testing.assert_allclose(k_d, [0.25, 0.35, 0.45], rtol=F32_REL)
    assert variant == "classic" and np.all(k_s == 0) and n == 1.0
    assert mp.phong_params_of(mi.load_dict({"type": "diffuse"})) is None


# ----------------------------------------------------------------------------------------------- chi-square
class LobeDomain:
    """Directions about the lobe's axis A: parameters (phi, y) in [-pi, pi] x [-1, 1], s = (y + 1) / 2 and
    sin(alpha / 2) = s^p with alpha the angle from A, so the rows crowd near the axis (p = log2(n + 1) / 2 puts
    the lobe's width 1/sqrt(n) half-way up) and still cover the whole sphere. dw = 2 p s^(2p - 1) dy dphi."""

    def __init__(self, axis, p):
        self.frame = mi.Frame3f(mi.Vector3f(axis))
        self.p = p

    def bounds(self):
        return mi.ScalarBoundingBox2f([-dr.pi, -1], [dr.pi, 1])

    def aspect(self):
        return 2

    def map_forward(self, q):
        s = 0.5 * (q.y + 1)
        half = dr.power(s, self.p)
        h = 2 * half * half  # 1 - cos(alpha)
        sin_a = dr.safe_sqrt(h * (2 - h))
        sp, cp = dr.sincos(q.x)
        return self.frame.to_world(mi.Vector3f(sin_a * cp, sin_a * sp, 1 - h))

    def map_backward(self, w):
        loc = self.frame.to_local(w)
        half = dr.clip(0.5 * dr.norm(loc - mi.Vector3f(0, 0, 1)), 0, 1)
        return mi.Vector2f(dr.atan2(loc.y, loc.x), 2 * dr.power(half, 1 / self.p) - 1)

    def jacobian(self, w):
        s = 0.5 * (self.map_backward(w).y + 1)
        return 2 * self.p * dr.power(s, 2 * self.p - 1)


def _balanced_k_s(variant, n, k_d):
    """k_s that gives the lobe half the samples (lobe_weights equal), so both halves of the mixture are tested."""
    return {"classic": k_d * (n + 1) / 2, "normalized": k_d, "blinn": k_d * (n + 2) / 8}[variant]


CHI2_CASES = [(v, n, t) for v in mp.PHONG_VARIANTS for n in (1.0, 10.0, 100.0, 1e4) for t in (0.0, 70.0)]


def _chi2(variant, n, theta, pdf_n=None, pdf_scale=1.0):
    mi.set_variant("llvm_ad_rgb")
    t = math.radians(theta)
    wi = [math.sin(t), 0.0, math.cos(t)]
    k_d = 0.3
    params = {"type": mp.PLUGIN_NAME, "k_d": k_d, "k_s": _balanced_k_s(variant, n, k_d), "n": n, "variant": variant}
    sample, _ = BSDFAdapter(mp.PLUGIN_NAME, params, wi=wi)
    _, pdf = BSDFAdapter(mp.PLUGIN_NAME, dict(params, n=pdf_n if pdf_n is not None else n), wi=wi)
    domain = LobeDomain([-wi[0], -wi[1], wi[2]], max(1.0, 0.5 * math.log2(n + 1)))
    test = ChiSquareTest(domain=domain, sample_func=sample, pdf_func=lambda w: pdf_scale * pdf(w) * domain.jacobian(w),
                         sample_dim=3, sample_count=CHI2_SAMPLES, res=CHI2_RES, ires=CHI2_IRES)
    return test.run(significance_level=CHI2_ALPHA, test_count=len(CHI2_CASES), quiet=True), test


@pytest.mark.parametrize("variant,n,theta", CHI2_CASES)
def test_sampling_passes_mitsubas_chi2_test(variant, n, theta):
    ok, test = _chi2(variant, n, theta)
    assert ok, test.messages


@pytest.mark.parametrize("variant,n", [("classic", 10.0), ("normalized", 1e4), ("blinn", 100.0)])
def test_chi2_rejects_a_wrong_pdf(variant, n):
    # the same sampler against a pdf 10% too large, and against the pdf of a lobe with a 25% larger exponent: the
    # test must reject both, or it could not see such errors in the plugin itself
    assert not _chi2(variant, n, 30.0, pdf_scale=1.1)[0]
    assert not _chi2(variant, n, 30.0, pdf_n=1.25 * n)[0]


WEIGHT_RTOL = 1e-6  # sample's weight against eval / pdf at the same direction: both float32 from one expression
MOMENT_Z = 5.0  # standard errors allowed between the sampled lobe's mean 1 - cos(alpha) and its closed form
MOMENT_SAMPLES = 1_000_000


def _sampled(variant, n, theta, count, seed, sample1=None):
    """(weight (N, 3), eval (N, 3), pdf (N,), bs.pdf (N,), wo (N, 3), wi) of `count` draws of the plugin's sample
    in llvm_ad_rgb (k_d 0.3, k_s balanced so each lobe gets half the draws; sample1 fixed: one lobe only)."""
    mi.set_variant("llvm_ad_rgb")
    k_d = 0.3
    bsdf = mi.load_dict({"type": mp.PLUGIN_NAME, "k_d": k_d, "k_s": _balanced_k_s(variant, n, k_d), "n": n,
                         "variant": variant})
    t = math.radians(theta)
    wi = np.array([math.sin(t), 0.0, math.cos(t)])
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(wi)
    ctx = mi.BSDFContext()
    rng = np.random.default_rng(seed)
    s1 = mi.Float(rng.random(count) if sample1 is None else np.full(count, sample1))
    s2 = mi.Point2f(rng.random(count), rng.random(count))
    bs, weight = bsdf.sample(ctx, si, s1, s2)
    ev, pdf = bsdf.eval(ctx, si, bs.wo), bsdf.pdf(ctx, si, bs.wo)
    as_np = lambda v, k: np.array(v, dtype=np.float64).reshape(k, -1).T  # noqa: E731 (drjit arrays: (k, N))
    return (as_np(weight, 3), as_np(ev, 3), as_np(pdf, 1)[:, 0], as_np(bs.pdf, 1)[:, 0], as_np(bs.wo, 3), wi)


@pytest.mark.parametrize("variant", mp.PHONG_VARIANTS)
@pytest.mark.parametrize("n", [1.0, 10.0, 100.0, 1e4])
@pytest.mark.parametrize("theta", [0.0, 70.0])
def test_sample_weight_is_eval_over_pdf(variant, n, theta):
    """Mitsuba's contract for BSDF.sample: the weight is eval / pdf at the direction it returns (eval holding the
    cosine), bs.pdf is pdf there, and a direction it cannot return (below the surface, pdf 0) has weight 0. Checked
    against the plugin's own eval and pdf called on the returned directions, 4096 draws of both lobes."""
    w, ev, pdf, bs_pdf, _, _ = _sampled(variant, n, theta, 4096, seed=7)
    ok = bs_pdf > 0
    assert ok.mean() > 0.5  # most draws are usable (at 70 degrees some of the lobe falls below the surface)
    np.testing.assert_allclose(bs_pdf[ok], pdf[ok], rtol=WEIGHT_RTOL)
    np.testing.assert_allclose(w[ok], ev[ok] / pdf[ok, None], rtol=WEIGHT_RTOL)
    assert np.all(w[~ok] == 0)


@pytest.mark.slow
@pytest.mark.parametrize("variant", mp.PHONG_VARIANTS)
@pytest.mark.parametrize("n", [1.0, 10.0, 100.0, 1e4])
def test_sampled_lobe_has_the_exponent_of_its_pdf(variant, n):
    """The lobe's draws (sample1 = 0), wi along the normal: the angle alpha of the lobe's axis (the mirror
    direction's, or the half vector's from the normal for Blinn-Phong) has density (n + 1) / (2 pi) cos^n(alpha)
    on the hemisphere about that axis, which the plugin's pdf states, so E[1 - cos alpha] = 1 / (n + 2) exactly.
    The sample mean over MOMENT_SAMPLES draws must lie within MOMENT_Z standard errors of it. A sampler drawing
    cos^(n+1) against the pdf of cos^n (issue 23) reads 1 / (n + 3): 1/(n+2) relative off, about 10 standard errors
    at n = 100 (mutant killed, measured), a hundredth of one at n = 1e4, where no test at this sample count can see
    it (it would need ~1e10 draws; Mitsuba's chi-square test compares the same density over cells, with less
    power). The moment test still checks the exponent's scale at 1e4."""
    _, _, _, bs_pdf, wo, wi = _sampled(variant, n, 0.0, MOMENT_SAMPLES, seed=11, sample1=0.0)
    # every draw counts, the ones sample refuses too: a Blinn-Phong half vector beyond 45 degrees reflects wi below
    # the surface (half the draws at n = 1), but its returned direction still holds that half vector
    assert variant == "blinn" or (bs_pdf > 0).mean() > 0.999
    if variant == "blinn":
        h = wo + wi
        c = h[:, 2] / np.linalg.norm(h, axis=1)
    else:
        c = wo @ np.array([-wi[0], -wi[1], wi[2]])
    x = 1.0 - c
    z = (x.mean() - 1.0 / (n + 2.0)) / (x.std() / math.sqrt(len(x)))
    assert abs(z) <= MOMENT_Z, (variant, n, x.mean(), 1.0 / (n + 2.0), z)


# -------------------------------------------------------------------------------------- albedo, white furnace
def _quadrature_albedo(k_d, k_s, n, theta_i, rows=600, cols=1200):
    """Brute-force midpoint rule over the upper hemisphere (theta_o, phi_o) of the normalised BRDF times cos:
    an independent check of normalized_albedo's closed form."""
    t = math.radians(theta_i)
    th = (np.arange(rows) + 0.5) * (math.pi / 2) / rows
    ph = (np.arange(cols) + 0.5) * (2 * math.pi) / cols
    T, P = np.meshgrid(th, ph, indexing="ij")
    wo = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)])
    r = np.array([-math.sin(t), 0.0, math.cos(t)])  # mirror of wi = (sin t, 0, cos t)
    cos_a = np.clip(np.einsum("i,ijk->jk", r, wo), 0, None)
    f = k_d / math.pi + k_s * (n + 2) / (2 * math.pi) * cos_a ** n
    return float(np.sum(f * np.cos(T) * np.sin(T)) * (math.pi / 2 / rows) * (2 * math.pi / cols))


@pytest.mark.parametrize("n", [1.0, 10.0, 100.0])
def test_normalized_albedo_closed_form_against_quadrature(n):
    for theta in (0.0, 25.0, 60.0, 85.0):
        closed = pa.normalized_albedo(0.3, 0.7, n, theta)[0]
        assert closed == pytest.approx(_quadrature_albedo(0.3, 0.7, n, theta), abs=QUAD_TOL), theta
    assert pa.normalized_albedo(0.3, 0.7, n, 0.0)[0] == pytest.approx(1.0, abs=1e-12)  # k_d + k_s at theta = 0


@pytest.mark.parametrize("n", [1.0, 10.0, 1e3])
def test_white_furnace_of_the_normalized_variant(n):
    # k_d + k_s = 1: under uniform unit radiance the surface returns its directional albedo, which must stay <= 1 and
    # equal the closed form (normalized_albedo) at every angle, measured with the plugin's own sampling in Mitsuba
    for theta in (0.0, 25.0, 60.0, 85.0):
        r = pa.sampled_albedo(0.4, 0.6, n, "normalized", theta)
        want = pa.normalized_albedo(0.4, 0.6, n, theta)
        assert np.all(np.abs(r.albedo - want) <= ALBEDO_Z * r.stderr + ALBEDO_F32 * want), (theta, r, want)
        assert not r.exceeds_one and np.all(r.albedo <= 1 + ALBEDO_Z * r.stderr)


def test_classic_albedo_is_flagged_above_one():
    # classic with K_D = 1/pi reflects all the light diffusely (albedo 1, the diffuse BSDF's rho = 1); any lobe
    # on top adds K_S int cos^n > 0, so the albedo exceeds 1: at normal incidence 1 + K_S 2 pi / (n + 1) exactly
    r = pa.sampled_albedo(1 / math.pi, 0.5, 1.0, "classic", 0.0)
    assert r.exceeds_one
    np.testing.assert_allclose(r.albedo, 1 + 0.5 * math.pi, atol=ALBEDO_Z * r.stderr[0] + 1e-5)
    dim = pa.sampled_albedo(0.1 / math.pi, 0.1, 10.0, "classic", 60.0)
    assert not dim.exceeds_one and np.all(dim.albedo < 1)


FURNACE_BATCHES, FURNACE_SPP = 32, 64
GLOBAL_Z = 4.0  # |sum of residuals| / sqrt(sum of variances) over the pixels: a standard normal when unbiased


def test_path_traced_white_furnace_matches_the_closed_form():
    # a sphere with the normalised plugin (k_d + k_s = 1) inside a constant environment of radiance 1, path traced
    # by Mitsuba (BSDF sampling and environment sampling, combined by MIS): each pixel shows the directional albedo
    # at its viewing angle. Expected value: the box average over the pixel (8 x 8 rays intersected with the unit
    # sphere in NumPy) of normalized_albedo(theta_v); pixels the silhouette crosses are left out
    mi.set_variant("llvm_ad_rgb")
    W = H = 48
    dist, fov, k_d, k_s, n = 4.0, 32.0, 0.4, 0.6, 10.0
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 3},
        "sensor": {"type": "perspective", "fov": fov, "fov_axis": "x",
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, dist], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"},
                            "pixel_format": "rgb"},
                   "sampler": {"type": "independent", "sample_count": FURNACE_SPP}},
        "ball": {"type": "sphere", "bsdf": {"type": mp.PLUGIN_NAME, "k_d": k_d, "k_s": k_s, "n": n,
                                            "variant": "normalized"}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}})
    imgs = np.stack([np.array(mi.render(scene, spp=FURNACE_SPP, seed=b), dtype=np.float64)[..., :3]
                     for b in range(FURNACE_BATCHES)])
    mean, var = imgs.mean(0), imgs.var(0, ddof=1) / FURNACE_BATCHES
    k = 8
    tx = math.tan(math.radians(fov) / 2)
    sub = (np.arange(k) + 0.5) / k
    U, V = np.meshgrid(((np.arange(W)[:, None] + sub) / W).ravel(), ((np.arange(H)[:, None] + sub) / H).ravel())
    d = np.stack([(1 - 2 * U) * tx, (1 - 2 * V) * tx * H / W, -np.ones_like(U)])  # Mitsuba's camera rays
    d /= np.linalg.norm(d, axis=0)
    b = dist * d[2]
    disc = b * b - (dist * dist - 1)
    t = -b - np.sqrt(np.maximum(disc, 0))
    p = np.array([0.0, 0.0, dist])[:, None, None] + t * d
    theta = np.degrees(np.arccos(np.clip(np.einsum("ijk,ijk->jk", p, -d), -1, 1)))
    grid = np.linspace(0, 89.95, 1800)
    albedo = np.interp(theta, grid, [pa.normalized_albedo(k_d, k_s, n, g)[0] for g in grid])
    inside = (disc > 0).reshape(H, k, W, k).all(axis=(1, 3))
    want = albedo.reshape(H, k, W, k).mean(axis=(1, 3))[inside]
    got, v = mean[inside], var[inside]
    assert np.all(want <= 1 + 1e-12) and inside.sum() > 1000
    zt = z_test(got[None], v[None], np.repeat(want[None, :, None], 3, axis=-1), FURNACE_BATCHES)
    assert zt.pass_fraction == 1.0, (float(np.abs(zt.t).max()), zt.threshold)
    global_z = float(np.sum(got - want[:, None]) / np.sqrt(np.sum(v)))
    assert abs(global_z) < GLOBAL_Z, global_z


def test_parameters_update_through_traverse():
    # mi.traverse exposes k_d, k_s and n, and an update re-derives the sampling weights: eval at normal incidence
    # and wo = wi is K_D + K_S (V.R = 1)
    mi.set_variant("llvm_ad_rgb")
    bsdf = mi.load_dict({"type": mp.PLUGIN_NAME, "k_d": 0.2, "k_s": 0.5, "n": 10.0})
    params = mi.traverse(bsdf)
    params["n"] = 30.0
    params["k_s.value"] = 1.0
    params.update()
    assert bsdf.n_value == 30.0
    w_d, w_s = mp.lobe_weights(0.2, 1.0, 30.0, "classic")
    assert bsdf.spec_weight == pytest.approx(w_s / (w_d + w_s), rel=F32_REL)  # k_d is stored as float32
    si = dr.zeros(mi.SurfaceInteraction3f)
    si.wi = mi.Vector3f(0, 0, 1)
    got = np.array(bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(0, 0, 1)), dtype=np.float64).ravel()
    np.testing.assert_allclose(got, 1.2, rtol=EVAL_RTOL)


# ---------------------------------------------------------------------------------------------------- export
def test_export_swaps_only_the_listed_materials_and_reads_back_exactly(tmp_path):
    params = PhongParams(k_a=0.3, k_d=[0.15, 0.1, 0.05], k_s=[0.4, 0.3, 0.2], shininess=20.0)
    out = mp.export_fitted_xml(os.path.join(SCENES, "diffuse_sphere_point.xml"), {"clay": params},
                               str(tmp_path / "fitted.xml"))
    scene = load_scene(out)
    mats = {m.name: m for m in scene.materials}
    assert mats["floor_white"].bsdf == "diffuse"  # not listed: keeps its physical BSDF
    clay = mats["clay"]
    assert clay.bsdf == mp.PLUGIN_NAME and clay.fittable
    # Mitsuba stores float32: the read-back values are the float32 roundings of the fitted ones, exactly
    np.testing.assert_array_equal(clay.phong.k_d, params.k_d.astype(F32).astype(np.float64))
    np.testing.assert_array_equal(clay.phong.k_s, params.k_s.astype(F32).astype(np.float64))
    assert clay.phong.shininess == params.shininess and np.all(clay.phong.k_a == 0)  # no K_A in the plugin


def test_export_keeps_twosided_wrappers_emitters_and_relative_paths(tmp_path):
    out_dir = tmp_path / "deeper" / "folder"
    walls = PhongParams(k_d=0.2, k_s=0.1, shininess=3.0)
    light = PhongParams(k_d=0.05)
    out = mp.export_fitted_xml(os.path.join(SCENES, "area_light_room.xml"), {"walls": walls, "ceiling_light": light},
                               str(out_dir / "fitted.xml"))
    scene = load_scene(out)
    mats = {m.name: m for m in scene.materials}
    assert mats["walls"].twosided and mats["walls"].bsdf == mp.PLUGIN_NAME
    assert mats["walls"].phong.shininess == 3.0
    assert mats["plastic"].bsdf == "roughplastic"
    assert mats["ceiling_light"].bsdf == mp.PLUGIN_NAME and np.all(mats["ceiling_light"].phong.k_e > 0)
    # a mesh named by a relative path in the source still loads from the exported file's folder
    mesh_out = mp.export_fitted_xml(os.path.join(SCENES, "diffuse_mesh_two_lights.xml"), {"clay": walls},
                                    str(out_dir / "mesh.xml"))
    assert any(m.name == "ball" for m in load_scene(mesh_out).meshes)
    assert "meshes/icosphere3.ply" in open(mesh_out).read()  # rewritten relative to out_dir, not made absolute


_INCLUDED_SCENE = """<scene version="3.0.0">
    <path value="lib"/>
    <default name="spp" value="4"/>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="12"/></film>
    </sensor>
    <include filename="materials.xml"/>
    <shape type="obj">
        <string name="filename" value="meshes/tri_$which.obj"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.4, 0.3"/></bsdf>
    </shape>
    <shape type="sphere"><point name="center" x="1" y="0" z="0"/><ref id="shared"/></shape>
    <emitter type="point"><point name="position" x="0" y="0" z="4"/><rgb name="intensity" value="10"/></emitter>
</scene>
"""
_INCLUDED_MATERIALS = """<scene version="3.0.0">
    <bsdf type="diffuse" id="shared"><rgb name="reflectance" value="0.2"/></bsdf>
</scene>
"""


def test_export_reaches_included_materials_path_files_and_unnamed_shape_bsdfs(tmp_path):
    # the scene form Mitsuba's own documentation scenes use: a material defined in an <include>d file found through
    # <path>, a mesh file found through <path> with a $name in its file name given at load time, and an unnamed
    # BSDF nested in a shape that has no id (phongval names it after the mesh file, tri_b). Every listed material
    # must come back as the plugin with exactly the given values (float32), from a folder elsewhere.
    lib = tmp_path / "src" / "lib"
    (lib / "meshes").mkdir(parents=True)
    (lib / "meshes" / "tri_b.obj").write_text("v -1 -1 0\nv 1 -1 0\nv 0 1 0\nf 1 2 3\n")
    (lib / "materials.xml").write_text(_INCLUDED_MATERIALS)
    src = tmp_path / "src" / "scene.xml"
    src.write_text(_INCLUDED_SCENE)
    scene = load_scene(str(src), parameters={"which": "b"})
    assert scene.shape_materials() == ["tri_b", "shared"]
    fitted = {"tri_b": PhongParams(k_d=[0.11, 0.12, 0.13], k_s=0.3, shininess=7.0),
              "shared": PhongParams(k_d=0.05, k_s=0.2, shininess=12.0)}
    out = mp.export_fitted_xml(str(src), fitted, str(tmp_path / "elsewhere" / "fitted.xml"),
                               shape_materials=scene.shape_materials(), parameters=scene.parameters)
    back = {m.name: m for m in load_scene(out).materials}  # no parameters: fitted.xml's <default>s carry them
    assert sorted(back) == ["shared", "tri_b"]
    for name, p in fitted.items():
        assert back[name].bsdf == mp.PLUGIN_NAME, name
        np.testing.assert_array_equal(back[name].phong.k_d, p.k_d.astype(F32).astype(np.float64))
        assert back[name].phong.shininess == p.shininess


def test_export_names_a_missing_material(tmp_path):
    src = os.path.join(SCENES, "diffuse_sphere_point.xml")
    with pytest.raises(InputError, match=r"diffuse_sphere_point.xml: material 'nope'"):
        mp.export_fitted_xml(src, {"nope": PhongParams()}, str(tmp_path / "x.xml"))
    assert not (tmp_path / "x.xml").exists()


def test_exported_scene_renders_in_mitsuba_after_import_phongval(tmp_path):
    # a fresh interpreter: nothing but `import phongval` registers the plugin
    out = mp.export_fitted_xml(os.path.join(SCENES, "diffuse_sphere_point.xml"),
                               {"clay": PhongParams(k_d=0.1, k_s=0.5, shininess=30.0)}, str(tmp_path / "f.xml"))
    code = ("import phongval, mitsuba as mi, numpy as np\n"
            "for v in ('scalar_rgb', 'llvm_ad_rgb'):\n"
            "    mi.set_variant(v)\n"
            f"    s = mi.load_file({out!r})\n"
            "    img = np.array(mi.render(s, spp=1 if v.startswith('scalar') else 4))\n"
            "    print(v, np.isfinite(img).all(), float(img.max()) > 0)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": ROOT})
    assert res.returncode == 0, res.stderr
    assert res.stdout.split("\n")[:2] == ["scalar_rgb True True", "llvm_ad_rgb True True"]


# ------------------------------------------------------------------------------------------ against the caster
CASTER_SUPERSAMPLE = 8  # the regress check's k: the quadrature of the pixel box is well below the noise
REF_SPP, REF_BATCHES = 256, 16


def _plugin_scene(d, name):
    """Bundled Phong-exact scene `name` with both its materials swapped for the classic plugin with visible
    highlights (the clay sphere and the floor), at 64x48, and its direct reference."""
    params = {"clay": PhongParams(k_d=[0.15, 0.1, 0.05], k_s=[0.5, 0.4, 0.3], shininess=25.0),
              "floor_white": PhongParams(k_d=0.12, k_s=0.2, shininess=4.0)}
    out = mp.export_fitted_xml(os.path.join(SCENES, name), params, str(d / "fitted.xml"))
    scene = load_scene(out, resolution=(64, 48))
    ref = render_reference(scene, integrator="direct", spp=REF_SPP, batches=REF_BATCHES, seed=3,
                           cache=ReferenceCache(str(d / "cache")))
    return scene, ref


@pytest.fixture(scope="module")
def plugin_scene(tmp_path_factory):
    return _plugin_scene(tmp_path_factory.mktemp("plugin"), "diffuse_mesh_two_lights.xml")


@pytest.mark.slow  # the caster's numba kernels compile on a cold cache (about 20 s)
@pytest.mark.parametrize("name", PHONG_EXACT_SCENES)
def test_plugin_in_mitsuba_equals_the_caster_at_every_pixel(tmp_path, name):
    # point, spot (Mitsuba's falloff), directional and two lights at once, on a sphere and a smooth-shaded mesh:
    # the caster shades with the materials as loaded (the plugin's values read back), and every pixel stays within
    # the two-sided Bonferroni threshold of Student's t with B - 1 degrees of freedom (phongval.regress.z_test)
    scene, ref = _plugin_scene(tmp_path, name)
    img = render(scene, supersample=CASTER_SUPERSAMPLE)
    zt = z_test(ref.mean, ref.variance, img, REF_BATCHES, spp=REF_SPP)
    assert zt.pass_fraction == 1.0, (float(np.abs(zt.t).max()), zt.threshold)
    assert all(m.bsdf == mp.PLUGIN_NAME and m.phong.k_s[0] > 0 for m in scene.materials)


@pytest.mark.slow  # as above
def test_caster_comparison_sees_a_wrong_lobe(plugin_scene):
    # the same comparison with the caster's K_S 5% too large: the highlight pixels must fail it
    scene, ref = plugin_scene
    m = scene.materials[scene.material_index("clay")].phong
    wrong = PhongParams(k_d=m.k_d, k_s=1.05 * m.k_s, shininess=m.shininess)
    img = render(scene, params={"clay": wrong}, supersample=CASTER_SUPERSAMPLE)
    zt = z_test(ref.mean, ref.variance, img, REF_BATCHES)
    assert zt.pass_fraction < 1.0
