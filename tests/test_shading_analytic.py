"""Analytic checks of phongval's Phong shading (phongval.caster.shading) on the ray caster (phongval.caster.raycast).

Every expected number is a closed form of the seed lecture's model

    I = I_E + K_A I_AL + sum_i [ K_D (N.L_i) I_i + K_S (V.R_i)^n I_i ],   R_i = 2 (N.L_i) N - L_i,

evaluated independently here in float64 from the geometry the test chose (never from phongval's own helpers).
Scenes are built directly in Python (tests/helpers.py); explicit rays are used wherever an image is not needed.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from helpers import camera, cast, material, radiance, scene, sphere, spherical, square_plane, tangent_frame, unit

from phongval.caster import RayCaster, render, sample_terms
from phongval.scene import DirectionalLight, PointLight, SpotLight

# ------------------------------------------------------------------------------------------------------ tolerances
# Relative, for closed forms evaluated in float64 that do not depend on where a ray hit (ambient, emission, sums of
# renders of the same scene): a handful of roundings of O(1) numbers.
EXACT = 1e-12
# Relative, for radiance at a ray-traced hit point: the hit is refined in float64 (plane distance / quadric roots),
# so the point is good to ~1e-15 relative; the brief's bound for positions is ~1e-9 relative and radiance depends
# on position with O(1) sensitivity (1/d^2, N.L, (V.R)^n with n tan(alpha) <= ~300 here), so 1e-9 is safe.
HIT = 1e-9
# Absolute tolerance, in units of the scene scale, for a refined hit position against the intended point.
POSITION = 1e-9
# Relative margin kept between a tested point and a shadow boundary, far above the shadow-ray origin offset
# (OFFSET_RELATIVE = 1e-5 of the scene's size), so the expected lit/unlit classification is unambiguous.
SHADOW_MARGIN = 1e-3

I0 = np.array([2.0, 5.0, 11.0])           # RGB light intensity I_0 (W/sr)
KD = np.array([0.3, 0.5, 0.7]) / math.pi  # a Lambertian K_D = rho / pi


def point_light(position, intensity=I0, attenuation=(0.0, 0.0, 1.0), name="point"):
    return PointLight(name=name, position=np.array(position, dtype=np.float64),
                      intensity=np.array(intensity, dtype=np.float64) * np.ones(3), attenuation=tuple(attenuation))


def assert_rel(actual, expected, rtol, atol=0.0):
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=atol)


# ========================================================================= Lambertian plane under a point light
@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (1.0, -2.0, 3.0)], ids=["flat", "tilted"])
@pytest.mark.parametrize("attenuation", [(0.0, 0.0, 1.0), (0.5, 0.25, 0.125), (2.0, 0.75, 3.0)],
                         ids=["physical", "cla", "cla2"])
@pytest.mark.parametrize("dist", [0.5, 3.0, 40.0])
def test_lambertian_plane_point_light(normal, attenuation, dist):
    # The light sits at distance d from the hit point P in direction L at angle theta from N, so
    #   radiance = K_D (N.L) I_0 / (c_a + l_a d + q_a d^2) = K_D cos(theta) I_0 / (c_a + l_a d + q_a d^2).
    # e.g. d = 3, (0.5, 0.25, 0.125): c + l d + q d^2 = 0.5 + 0.75 + 1.125 = 2.375; d = 0.5, physical: 0.25.
    u, v, n = tangent_frame(normal)
    P = np.array([0.3, -0.2, 0.1])
    mats = (material(k_d=KD),)
    c, l, q = attenuation
    for theta_deg, phi in ((0.0, 0.0), (25.0, 0.7), (60.0, 2.0), (85.0, -1.3)):
        th = math.radians(theta_deg)
        L = math.sin(th) * (math.cos(phi) * u + math.sin(phi) * v) + math.cos(th) * n
        light = point_light(P + dist * L, attenuation=attenuation)
        sc = scene([light], meshes=[square_plane(P, n, half_size=2.0)], materials=mats)
        eye = P + 2.0 * (0.3 * u - 0.2 * v + n)
        rad, g = radiance(sc, eye, P)
        assert g.hit[0] and np.linalg.norm(g.p[0] - P) <= POSITION
        expected = KD * math.cos(th) * I0 / (c + l * dist + q * dist * dist)
        assert_rel(rad[0], expected, HIT)


@pytest.mark.parametrize("kind", ["point", "directional"])
def test_seed_incidence_angles(kind):
    # K_D = 0.25. Point light: I_0 = 8 at d = 2 with the physical attenuation -> I_L = 8 / 4 = 2; directional:
    # E = 2. So K_D I_L = 0.5 and K_D cos(theta) I_L is
    #   theta = 0: 0.5;  25 deg: 0.5 cos(25 deg) = 0.5 * 0.90630778703665 = 0.453153893518325;  60 deg: 0.25.
    expected = {0.0: 0.5, 25.0: 0.45315389351832497, 60.0: 0.25}
    P = np.zeros(3)
    mats = (material(k_d=0.25),)
    for theta_deg, value in expected.items():
        L = spherical(math.radians(theta_deg), 0.4)
        if kind == "point":
            light = point_light(2.0 * L, intensity=8.0)
        else:
            light = DirectionalLight(name="sun", direction=-L, irradiance=np.full(3, 2.0))
        sc = scene([light], meshes=[square_plane(P, (0, 0, 1), 1.0)], materials=mats)
        rad, _ = radiance(sc, (0.4, -0.3, 2.0), P)
        assert_rel(rad[0], np.full(3, value), HIT)


# ================================================================================================== specular
KS = 0.6
I_SPEC = np.array([4.0, 8.0, 12.0])  # at d = 2 with physical attenuation: I_L = I_0 / 4 = (1, 2, 3)
IL_SPEC = I_SPEC / 4.0


def _specular_scene(light_pos, n, k_d=0.0, k_a=0.0, ambient=0.0):
    mats = (material(k_d=k_d, k_s=KS, k_a=k_a, n=n),)
    return scene([point_light(light_pos, intensity=I_SPEC)], meshes=[square_plane((0, 0, 0), (0, 0, 1), 3.0)],
                 materials=mats, ambient=ambient)


@pytest.mark.parametrize("n", [1.0, 50.0, 1e5])
@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 70.0])
def test_specular_exact_mirror_direction(n, theta_deg):
    # L = (sin t, 0, cos t) at d = 2 above P = 0; N = +z; R = 2 (N.L) N - L = (-sin t, 0, cos t). Viewing from
    # P + 3 R gives V = R, V.R = 1 and (V.R)^n = 1 for every n, so radiance = K_S I_L = 0.6 * (1, 2, 3).
    th = math.radians(theta_deg)
    L = spherical(th, 0.0)
    R = spherical(th, math.pi)
    sc = _specular_scene(2.0 * L, n)
    rad, _ = radiance(sc, 3.0 * R, np.zeros(3))
    assert_rel(rad[0], KS * IL_SPEC, HIT)


@pytest.mark.parametrize("n, alpha", [(0.0, 0.7), (1.0, 0.5), (50.0, 0.1), (1e5, 0.003), (1e6, 1e-3)])
def test_specular_off_mirror(n, alpha):
    # Light at 30 deg: R = (-1/2, 0, sqrt(3)/2). View V = cos(a) R + sin(a) (0, 1, 0): unit, above the plane,
    # V.R = cos(a). Radiance = K_S cos(a)^n I_L, with cos(a)^n = exp(n log1p(-2 sin^2(a/2))) (stable for n = 1e6:
    # a = 1e-3 gives exp(1e6 log(1 - 5e-7)) = exp(-0.5000001) = 0.6065); n = 0 gives 1.
    th = math.radians(30.0)
    R = spherical(th, math.pi)
    V = math.cos(alpha) * R + math.sin(alpha) * np.array([0.0, 1.0, 0.0])
    sc = _specular_scene(2.0 * spherical(th, 0.0), n)
    rad, _ = radiance(sc, 3.0 * V, np.zeros(3))
    power = math.exp(n * math.log1p(-2.0 * math.sin(alpha / 2) ** 2))
    assert_rel(rad[0], KS * power * IL_SPEC, HIT)
    assert rad[0, 0] > 0.1  # every case keeps a sizeable lobe (guards against a vacuous comparison)


@pytest.mark.parametrize("n", [1.0, 2.0, 7.0])
def test_specular_beyond_90_degrees_is_zero(n):
    # Light at 60 deg: R = (-sin 60, 0, cos 60); V = (sin 60, 0, cos 60): V.R = -3/4 + 1/4 = -1/2 < 0, so the
    # clamped (V.R)^n is 0 for every n (an unclamped even power would give (1/2)^2 = 1/4 at n = 2). K_D = K_A = 0.
    th = math.radians(60.0)
    sc = _specular_scene(2.0 * spherical(th, 0.0), n)
    rad, _ = radiance(sc, 3.0 * spherical(th, 0.0), np.zeros(3))
    assert np.array_equal(rad[0], np.zeros(3))


@pytest.mark.parametrize("shadows", [True, False])
def test_light_below_horizon_gives_nothing(shadows):
    # Light at 60 deg *below* the plane: N.L = -cos 60 < 0, so neither K_D (N.L) I_L (negative!) nor the specular
    # term may contribute. The view V ~ (-1, 0, 0.1) has V.R > 0 for R = 2 (N.L) N - L = (-sin 60, 0, -cos 60)
    # (V.R ~ (0.866 - 0.05) / 1.005 > 0), so only the N.L > 0 test can zero it. K_A = 0, so exactly 0.
    th = math.radians(60.0)
    L_below = np.array([math.sin(th), 0.0, -math.cos(th)])
    sc = _specular_scene(2.0 * L_below, 3.0, k_d=0.5)
    rad, _ = radiance(sc, 2.0 * unit([-1.0, 0.0, 0.1]), np.zeros(3), shadows=shadows)
    assert np.array_equal(rad[0], np.zeros(3))


# ======================================================================================================= spots
SPOT_POS = np.array([0.2, -0.1, 2.0])
SPOT_DIR = unit([0.3, 0.1, -1.0])
CUTOFF = math.radians(30.0)
BEAM = math.radians(20.0)
SD = 5.0
SPOT_ATT = (0.2, 0.3, 0.5)
# angle from the axis, degrees: inside the beam, in Mitsuba's transition, outside the cutoff
SPOT_ANGLES = [0.0, 10.0, 19.5, 21.0, 25.0, 29.5, 30.5, 45.0]


def _spot_falloff_expected(falloff, theta):
    if falloff == "mitsuba":  # 1 inside the beam, linear in the angle to 0 at the cutoff, 0 beyond
        if theta <= BEAM:
            return 1.0
        return (CUTOFF - theta) / (CUTOFF - BEAM) if theta <= CUTOFF else 0.0
    return math.cos(theta) ** SD if theta <= CUTOFF else 0.0  # seed: (D.L')^sd inside the cutoff


@pytest.mark.parametrize("falloff", ["mitsuba", "seed"])
def test_spot_light_falloff(falloff):
    # A tilted spot at S with unit axis D above the plane z = 0. A ray from S at angle theta from D,
    #   w = cos(theta) D + sin(theta) (cos(psi) T1 + sin(psi) T2),
    # meets the plane at P = S + t w with t = -S_z / w_z (= the distance d); N.L = -w_z. So
    #   radiance = K_D (-w_z) I_0 F(theta) / (c_a + l_a t + q_a t^2),
    # F(theta) = 1 | (30 - theta)/(30 - 20) | 0 (mitsuba, degrees), or cos(theta)^5 | 0 (seed, cutoff 30 deg).
    # e.g. mitsuba at 25 deg: F = 0.5; seed at 25 deg: F = cos(25 deg)^5 = 0.6115.
    light = SpotLight(name="spot", position=SPOT_POS, direction=SPOT_DIR, intensity=I0, cutoff=CUTOFF,
                      beam_width=BEAM, falloff=falloff, sd=SD, attenuation=SPOT_ATT)
    sc = scene([light], meshes=[square_plane((0, 0, 0), (0, 0, 1), 10.0)], materials=(material(k_d=KD),))
    caster = RayCaster(sc)
    t1, t2, _ = tangent_frame(SPOT_DIR)
    c, l, q = SPOT_ATT
    for k, theta_deg in enumerate(SPOT_ANGLES):
        th = math.radians(theta_deg)
        psi = 0.4 + 0.9 * k
        w = math.cos(th) * SPOT_DIR + math.sin(th) * (math.cos(psi) * t1 + math.sin(psi) * t2)
        t = -SPOT_POS[2] / w[2]
        P = SPOT_POS + t * w
        rad, _ = radiance(sc, P + np.array([0.1, 0.2, 1.0]), P, caster=caster)
        F = _spot_falloff_expected(falloff, th)
        expected = KD * (-w[2]) * I0 * F / (c + l * t + q * t * t)
        if F == 0.0:
            assert np.array_equal(rad[0], np.zeros(3)), theta_deg
        else:
            assert_rel(rad[0], expected, HIT, atol=0.0)


# ================================================================================================ directional
def test_directional_light_independent_of_distance():
    # Directional light travelling along D: L = -D, N = +z, N.L = -D_z = 1/|(-0.3, 0.5, -1)| = 1/sqrt(1.34).
    # Radiance K_D (N.L) E on planes at heights 0, -50, -5000 and at points far apart: no attenuation.
    D = unit([-0.3, 0.5, -1.0])
    E = np.array([1.0, 3.0, 7.0])
    expected = KD * (1.0 / math.sqrt(1.34)) * E
    light = DirectionalLight(name="sun", direction=D, irradiance=E)
    for h in (0.0, -50.0, -5000.0):
        for xy in ((0.0, 0.0), (3.0, -4.0), (-9.0, 9.5)):
            P = np.array([xy[0], xy[1], h])
            sc = scene([light], meshes=[square_plane((0, 0, h), (0, 0, 1), 10.0)], materials=(material(k_d=KD),))
            rad, _ = radiance(sc, P + 2.0 * np.array([0.2, 0.1, 1.0]), P)
            assert_rel(rad[0], expected, HIT)


# ============================================================================================== superposition
def _superposition_scene(lights):
    mats = (material("floor", k_e=0.01, k_a=0.1, k_d=0.2, k_s=0.3, n=20.0),
            material("ball", k_e=0.0, k_a=[0.05, 0.1, 0.2], k_d=[0.3, 0.2, 0.1], k_s=0.5, n=200.0))
    cam = camera(origin=(0.0, -4.0, 3.0), target=(0.0, 0.0, 0.3), up=(0.0, 0.0, 1.0), x_fov=60.0, width=16,
                 height=16)
    return scene(lights, meshes=[square_plane((0, 0, 0), (0, 0, 1), 3.0, material=0)],
                 quadrics=[sphere((0.0, 0.0, 0.8), 0.5, material=1)], materials=mats, ambient=[0.5, 0.7, 0.9],
                 cam=cam)


SUPERPOSITION_LIGHTS = (
    point_light((1.5, 1.0, 3.0), attenuation=(0.1, 0.2, 0.3), name="p"),
    SpotLight(name="s", position=np.array([-2.0, 0.0, 2.5]), direction=unit([2.0, 0.0, -2.5]), intensity=I0,
              cutoff=math.radians(35.0), beam_width=math.radians(20.0), falloff="seed", sd=3.0),
    DirectionalLight(name="d", direction=unit([0.2, -0.3, -1.0]), irradiance=np.array([1.0, 2.0, 0.5])),
)


@pytest.mark.parametrize("subset", [s for k in (2, 3) for s in itertools.combinations(range(3), k)])
def test_lights_superpose(subset):
    # The model is linear in the lights: I(all) = I(none) + sum_i [I(light i alone) - I(none)], with I(none) the
    # emission + ambient image (identical in every render). Shadows on (the ball shadows the floor), 2x2 samples.
    imgs = {}
    for k in subset:
        imgs[k] = render(_superposition_scene([SUPERPOSITION_LIGHTS[k]]), supersample=2)
    none = render(_superposition_scene([]), supersample=2)
    both = render(_superposition_scene([SUPERPOSITION_LIGHTS[k] for k in subset]), supersample=2)
    expected = none + sum(imgs[k] - none for k in subset)
    assert_rel(both, expected, EXACT, atol=EXACT * both.max())
    for k in subset:  # each light visibly contributes (not a vacuous sum)
        assert (imgs[k] - none).max() > 1e-2


# ===================================================================================================== shadows
def test_sphere_shadow_explicit_points():
    # Sphere centre (0, 0, h = 1.5), radius r = 0.5; point light at (0, 0, H = 4) above the plane z = 0.
    # The tangent cone from the light has half-angle beta, sin(beta) = r / (H - h) = 0.2, so the shadow is the disk
    # of radius rho = H tan(beta) = 4 * 0.2 / sqrt(0.96) = 0.816497 about the origin.
    # Shadowed: K_A I_AL only. Lit at (x, y, 0), d^2 = x^2 + y^2 + 16: K_A I_AL + K_D (4 / d) I_0 / d^2.
    ka, amb = np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 0.5])
    mats = (material(k_a=ka, k_d=KD),)
    sc = scene([point_light((0.0, 0.0, 4.0))], meshes=[square_plane((0, 0, 0), (0, 0, 1), 5.0)],
               quadrics=[sphere((0.0, 0.0, 1.5), 0.5)], materials=mats, ambient=amb)
    caster = RayCaster(sc)
    rho = 4.0 * 0.2 / math.sqrt(0.96)
    cases = [(0.0, 0.0, False), (2.0, 0.0, True)]
    for psi in (0.0, 1.0, 2.5, 4.0):
        cases.append((rho * (1 - SHADOW_MARGIN), psi, False))
        cases.append((rho * (1 + SHADOW_MARGIN), psi, True))
    for radius, psi, lit in cases:
        P = np.array([radius * math.cos(psi), radius * math.sin(psi), 0.0])
        eye = P + 2.0 * unit([math.cos(psi), math.sin(psi), 0.15])  # low, from outside: clear of the sphere
        rad, g = radiance(sc, eye, P, caster=caster)
        assert g.shape[0] == 0  # the plane, not the sphere
        d2 = radius ** 2 + 16.0
        expected = ka * amb + (KD * (4.0 / math.sqrt(d2)) * I0 / d2 if lit else 0.0)
        assert_rel(rad[0], expected, HIT)


def test_occluder_beyond_light_casts_no_shadow():
    # Point light at (0, 0, 1); a sphere of radius 1 centred at (0, 0, 2.5) lies entirely *beyond* it (z >= 1.5),
    # on the continuation of every shadow ray. Shadow rays stop at the light, so P = (x, 0, 0) is fully lit:
    #   d^2 = x^2 + 1, N.L = 1 / d, radiance = K_D I_0 / d^3.
    sc = scene([point_light((0.0, 0.0, 1.0))], meshes=[square_plane((0, 0, 0), (0, 0, 1), 3.0)],
               quadrics=[sphere((0.0, 0.0, 2.5), 1.0)], materials=(material(k_d=KD),))
    caster = RayCaster(sc)
    for x in (0.0, 0.3, 0.9):
        P = np.array([x, 0.0, 0.0])
        rad, g = radiance(sc, P + np.array([1.0, 0.2, 0.3]), P, caster=caster)
        assert g.shape[0] == 0
        assert_rel(rad[0], KD * I0 / (x * x + 1.0) ** 1.5, HIT)


def test_sphere_shadow_boundary_in_rendered_row():
    # Light at (a, H) = (-2, 2) and sphere centre (0, h) = (0, 0.8), r = 0.3 in the plane y = 0, which contains
    # the light and the centre, so the shadow's section by y = 0 is bounded by the two tangents from the light to
    # the circle: phi0 = atan2(h - H, -a), beta = asin(r / |C - light|), the tangents at phi0 +- beta meet z = 0 at
    # x = a - H cot(phi) (0.5276 and 2.5836).
    # Camera at (1.75, 0, 8) looking straight down, 64 x 17 (odd height: the middle row's centres are at y = 0
    # exactly); tan(x_fov / 2) = 0.175 so column j's centre hits x_j = 1.75 + (2 (j + 0.5) / 64 - 1) * 0.175 * 8.
    a, H, h, r = -2.0, 2.0, 0.8, 0.3
    xc, zc, W, Hh = 1.75, 8.0, 64, 17
    tx = 0.175
    cam = camera(origin=(xc, 0.0, zc), target=(xc, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                 x_fov=math.degrees(2 * math.atan(tx)), width=W, height=Hh)
    ka, amb = 0.1, 2.0
    sc = scene([point_light((a, 0.0, H))], meshes=[square_plane((0, 0, 0), (0, 0, 1), 5.0)],
               quadrics=[sphere((0.0, 0.0, h), r)], materials=(material(k_a=ka, k_d=KD),), ambient=amb, cam=cam)
    row = render(sc)[Hh // 2]

    phi0 = math.atan2(h - H, -a)
    beta = math.asin(r / math.hypot(a, h - H))
    x_lo, x_hi = sorted(a - H / math.tan(phi) for phi in (phi0 - beta, phi0 + beta))
    xs = xc + (2 * (np.arange(W) + 0.5) / W - 1) * tx * zc
    # design checks: no primary ray of the row meets the sphere, no pixel centre sits on a boundary
    eye = np.array([xc, 0.0, zc])
    for x in xs:
        dvec = unit(np.array([x, 0.0, 0.0]) - eye)
        oc = np.array([0.0, 0.0, h]) - eye
        assert np.linalg.norm(oc - (oc @ dvec) * dvec) > r * 1.05
    assert np.min(np.abs(xs[:, None] - np.array([x_lo, x_hi]))) > SHADOW_MARGIN * zc

    shadowed = (xs > x_lo) & (xs < x_hi)
    d2 = (xs - a) ** 2 + H ** 2
    expected = ka * amb + np.where(shadowed, 0.0, (H / np.sqrt(d2)) / d2)[:, None] * KD * I0
    assert_rel(row, expected, HIT)
    cols = np.nonzero(shadowed)[0]
    # the boundary columns predicted from the tangents: first/last pixel centres inside [x_lo, x_hi]
    col_of = lambda x: ((x - xc) / (tx * zc) + 1) * W / 2 - 0.5  # noqa: E731 - continuous column of plane x
    assert cols[0] == math.ceil(col_of(x_lo)) and cols[-1] == math.floor(col_of(x_hi))
    assert 0 < cols[0] and cols[-1] < W - 1  # both boundaries lie inside the row
    lit_render = row[:, 0] > ka * amb * (1 + 1e-6)
    assert np.array_equal(~lit_render, shadowed)


# ======================================================================================= ambient and emission
AMB = np.array([2.0, 3.0, 5.0])
KA = np.array([0.1, 0.2, 0.3])
KE = np.array([0.05, 0.5, 1.5])


def _flat(mat, lights=()):
    return scene(lights, meshes=[square_plane((0, 0, 0), (0, 0, 1), 2.0)], materials=(mat,), ambient=AMB)


def test_ambient_term():
    # No lights: front radiance = K_A I_AL = (0.1 * 2, 0.2 * 3, 0.3 * 5) = (0.2, 0.6, 1.5).
    rad, _ = radiance(_flat(material(k_a=KA, k_d=0.3, k_s=0.4)), (0.3, 0.2, 2.0), np.zeros(3))
    assert_rel(rad[0], [0.2, 0.6, 1.5], EXACT)


def test_emission_front_only_one_sided():
    # One-sided, no lights: front = K_E + K_A I_AL = (0.05 + 0.2, 0.5 + 0.6, 1.5 + 1.5) = (0.25, 1.1, 3.0);
    # back: a one-sided material neither emits nor reflects there -> exactly 0.
    sc = _flat(material(k_e=KE, k_a=KA))
    front, _ = radiance(sc, (0.3, 0.2, 2.0), np.zeros(3))
    back, _ = radiance(sc, (0.3, 0.2, -2.0), np.zeros(3))
    assert_rel(front[0], [0.25, 1.1, 3.0], EXACT)
    assert np.array_equal(back[0], np.zeros(3))


def test_two_sided_back_uses_flipped_normal():
    # Light *below* the plane at d = 2, 40 deg from -z: L = (sin 40, 0, -cos 40). From below, the two-sided
    # material uses N' = -z: N'.L = cos 40, R' = 2 (N'.L) N' - L = (-sin 40, 0, -cos 40); viewing from P + 3 R'
    # (V = R', (V.R')^n = 1):  radiance = K_A I_AL + K_D cos 40 I_L + K_S I_L,  I_L = I_0 / 4.
    # Emission is seen only from the front (documented), so K_E does not appear from the back.
    th = math.radians(40.0)
    L = np.array([math.sin(th), 0.0, -math.cos(th)])
    R = np.array([-math.sin(th), 0.0, -math.cos(th)])
    light = point_light(2.0 * L)
    mat2 = material(k_e=KE, k_a=KA, k_d=KD, k_s=0.25, n=80.0, twosided=True)
    rad, _ = radiance(_flat(mat2, [light]), 3.0 * R, np.zeros(3))
    expected = KA * AMB + KD * math.cos(th) * I0 / 4.0 + 0.25 * I0 / 4.0
    assert_rel(rad[0], expected, HIT)
    # the same view of a one-sided material: black (no ambient, no light, no emission from the back)
    mat1 = dataclasses.replace(mat2, twosided=False)
    rad1, _ = radiance(_flat(mat1, [light]), 3.0 * R, np.zeros(3))
    assert np.array_equal(rad1[0], np.zeros(3))


def test_two_sided_back_light_on_front_is_unlit():
    # Light above (front side), viewer below: the flipped normal N' = -z faces away from the light (N'.L < 0), so
    # only the ambient term K_A I_AL = (0.2, 0.6, 1.5) remains.
    mat2 = material(k_a=KA, k_d=KD, k_s=0.25, n=5.0, twosided=True)
    rad, _ = radiance(_flat(mat2, [point_light((0.5, 0.0, 2.0))]), (-0.5, 0.0, -2.0), np.zeros(3))
    assert_rel(rad[0], [0.2, 0.6, 1.5], EXACT)


# ================================================================================================== properties
SCALES = [1e-4, 1e-2, 1.0, 1e2, 1e4]
N_POINTS = 2000
N_LIGHTS = 6


@pytest.mark.parametrize("s", SCALES)
def test_no_self_occlusion_plane(s):
    # Every light is strictly above a (tilted, off-centre) plane, so every point of it sees every light
    # (N.L > 0, nothing else in the scene): shadow rays must never be blocked, down to grazing elevations ~1e-5.
    rng = np.random.default_rng(1234)
    u, v, n = tangent_frame((1.0, -2.0, 3.0))
    c = s * np.array([3.0, -2.0, 1.0])
    half = 1.5 * s
    ab = rng.uniform(-0.98, 0.98, size=(N_POINTS, 2))
    P = c + half * (ab[:, :1] * u + ab[:, 1:] * v)
    lxy = rng.uniform(-3.0, 3.0, size=(N_LIGHTS, 2))
    height = 10.0 ** rng.uniform(-4.0, 0.5, size=N_LIGHTS)
    height[0] = 1e-4  # at least one grazing light
    lights = [point_light(c + s * (lxy[i, 0] * u + lxy[i, 1] * v + height[i] * n), name=f"l{i}")
              for i in range(N_LIGHTS)]
    sc = scene(lights, meshes=[square_plane(c, n, half)], materials=(material(k_d=KD),))
    eye_dir = unit(rng.normal(size=(N_POINTS, 3)) * 0.5 + n)
    eye_dir = np.where((eye_dir @ n)[:, None] > 0.2, eye_dir, n)
    caster, g = cast(sc, P + s * 2.0 * eye_dir, P)
    assert g.hit.all() and np.abs(g.p - P).max() <= POSITION * s * 10
    free = sample_terms(caster, g, shadows=False)
    shadowed = sample_terms(caster, g, shadows=True)
    assert np.isfinite(free.spec_h).all()  # every (point, light) pair is lit without shadows
    blocked = ~np.isfinite(shadowed.spec_h)
    assert not blocked.any(), f"scale {s}: {blocked.sum()} self-occluded shadow rays"
    assert np.array_equal(shadowed.diffuse, free.diffuse)


@pytest.mark.parametrize("s", SCALES)
def test_no_self_occlusion_sphere(s):
    # A convex sphere alone: wherever N.L > 0 the segment to the light leaves the sphere, so no shadow ray may be
    # blocked; lights from 1e-5 r above the surface to 5 r away give many grazing pairs (a light at height h r
    # above the surface lights the cap (1 - 1/(1 + h)) / 2 of the sphere: ~0.2 of all pairs here).
    rng = np.random.default_rng(99)
    c = s * np.array([1.0, 2.0, -3.0])
    r = 0.7 * s
    U = unit(rng.normal(size=(N_POINTS, 3)))
    P = c + r * U
    W = unit(rng.normal(size=(N_LIGHTS, 3)))
    height = np.array([1e-5, 1e-3, 0.1, 1.0, 3.0, 5.0])
    lights = [point_light(c + r * (1.0 + height[i]) * W[i], name=f"l{i}") for i in range(N_LIGHTS)]
    sc = scene(lights, quadrics=[sphere(c, r)], materials=(material(k_d=KD),))
    caster, g = cast(sc, c + 3.0 * r * U, P)
    assert g.hit.all() and np.abs(g.p - P).max() <= POSITION * s * 10
    free = sample_terms(caster, g, shadows=False)
    shadowed = sample_terms(caster, g, shadows=True)
    lit_free = np.isfinite(free.spec_h)
    ndl = np.stack([np.einsum("ij,ij->i", g.n_sh, unit(lt.position - g.p)) for lt in lights], 1)
    assert lit_free.mean() > 0.1 and (lit_free & (ndl < 1e-2)).any()  # plenty of pairs, some grazing
    lost = lit_free & ~np.isfinite(shadowed.spec_h)
    assert not lost.any(), f"scale {s}: {lost.sum()} self-occluded shadow rays"
    assert np.array_equal(shadowed.diffuse, free.diffuse)


def _finite_scene(extra_lights=()):
    mats = (material("floor", k_e=0.01, k_a=0.1, k_d=0.2, k_s=0.3, n=20.0),
            material("ball", k_e=0.02, k_a=0.05, k_d=0.3, k_s=0.5, n=200.0))
    lights = [point_light((1.0, 1.0, 3.0), attenuation=(0.1, 0.2, 0.3)),
              SpotLight(name="s", position=np.array([-2.0, 0.0, 2.5]), direction=unit([2.0, 0.0, -2.5]),
                        intensity=I0, cutoff=math.radians(35.0), beam_width=math.radians(20.0)),
              DirectionalLight(name="d", direction=unit([0.2, -0.3, -1.0]), irradiance=np.ones(3)),
              *extra_lights]
    cam = camera(origin=(0.0, -3.0, 3.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), x_fov=60.0)
    return scene(lights, meshes=[square_plane((0, 0, 0), (0, 0, 1), 3.0, material=0)],
                 quadrics=[sphere((0.0, 0.0, 0.8), 0.5, material=1)], materials=mats, ambient=0.5, cam=cam)


@pytest.mark.parametrize("change", ["none", "k_e", "k_a", "k_d", "k_s", "n0", "n1e6", "close_light",
                                    "light_on_surface"])
def test_render_finite(change):
    # Finite, non-negative and not all black with each Phong parameter zeroed in turn, with n = 1e6, with a point
    # light 1e-6 above the floor (I_L up to 1e12 I_0) and with one exactly on it (d = 0: no contribution).
    extra = {"close_light": [point_light((0.05, -0.05, 1e-6), name="close")],
             "light_on_surface": [point_light((0.05, -0.05, 0.0), name="on")]}.get(change, [])
    sc = _finite_scene(extra)
    params = None
    if change in ("k_e", "k_a", "k_d", "k_s", "n0", "n1e6"):
        field, value = {"n0": ("shininess", 0.0), "n1e6": ("shininess", 1e6)}.get(change, (change, 0.0))
        params = {m.name: dataclasses.replace(m.phong, **{field: value}) for m in sc.materials}
    img = render(sc, params=params)
    assert img.shape == (16, 16, 3)
    assert np.isfinite(img).all() and (img >= 0).all() and img.max() > 0


@pytest.mark.parametrize("theta_deg", [0.0, 40.0])
def test_light_very_close_above_surface(theta_deg):
    # Light at distance d = 1e-6 from P, theta from N: radiance = K_D cos(theta) I_0 / d^2 = K_D cos(theta) I_0 1e12
    # (the shadow-ray offset is capped at d / 2, so the plane must not shadow itself).
    th = math.radians(theta_deg)
    P = np.array([0.2, 0.3, 0.0])
    sc = scene([point_light(P + 1e-6 * spherical(th, 0.5))], meshes=[square_plane((0, 0, 0), (0, 0, 1), 1.0)],
               materials=(material(k_d=KD),))
    rad, _ = radiance(sc, P + np.array([0.1, 0.0, 1.0]), P)
    # relative error of 1/d^2 is ~2 |p - P| / d with |p - P| ~ 1e-16: 2e-10, inside HIT
    assert_rel(rad[0], KD * math.cos(th) * I0 * 1e12, HIT)
