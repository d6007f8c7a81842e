"""Property-based tests (hypothesis) over random scenes, lights and Phong parameters.

- every shaded value is finite and non-negative (the sample path and the fused lit render);
- the specular term of each light never exceeds K_S I_L, with I_L the light's intensity after its attenuation
  1/(c_a + l_a d + q_a d^2) and its spot falloff, both recomputed here from the geometry;
- the specular term, and so the radiance, is non-increasing in n where V.R < 1;
- the caster's hits on a sphere (camera rays and arbitrary rays, from outside and inside) agree with the closed-form
  ray-sphere intersection.

Scenes are built in Python (tests/helpers.py). The runs are derandomized and keep no example database, so every run
tries the same examples."""

from __future__ import annotations

import math

import numpy as np
from helpers import camera, material, scene, sphere, square_plane, unit
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from phongval.caster import RayCaster, render, sample_terms, shade_samples, specular_power, tile_rays
from phongval.scene import DirectionalLight, PhongParams, PointLight, SpotLight

PROFILE = dict(derandomize=True, database=None, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ------------------------------------------------------------------------------------------------------ tolerances
# Relative slack on the specular bound K_S (V.R)^n I_L <= K_S I_L: the caster's I_L and this file's differ only by
# the rounding of a few float64 operations on the same distance and angles (~10 ulp).
BOUND_REL = 1e-12
# Angle (radians) by which a spot's cutoff and beam edges are widened in the bound: the caster takes theta from
# 2 asin(|D + L| / 2), this file from atan2; both are good to ~1e-15 rad, so a sample within 1e-9 rad of an edge may
# fall on either side of it, and the bound uses the larger falloff there.
EDGE_RAD = 1e-9
# Absolute slack, in ulps of the radiance, when the specular part is recovered as a difference of two shadings:
# the subtraction of two rounded sums of a handful of terms.
DIFF_ULPS = 16
# Hit distances against the closed form, relative to the scale |o - c| + r of the ray and sphere: the caster refines
# quadric hits in float64 (test_shading_analytic.py: positions to 1e-9 of the scene size), and the closed form below
# is the cancellation-free one, good to ~1e-15 away from grazing rays. Measured over these examples: at most 8e-14.
T_REL = 1e-9
# Rays within this fraction of the radius from the silhouette (discriminant below GRAZING r^2) are left out of the
# hit/miss and distance comparisons: there t is ill-conditioned (dt ~ d(disc) / sqrt(disc)) for both computations.
GRAZING = 1e-6


# ------------------------------------------------------------------------------------------------------ strategies
def log_uniform(lo, hi):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0 ** e)


def vec3(lo, hi):
    return st.tuples(*[st.floats(lo, hi)] * 3).map(lambda v: np.array(v))


directions = vec3(-1.0, 1.0).filter(lambda v: np.linalg.norm(v) > 0.1).map(unit)
rgb_intensity = st.tuples(*[log_uniform(1e-4, 1e6)] * 3).map(np.array)
attenuations = st.tuples(st.floats(0, 3), st.floats(0, 3), st.floats(0, 3)).filter(lambda a: sum(a) > 1e-3)


@st.composite
def lights(draw, centre):
    kind = draw(st.sampled_from(["point", "spot", "directional"]))
    if kind == "directional":
        return DirectionalLight(name="sun", direction=draw(directions), irradiance=draw(rgb_intensity))
    pos = draw(vec3(-20.0, 20.0))
    if kind == "point":
        return PointLight(name="point", position=pos, intensity=draw(rgb_intensity), attenuation=draw(attenuations))
    cutoff = draw(st.floats(0.05, math.pi / 2))
    # aimed near the sphere (off by up to about 1 radian), so that the cone's inside, ramp and edge are all seen
    assume(np.linalg.norm(centre - pos) > 1e-3)
    aim = unit(centre - pos) + draw(vec3(-0.6, 0.6))
    assume(np.linalg.norm(aim) > 0.1)
    return SpotLight(name="spot", position=pos, direction=unit(aim), intensity=draw(rgb_intensity),
                     cutoff=cutoff, beam_width=draw(st.floats(0.0, 1.0)) * cutoff,
                     falloff=draw(st.sampled_from(["mitsuba", "seed"])), sd=draw(log_uniform(0.1, 100.0)),
                     attenuation=draw(attenuations))


unit_rgb = st.tuples(*[st.floats(0.0, 1.0)] * 3).map(np.array)
shininess = log_uniform(1.0, 1e6)


@st.composite
def phong_params(draw):
    return PhongParams(k_a=draw(unit_rgb), k_d=draw(unit_rgb), k_s=draw(unit_rgb), shininess=draw(shininess))


@st.composite
def scenes(draw):
    """A sphere, sometimes a plane below it, 1-3 random lights, a random camera and ambient light."""
    centre = draw(vec3(-2.0, 2.0))
    radius = draw(log_uniform(0.05, 3.0))
    mats = [material("ball", twosided=draw(st.booleans())), material("floor", twosided=draw(st.booleans()))]
    meshes = []
    if draw(st.booleans()):
        meshes.append(square_plane(centre - radius * draw(directions), draw(directions), half_size=10.0, material=1))
    view = draw(directions)
    assume(abs(view[1]) < 0.95)  # the camera's up vector (0, 1, 0) must not be parallel to the view direction
    eye = centre - view * radius * draw(st.floats(1.5, 20.0))
    cam = camera(origin=eye, target=centre, x_fov=draw(st.floats(10.0, 90.0)), width=8, height=6)
    sc = scene(lights=draw(st.lists(lights(centre), min_size=1, max_size=3)), meshes=meshes,
               quadrics=[sphere(centre, radius, material=0)], materials=mats, ambient=draw(st.floats(0.0, 10.0)),
               cam=cam)
    params = {"ball": draw(phong_params()), "floor": draw(phong_params())}
    return sc, params


def terms_of(sc):
    caster = RayCaster(sc)
    g = caster.primary(2)
    return g, sample_terms(caster, g, shadows=True)


# ------------------------------------------------------------------------------------- the independent light bound
def _falloff_upper(light, theta):
    """An upper bound of the spot's falloff at angle theta: its value at theta - EDGE_RAD (it never increases with
    theta), from the definitions in phongval.scene.SpotLight."""
    t = np.maximum(theta - EDGE_RAD, 0.0)
    if light.falloff == "mitsuba":
        ramp = (light.cutoff - t) / max(light.cutoff - light.beam_width, 1e-300)
        return np.where(t <= light.beam_width, 1.0, np.where(t < light.cutoff, np.clip(ramp, 0.0, 1.0), 0.0))
    return np.where(t <= light.cutoff, np.maximum(np.cos(t), 0.0) ** light.sd, 0.0)


def light_bound(light, p):
    """I_L at points p (N, 3), ignoring shadows: I_0 / (c_a + l_a d + q_a d^2) times the falloff; (N, 3)."""
    if isinstance(light, DirectionalLight):
        return np.broadcast_to(light.irradiance, p.shape)
    v = p - light.position  # from the light to the point
    d = np.linalg.norm(v, axis=-1)
    c, l, q = light.attenuation
    scale = 1.0 / (c + l * d + q * d * d)
    if isinstance(light, SpotLight):
        w = v / d[:, None]
        cross = np.linalg.norm(np.cross(w, light.direction), axis=-1)
        theta = np.arctan2(cross, w @ light.direction)
        scale = scale * _falloff_upper(light, theta)
    return scale[:, None] * light.intensity


# ----------------------------------------------------------------------------------------------------- properties
@settings(max_examples=80, **PROFILE)
@given(scenes())
def test_shading_is_finite_and_non_negative(case):
    sc, params = case
    _, terms = terms_of(sc)
    rad = shade_samples(sc, terms, params)
    assert np.all(np.isfinite(rad)) and np.all(rad >= 0)
    img = render(sc, params=params, supersample=2)  # the fused kernel, a separate implementation
    assert np.all(np.isfinite(img)) and np.all(img >= 0)


@settings(max_examples=80, **PROFILE)
@given(scenes())
def test_specular_term_never_exceeds_ks_times_light(case):
    sc, params = case
    g, terms = terms_of(sc)
    ks = np.stack([params[m.name].k_s for m in sc.materials] + [np.zeros(3)])[terms.material]
    n = np.array([params[m.name].shininess for m in sc.materials] + [1.0])[terms.material]
    total_bound = np.zeros((len(g), 3))
    for i, light in enumerate(sc.lights):
        bound = np.where(g.hit[:, None], light_bound(light, np.where(g.hit[:, None], g.p, 0.0)), 0.0)
        w = terms.spec_w[:, i, :]
        assert np.all(w <= bound * (1 + BOUND_REL)), "the light's I_L exceeds I_0 x attenuation x falloff"
        term = ks * specular_power(terms.spec_h[:, i], n)[:, None] * w
        assert np.all(term <= ks * bound * (1 + BOUND_REL))
        total_bound += ks * bound
    # and in the shaded radiance itself: the part K_S adds is at most sum_i K_S I_L,i
    full = shade_samples(sc, terms, params)
    no_spec = shade_samples(sc, terms, {k: PhongParams(k_a=p.k_a, k_d=p.k_d, k_s=0.0, shininess=p.shininess)
                                        for k, p in params.items()})
    slack = DIFF_ULPS * np.spacing(np.abs(full))
    assert np.all(full - no_spec <= total_bound * (1 + BOUND_REL) + slack)
    assert np.all(full - no_spec >= -slack)


@settings(max_examples=80, **PROFILE)
@given(scenes(), shininess, st.floats(1.0, 1e3))
def test_specular_non_increasing_in_n(case, n, factor):
    sc, params = case
    _, terms = terms_of(sc)
    lower = {k: PhongParams(k_a=p.k_a, k_d=p.k_d, k_s=p.k_s, shininess=n) for k, p in params.items()}
    higher = {k: PhongParams(k_a=p.k_a, k_d=p.k_d, k_s=p.k_s, shininess=n * factor) for k, p in params.items()}
    assert np.all(shade_samples(sc, terms, higher) <= shade_samples(sc, terms, lower))
    h = terms.spec_h[np.isfinite(terms.spec_h)]
    assert np.all(specular_power(h, n * factor) <= specular_power(h, n))
    # strictly decreasing where 0 < h (V.R < 1) and the power is neither 1 nor underflowed at the lower n
    # (below 1 - 1e-12, so that squaring the power cannot round back to the same float just below 1)
    inside = (h > 0) & (specular_power(h, n) > 1e-250) & (specular_power(h, n) < 1 - 1e-12)
    assert np.all(specular_power(h[inside], n * factor * 2) < specular_power(h[inside], n))


@settings(max_examples=200, **PROFILE)
@given(st.floats(0.0, 2.0, exclude_min=True), shininess, shininess)
def test_power_monotone_in_n_for_every_h(h, n1, n2):
    # h = 1 - V.R in (0, 2]: V.R from just below 1 down to -1
    lo, hi = sorted((n1, n2))
    a, b = specular_power(np.array([h]), lo)[0], specular_power(np.array([h]), hi)[0]
    assert 0.0 <= b <= a <= 1.0
    assert a == (math.exp(lo * math.log1p(-h)) if h < 1 else 0.0)  # (V.R)^n, and 0 where V.R <= 0


def closed_form_sphere(o, d, tnear, c, r):
    """The nearest t > tnear of rays o + t d (unit d) on the sphere |x - c| = r, inf where none; and the
    discriminant / r^2. Cancellation-free: q = -(b + sign(b) sqrt(disc)), roots q and cc / q."""
    oc = o - c
    b = np.einsum("ij,ij->i", d, oc)
    cc = np.einsum("ij,ij->i", oc, oc) - r * r
    # b^2 - cc computed as r^2 - |oc - b d|^2: no cancellation between two large squares
    perp = oc - b[:, None] * d
    disc = r * r - np.einsum("ij,ij->i", perp, perp)
    s = np.sqrt(np.maximum(disc, 0.0))
    q = -(b + np.copysign(s, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = q, np.where(q != 0, cc / q, -b)
    t0, t1 = np.minimum(r1, r2), np.maximum(r1, r2)
    t = np.where(t0 > tnear, t0, np.where(t1 > tnear, t1, np.inf))
    return np.where(disc >= 0, t, np.inf), disc / (r * r), np.minimum(np.abs(t0 - tnear), np.abs(t1 - tnear))


def assert_hits_match_sphere(g, o, d, tnear, c, r):
    t, disc, to_near = closed_form_sphere(o, d, tnear, c, r)
    scale = np.linalg.norm(o - c, axis=-1) + r
    # left out: grazing rays, and rays with a root within T_REL of tnear (an origin on the surface, or the near
    # clip plane through it), where which root is the first is decided by rounding
    clear = (np.abs(disc) > GRAZING) & ((disc < 0) | (to_near > T_REL * scale))
    assert np.array_equal(g.hit[clear], np.isfinite(t[clear]))
    both = clear & g.hit & np.isfinite(t)
    assert np.all(np.abs(g.t[both] - t[both]) <= T_REL * scale[both])
    normal = (o[both] + t[both, None] * d[both] - c) / r
    # a normal is the position error over the radius: T_REL x scale / r
    assert np.all(np.linalg.norm(g.n_geo[both] - normal, axis=-1) <= T_REL * scale[both] / r + 1e-15)
    assert np.all(np.abs(np.linalg.norm(g.p[both] - c, axis=-1) - r) <= T_REL * scale[both])  # on the sphere


@settings(max_examples=100, **PROFILE)
@given(vec3(-5.0, 5.0), log_uniform(0.01, 50.0), directions, st.floats(1.01, 100.0), st.floats(10.0, 90.0))
def test_camera_rays_hit_the_sphere_where_the_closed_form_does(c, r, view, dist, fov):
    assume(abs(view[1]) < 0.95)
    cam = camera(origin=c - view * r * dist, target=c + 0.3 * r * np.cross(view, [0.0, 1.0, 0.0]), x_fov=fov,
                 width=12, height=9)
    sc = scene(quadrics=[sphere(c, r)], cam=cam)
    g = RayCaster(sc).primary(2)
    o, d, tn, _ = tile_rays(cam, 2)
    assert_hits_match_sphere(g, np.broadcast_to(o, d.shape), d, tn, c, r)


@settings(max_examples=100, **PROFILE)
@given(vec3(-5.0, 5.0), log_uniform(0.01, 50.0), st.floats(0.0, 30.0), st.integers(0, 2 ** 31 - 1))
def test_arbitrary_rays_inside_and_outside_the_sphere(c, r, spread, seed):
    rng = np.random.default_rng(seed)
    n = 64
    o = c + r * rng.uniform(0.0, 3.0, (n, 1)) * unit(rng.normal(size=(n, 3)))  # a third of them inside
    target = c + r * (1.0 + spread) * rng.uniform(0.0, 1.0, (n, 1)) * unit(rng.normal(size=(n, 3)))
    d = unit(target - o)
    sc = scene(quadrics=[sphere(c, r)])
    g = RayCaster(sc).intersect(o, d, np.zeros(n), np.full(n, np.inf))
    assert_hits_match_sphere(g, o, d, np.zeros(n), c, r)
