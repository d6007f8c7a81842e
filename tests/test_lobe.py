"""The BSDF-space view (phongval/bsdf/) against analytic truths: Lambertian units, lobe formulas written out by
hand, closed-form albedos, the circle of a diffuse slice, exact recovery of a closed-form Phong, and Walter's
Beckmann / Blinn-Phong relation where it should hold. Mitsuba's BSDFs are evaluated by Mitsuba itself."""

from __future__ import annotations

import importlib
import math
import os

import numpy as np
import pytest

from phongval import bsdf as L
from phongval.errors import InputError
from phongval.plots import albedo as plots_albedo
from phongval.plots import halfdiff as plots_halfdiff
from phongval.plots import lobes as plots_lobes

HERE = os.path.dirname(os.path.abspath(__file__))
ROOM = os.path.join(os.path.dirname(HERE), "reference_scenes", "plastic_and_clay_room.xml")

CLAY_RHO = np.array([0.7, 0.5, 0.3])  # the clay's <rgb name="reflectance"> in plastic_and_clay_room.xml
F32_REL = 2e-6  # Mitsuba's llvm_ad_rgb evaluates in float32: a few units of 2^-24 relative
FORMULA_REL = 1e-12  # the lobe formulas against the same formula written out here in float64
QUAD_REL = 5e-6  # composite Gauss-Legendre albedo against closed forms (order 5 measured <= 1.6e-6 up to n = 1e6)
RECOVER_N_REL = 1e-5  # a closed-form lobe refitted: n (nlopt's xtol 1e-6 in log10 n is 2.3e-6 relative)
RECOVER_K_REL = 1e-5  # ... and its K's
LAMBERT_KS_ABS = 1e-6  # the brief's bound on K_S for a Lambertian
CIRCLE_ABS = 1e-6  # the fitted circle of a diffuse slice: centre and radius, in lobe units (~0.2)
MC_SIGMAS = 5.0  # Monte Carlo agreement: within 5 standard errors (a false alarm about once in 1.7 million)
WALTER_REL = 0.10  # Walter et al. 2007: fitted Blinn-Phong n within 10% of 2/alpha^2 - 2 (measured 1-5%)


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def at(theta_deg, phi_deg=0.0) -> np.ndarray:
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([[math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)]])


@pytest.fixture(scope="module")
def clay():
    return L.physical_bsdf(ROOM, "clay")


# ------------------------------------------------------------------------------------------------------ units
def test_mitsuba_diffuse_is_rho_over_pi_times_cos_light(clay):
    rng = np.random.default_rng(7)
    v, l = rng.normal(size=(2, 64, 3))
    v[:, 2], l[:, 2] = np.abs(v[:, 2]) + 0.05, np.abs(l[:, 2]) + 0.05
    v, l = unit(v), unit(l)
    got = clay(v, l)
    # a Lambertian's f = rho/pi, and eval returns f cos(theta_light) (phongval's K_D (N.L) with K_D = rho/pi)
    want = CLAY_RHO[None, :] / math.pi * l[:, 2:3]
    np.testing.assert_allclose(got, want, rtol=F32_REL)
    assert clay.plugin == "SmoothDiffuse"
    # the scalar variant (one eval call per pair, the fallback without libLLVM) gives the same closed form
    scalar = L.physical_bsdf(ROOM, "clay", variant="scalar_rgb")
    np.testing.assert_allclose(scalar(v[:8], l[:8]), want[:8], rtol=F32_REL)


def test_phong_lobe_formulas_by_hand():
    ks, kd, kf, n = 0.8, 0.1, 0.3, 37.0
    ti = 30.0
    l = at(ti, 180.0)  # light from the -x side
    # at the mirror direction V.R = 1 and N.H = 1; 10 degrees further in the plane, V.R = cos 10 deg and
    # theta_h = 5 deg (angle(V, R) = 2 theta_h in the plane of incidence); V.H = cos(theta_i) at the mirror.
    mirror, off = at(ti, 0.0), at(ti + 10.0, 0.0)
    cos_l = math.cos(math.radians(ti))
    cases = {
        "phong": (kd * cos_l + ks, kd * cos_l + ks * math.cos(math.radians(10)) ** n),
        "normalized": (kd * cos_l + ks * (n + 2) / (2 * math.pi) * cos_l,
                       kd * cos_l + ks * (n + 2) / (2 * math.pi) * math.cos(math.radians(10)) ** n * cos_l),
        "blinn": (kd * cos_l + ks, kd * cos_l + ks * math.cos(math.radians(5)) ** n),
        "phong_schlick": (kd * cos_l + ks + kf * (1 - cos_l) ** 5,
                          kd * cos_l + (ks + kf * (1 - math.cos(math.radians(ti + 5))) ** 5)
                          * math.cos(math.radians(10)) ** n),
    }
    for model, (want_mirror, want_off) in cases.items():
        lobe = L.PhongLobe(model=model, k_d=kd, k_s=ks, k_f=kf if model == "phong_schlick" else 0.0, shininess=n)
        for v, want in ((mirror, want_mirror), (off, want_off)):
            np.testing.assert_allclose(lobe(v, l)[0], [want] * 3, rtol=FORMULA_REL, err_msg=model)
        # below either horizon nothing is reflected (the caster's convention)
        assert np.all(lobe(at(100.0), l) == 0) and np.all(lobe(mirror, at(95.0, 180.0)) == 0)


def test_lobes_finite_at_extremes():
    v = np.concatenate([at(89.9), at(0.0), at(45.0, 90.0)])
    l = np.concatenate([at(89.9, 180.0), at(0.0), at(89.99, 10.0)])
    for model in L.MODELS:
        for n in (0.0, 1e-3, 1e6, 1e9):
            out = L.PhongLobe(model=model, k_d=1, k_s=1, k_f=1, shininess=n)(v, l)
            assert np.all(np.isfinite(out)) and np.all(out >= 0), (model, n)


# -------------------------------------------------------------------------------------------------- albedo
def test_albedo_closed_forms(clay):
    # a Lambertian returns its albedo rho at every angle (int rho/pi cos dw = rho)
    c = L.directional_albedo(clay, theta_deg=[0.0, 45.0, 85.0])
    np.testing.assert_allclose(c.albedo, np.tile(CLAY_RHO, (3, 1)), rtol=F32_REL)
    for n in (1.0, 100.0, 1e4, 1e6):
        # seed's lobe at normal view: int (V.R)^n dw_L = 2 pi / (n + 1)
        a = L.directional_albedo(L.PhongLobe(k_s=1.0, shininess=n), theta_deg=[0.0]).albedo[0, 0]
        assert abs(a / (2 * math.pi / (n + 1)) - 1) < QUAD_REL, n
        # normalised Phong at normal view: (n+2)/(2 pi) int cos^n a cos a dw = 1 exactly (Lafortune & Willems)
        a = L.directional_albedo(L.PhongLobe(model="normalized", k_s=1.0, shininess=n), theta_deg=[0.0]).albedo
        assert abs(a[0, 0] - 1) < QUAD_REL, n
    # a lobe far narrower than the distance to the horizon keeps the whole 2 pi/(n+1) at 60 degrees
    a = L.directional_albedo(L.PhongLobe(k_s=1.0, shininess=1e4), theta_deg=[60.0]).albedo[0, 0]
    assert abs(a / (2 * math.pi / (1e4 + 1)) - 1) < QUAD_REL


def _mitsuba_albedo(bsdf: L.PhysicalBsdf, theta_deg: float, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(mean, standard error) of Mitsuba's own importance-sampled estimator of the albedo: E[f cos / pdf]."""
    import drjit as dr
    import mitsuba

    mv = importlib.import_module(f"mitsuba.{bsdf.variant}")
    rng = np.random.default_rng(seed)
    u = rng.random((3, count))
    si = dr.zeros(mv.SurfaceInteraction3f, count)
    v = at(theta_deg)[0]
    si.wi = mv.Vector3f(np.full(count, v[0]), np.zeros(count), np.full(count, v[2]))
    si.sh_frame = mv.Frame3f(mv.Vector3f(0, 0, 1))
    _, weight = bsdf.bsdf.sample(mitsuba.BSDFContext(), si, mv.Float(u[0]), mv.Point2f(u[1], u[2]))
    w = np.array(weight, dtype=np.float64).reshape(3, count)
    return w.mean(axis=1), w.std(axis=1) / math.sqrt(count)


def test_albedo_of_a_microfacet_bsdf_matches_mitsubas_sampling():
    # an independent estimator: Mitsuba's own sample() weights f cos / pdf average to the same integral
    gold = L.mitsuba_bsdf({"type": "roughconductor", "material": "Au", "distribution": "ggx", "alpha": 0.2})
    thetas = (0.0, 45.0, 80.0)
    quad = L.directional_albedo(gold, theta_deg=thetas).albedo
    for k, t in enumerate(thetas):
        mean, se = _mitsuba_albedo(gold, t, 1 << 20, seed=k)
        assert np.all(np.abs(quad[k] - mean) < MC_SIGMAS * se + F32_REL), (t, quad[k], mean, se)


def test_fit_quadrature_integrates_the_product_of_hemispheres():
    q = L.fit_quadrature()
    # int int dw dw = (2 pi)^2 and int int cos theta_V cos theta_L dw dw = pi^2; 4-node Gauss-Legendre on the
    # 20-degree theta_V panels integrates sin cos to ~1e-10
    assert abs(q.w.sum() / (2 * math.pi) ** 2 - 1) < 1e-12
    assert abs((q.w * q.v[:, 2] * q.l[:, 2]).sum() / math.pi ** 2 - 1) < 1e-9


# ------------------------------------------------------------------------------------------ intrinsic fits
def test_intrinsic_fit_of_a_lambertian(clay):
    table = L.tabulate(clay)
    for model, fit in L.intrinsic_fits(table).items():
        np.testing.assert_allclose(fit.lobe.k_d, CLAY_RHO / math.pi, rtol=F32_REL, err_msg=model)
        assert np.all(np.abs(fit.lobe.k_s) <= LAMBERT_KS_ABS), (model, fit.lobe.k_s)
        assert np.all(np.abs(fit.lobe.k_f) <= LAMBERT_KS_ABS), (model, fit.lobe.k_f)
        assert fit.relative_rms < 10 * F32_REL
        assert not fit.has_specular and fit.to_dict()["n"] is None  # no lobe: n is not determined


@pytest.mark.parametrize("model,n", [("phong", 57.0), ("normalized", 3.5), ("blinn", 2.2e3), ("phong_schlick", 140.0)])
def test_intrinsic_fit_recovers_a_closed_form_lobe(model, n):
    truth = L.PhongLobe(model=model, k_d=[0.1, 0.05, 0.02], k_s=[0.3, 0.2, 0.1], shininess=n,
                        k_f=[0.5, 0.4, 0.3] if model == "phong_schlick" else 0.0)
    fit = L.intrinsic_fit(truth, model)
    assert abs(fit.shininess / n - 1) < RECOVER_N_REL
    for name in ("k_d", "k_s", "k_f"):
        np.testing.assert_allclose(getattr(fit.lobe, name), getattr(truth, name), rtol=RECOVER_K_REL, atol=1e-12,
                                   err_msg=f"{model} {name}")
    assert fit.relative_rms < 1e-6 and fit.grazing_relative_rms < 1e-5


def test_intrinsic_fit_keeps_k_non_negative():
    # a lobe that is <= 0 everywhere: any K >= 0 adds a non-negative lobe m and (y - m)^2 >= y^2 where y <= 0,
    # so the constrained optimum is K = 0 for every n (an unconstrained solve would give K_S < 0)
    neg = L.PhongLobe(k_s=1.0, shininess=20.0)
    for model in L.MODELS:
        fit = L.intrinsic_fit(lambda v, l: -neg(v, l), model)
        assert np.all(fit.lobe.k_d == 0) and np.all(fit.lobe.k_s == 0) and np.all(fit.lobe.k_f == 0), model
        assert abs(fit.relative_rms - 1) < 1e-12


def test_lobe_residual_of_simple_multiples(clay):
    table = L.tabulate(clay)
    lam = L.PhongLobe(k_d=CLAY_RHO / math.pi)
    assert L.lobe_residual(lam, table).relative_rms < 10 * F32_REL  # the Lambertian itself
    for scale in (0.0, 2.0):  # |s y - y| / |y| = |s - 1| = 1, in every region
        r = L.lobe_residual(L.PhongLobe(k_d=scale * CLAY_RHO / math.pi), table)
        for x in (r.relative_rms, r.grazing_relative_rms, r.nongrazing_relative_rms):
            assert abs(x - 1) < 10 * F32_REL


def test_intrinsic_fit_of_nothing_is_zero():
    fit = L.intrinsic_fit(lambda v, l: np.zeros((len(v), 3)), "blinn")
    assert np.all(fit.lobe.k_d == 0) and np.all(fit.lobe.k_s == 0) and fit.loss == 0 and fit.relative_rms == 0


# -------------------------------------------------------------------------------------- the seed's table
def _circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Kasa's algebraic least-squares circle (centre x, centre y, radius) through points x, y."""
    A = np.column_stack([x, y, np.ones_like(x)])
    c, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    cx, cy = c[0] / 2, c[1] / 2
    return cx, cy, math.sqrt(c[2] + cx * cx + cy * cy)


def test_diffuse_slices_are_circles(clay, tmp_path):
    phong = L.PhongLobe(k_a=0.05, k_d=CLAY_RHO / math.pi, k_s=0.4, shininess=20.0)
    sl = L.lobe_slices(clay, phong, ambient=2.0)
    assert sl.physical.shape == (3, 361, 3)
    for k, ti in enumerate(L.SEED_INCIDENCES_DEG):
        for c in range(3):
            radius = CLAY_RHO[c] / math.pi * math.cos(math.radians(ti))  # K_D (N.L) with K_D = rho/pi
            for lobe in (sl.physical[k, :, c], sl.diffuse[k, :, c]):
                x, y = lobe * np.sin(sl.theta_o), lobe * np.cos(sl.theta_o)
                cx, cy, r = _circle(x, y)
                assert abs(cx) < CIRCLE_ABS and abs(cy) < CIRCLE_ABS and abs(r - radius) < CIRCLE_ABS
        np.testing.assert_allclose(sl.ambient[k], 0.05 * 2.0)  # K_A I_AL in every direction
        j = int(np.argmin(np.abs(sl.theta_o - math.radians(ti))))  # the mirror direction: (V.R)^n = 1
        np.testing.assert_allclose(sl.specular[k, j], 0.4, rtol=FORMULA_REL)
    png = plots_lobes.plot_lobe_slices(sl, str(tmp_path / "slices.png"), observed=[(-20.0, 40.0), None, (-30.0, 30.0)])
    assert open(png, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_the_half_disc_puts_a_value_at_its_log_radius_and_angle():
    """plots.lobes.polar_xy, from its definition: radius log10(v / rmin) / log10(rmax / rmin), angle from the normal
    (up), positive to the right; a value below rmin at the centre."""
    rmin, rmax = 1e-3, 1.0  # three decades
    x, y = plots_lobes.polar_xy(np.radians([0.0, 90.0, -30.0, 45.0]), np.array([1.0, 1e-1, 1e-2, 1e-5]), rmin, rmax)
    np.testing.assert_allclose(x, [0.0, 2 / 3, -0.5 / 3, 0.0], atol=1e-12)
    np.testing.assert_allclose(y, [1.0, 0.0, math.sqrt(3) / 2 / 3, 0.0], atol=1e-12)


def test_observed_ranges():
    l60 = at(60.0, 180.0)
    views = [at(t, 0.0) for t in (10.0, 25.0, 40.0)] + [at(20.0, 180.0)]  # mirror side 10..40, light side 20
    views += [at(70.0, 90.0)]  # far out of the plane of incidence: not in the slice
    v = np.concatenate(views)
    l = np.repeat(l60, len(v), axis=0)
    got = L.observed_ranges(v, l, incidence_deg=(60.0, 25.0))
    assert got[1] is None
    assert got[0] == pytest.approx((-20.0, 40.0), abs=1e-9)


# --------------------------------------------------------------------------------------- Rusinkiewicz
def test_halfdiff_angles_closed_form():
    pairs = [  # (v, l) -> (theta_h, theta_d) in degrees
        (at(0.0), at(0.0), (0.0, 0.0)),
        (at(30.0, 0.0), at(30.0, 180.0), (0.0, 30.0)),  # a mirror pair: H = N
        (at(40.0, 0.0), at(0.0), (20.0, 20.0)),  # H halfway between V and N
        (at(50.0, 90.0), at(50.0, 90.0), (50.0, 0.0)),  # V = L: H = V
    ]
    v = np.concatenate([p[0] for p in pairs])
    l = np.concatenate([p[1] for p in pairs])
    np.testing.assert_allclose(np.degrees(L.halfdiff_angles(v, l)), [p[2] for p in pairs], atol=1e-9)


def test_halfdiff_map_evaluates_its_cells_angles():
    def angles(v, l):  # a "lobe" whose R, G channels are the pair's theta_h and theta_d, computed here
        h = (v + l) / np.linalg.norm(v + l, axis=1, keepdims=True)
        return np.stack([np.arccos(np.clip(h[:, 2], -1, 1)), np.arccos(np.clip(np.sum(h * l, axis=1), -1, 1)),
                         np.zeros(len(v))], axis=1)

    res = L.halfdiff_residual(angles, lambda v, l: np.zeros((len(v), 3)), bins=(9, 9), phi_samples=6)
    th = 0.5 * (res.theta_h_edges[1:] + res.theta_h_edges[:-1])
    td = 0.5 * (res.theta_d_edges[1:] + res.theta_d_edges[:-1])
    ok = np.isfinite(res.rms[..., 0])
    # the RMS over phi_d of a value that is constant over phi_d is that value: the cell's own angles
    np.testing.assert_allclose(res.rms[..., 0][ok], np.broadcast_to(th[:, None], ok.shape)[ok], atol=1e-9)
    np.testing.assert_allclose(res.rms[..., 1][ok], np.broadcast_to(td[None, :], ok.shape)[ok], atol=1e-9)
    assert ok[0].all() and ok[:, 0].all()  # theta_h or theta_d near 0 keeps both directions up for every phi_d


def test_halfdiff_residual_of_a_lambertian(clay, tmp_path):
    exact = L.halfdiff_residual(clay, L.PhongLobe(k_d=CLAY_RHO / math.pi), bins=(18, 18), phi_samples=8)
    ok = np.isfinite(exact.relative)
    assert ok.sum() > 150 and np.nanmax(exact.relative) < F32_REL  # K_D = rho/pi is the Lambertian itself
    obs = np.stack([np.concatenate([at(32.0, 0.0), at(44.0, 0.0)]), np.concatenate([at(32.0, 180.0), at(0.0)])],
                   axis=1)
    none = L.halfdiff_residual(clay, L.PhongLobe(), observed=obs, bins=(18, 18), phi_samples=8)
    np.testing.assert_allclose(none.relative[ok], 1.0)  # a zero lobe misses all of it
    # the observed pairs land in the cells of their angles: (0, 32) and (22, 22) degrees, 5-degree bins
    assert none.counts.sum() == 2 and none.counts[0, 6] == 1 and none.counts[4, 4] == 1
    plots_halfdiff.plot_halfdiff_residual(none, str(tmp_path / "hd.png"))
    plots_albedo.plot_albedo([L.directional_albedo(clay, theta_deg=[0.0, 45.0], name="clay")], str(tmp_path / "a.png"))


# --------------------------------------------------------------------------------------------- conversions
def test_walter_relation_holds_for_beckmann_and_not_for_wide_ggx():
    r = L.roughness_conversion("roughconductor", "beckmann", alphas=(0.05, 0.1, 0.2), models=("blinn",),
                               tolerance=WALTER_REL)
    # Walter et al. 2007: Blinn-Phong n ~ 2/alpha^2 - 2 for Beckmann roughness alpha (small alpha)
    np.testing.assert_allclose(r.predicted_n["blinn"], [798.0, 198.0, 48.0])
    assert np.all(np.abs(r.ratio["blinn"] - 1) <= WALTER_REL), r.ratio
    assert r.holds["blinn"] == (0.05, 0.2)
    # GGX's tails are far longer than Beckmann's at large alpha, so the Beckmann relation must fail there
    g = L.roughness_conversion("roughconductor", "ggx", alphas=(0.5,), models=("blinn",), tolerance=WALTER_REL)
    assert g.ratio["blinn"][0] > 1 + WALTER_REL and g.holds["blinn"] is None


# --------------------------------------------------------------------------------------------- bad input
def test_bad_input_names_the_field(clay):
    with pytest.raises(InputError, match="lobe model: expected one of phong, normalized, blinn, phong_schlick"):
        L.intrinsic_fit(clay, "cook_torrance")
    with pytest.raises(InputError, match=r"material 'marble' not in the scene; expected one of .*clay"):
        L.physical_bsdf(ROOM, "marble")
    with pytest.raises(InputError, match="incidence_deg"):
        L.lobe_slices(clay, L.PhongLobe(), incidence_deg=(95.0,))


_ATTRIBUTE_PLY = """ply
format ascii 1.0
element vertex 3
property float x
property float y
property float z
element face 1
property list uchar int vertex_indices
property float weight
end_header
-1 -1 0
1 -1 0
0 1 0
3 0 1 2 0.25
"""
_ATTRIBUTE_SCENE = """<scene version="3.0.0">
    <sensor type="perspective"><transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/>
        </transform><film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film>
    </sensor>
    <shape type="ply" id="blended"><string name="filename" value="tri.ply"/>
        <bsdf type="blendbsdf"><texture type="mesh_attribute" name="weight"><string name="name" value="face_weight"/>
            </texture><bsdf type="diffuse"/><bsdf type="conductor"/></bsdf></shape>
    <shape type="sphere" id="plain"><point name="center" x="3" y="0" z="0"/><bsdf type="diffuse"/></shape>
    <emitter type="point"><point name="position" x="0" y="0" z="4"/></emitter>
</scene>
"""


def test_bsdf_space_view_leaves_out_a_bsdf_that_reads_a_mesh_attribute(tmp_path):
    # the view tabulates a BSDF at bare directions and a uv, with no shape: a mesh attribute there made Mitsuba's
    # scalar variants crash the process (SIGSEGV, found on Mitsuba's own tests/scenes/mesh_attributes). Run in a
    # subprocess so that a crash is a failed assertion, not a dead test runner.
    import subprocess
    import sys

    (tmp_path / "tri.ply").write_text(_ATTRIBUTE_PLY)
    (tmp_path / "s.xml").write_text(_ATTRIBUTE_SCENE)
    code = ("from phongval.bsdf import physical_bsdfs, tabulate\n"
            f"got = physical_bsdfs({str(tmp_path / 's.xml')!r}, 'scalar_rgb')\n"
            "[tabulate(b) for b in got.values()]\n"
            "print(sorted(got))\n")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                         env={**os.environ, "PYTHONPATH": root})
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().endswith("['plain']")  # after Mitsuba's own log lines
    assert "'blended': its BSDF reads a mesh attribute" in res.stderr


def test_a_figure_pauses_the_cyclic_collector_and_restores_it_as_it_was(tmp_path):
    """plots.figure.timed: the collector is off while a figure draws (the draw sees gc.isenabled() False) and is left
    as the caller had it, on or off, also when the figure fails."""
    import gc

    from phongval.plots.figure import timed

    seen = []

    @timed
    def draw(fail: bool):
        seen.append(gc.isenabled())
        if fail:
            raise ValueError("a failing figure")

    was = gc.isenabled()
    try:
        for state in (True, False):
            gc.enable() if state else gc.disable()
            draw(False)
            with pytest.raises(ValueError):
                draw(True)
            assert gc.isenabled() is state
        assert seen == [False] * 4
    finally:
        gc.enable() if was else gc.disable()
