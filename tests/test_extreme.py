"""The named suite of stiff and extreme cases (reference_scenes/extreme/, issue 6 item 1).

For every scene: `phongval validate` end to end (tiny image, few spp) gives finite outputs everywhere, and each fitted
material either recovers the analytic answer (the diffuse scenes are Phong-exact: K_D = rho / pi) or carries a
diagnosis (not identifiable, at a bound, not converged, left out). Analytic checks of the caster on the same scenes
follow: the light touching the plane, the far bright light, the narrow spot, scale invariance, float32 against
float64, and the degenerate mesh.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from phongval import cli
from phongval.caster import RayCaster, render, specular_power
from phongval.scene import load_scene
from phongval.testing import EXTREME_EXACT, diagnoses

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXTREME = os.path.join(ROOT, "reference_scenes", "extreme")
SCENES = sorted(f for f in os.listdir(EXTREME) if f.endswith(".xml"))

# Phong-exact materials (diffuse under delta lights, direct integrator): the fit must give K_D = rho / pi. The
# tolerance covers the reference noise of 64 spp in 8 batches at 48x36 and the caster's k = 4 pixel integral.
RECOVER_RTOL = 2e-2
EXACT = EXTREME_EXACT  # phongval.testing: {scene: {material: rho}}, and why the others are not there


def _numbers(obj, path=""):
    """Every number in a JSON document, with its path."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _numbers(v, f"{path}[{i}]")
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield path, obj


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENES)
def test_validate_stays_finite_and_recovers_or_diagnoses(tmp_path, name):
    out = tmp_path / "rep"
    # the default --steps (10000): every Phong-exact fit here converges by 4000 steps (measured), so convergence is
    # tested, not excused
    rc = cli.main(["validate", os.path.join(EXTREME, name), "--resolution", "48x36", "--spp", "64", "--batches",
                   "8", "--out", str(out)])
    doc = json.loads((out / "fit.json").read_text())
    # exit 1 exactly when the correspondence check fails (the degenerate mesh's NaN-normal triangles, which Mitsuba
    # renders black): the report is written all the same
    assert rc == (0 if doc["correspondence"]["passed"] else 1), (rc, doc["correspondence"])
    assert doc["correspondence"]["passed"] or name == "degenerate_mesh.xml"
    bad = [(p, v) for p, v in _numbers(doc) if not math.isfinite(v)]
    assert not bad, bad[:5]
    fitted = doc["materials"]
    assert fitted, doc["not_fitted"]
    for mat, m in fitted.items():
        rho = EXACT.get(name, {}).get(mat)
        kd = m["optimum"]["k_d"][1]
        d = m["diagnostics"]
        # the convergence diagnosis is the stated criterion, recomputed from the reported numbers
        assert d["converged"] == (d["steps"] >= 50 * d["tau_max"] and d["rhat_max"] < 1.01), (mat, d)
        assert not d["flags"], (mat, d["flags"])
        if rho is not None:
            assert kd == pytest.approx(rho / math.pi, rel=RECOVER_RTOL, abs=1e-6), (mat, kd, m["model"])
            assert m["model"] == "D", (mat, m["model"], m["model_reason"])
            # a black material sits at the prior's edge K_D = 0, where the walkers explore a half-normal and mix
            # slowly (tau ~ 240): there only the answer is checked
            assert d["converged"] or rho == 0, (mat, d["reason"])
        else:
            # not Phong-exact: the numbers must come with a real diagnosis, not only an unfinished chain
            assert [x for x in diagnoses(m) if x != "not converged"], (mat, m["diagnostics"], m["chi2"])
    for mat, why in doc["not_fitted"].items():
        assert why and "\n" not in why


def test_sharp_conductor_isdiagnoses(tmp_path):
    """alpha = 0.002 (n ~ 5e5): the optimum is finite; its n is large or the fit says why it is not trusted."""
    out = tmp_path / "rep"
    assert cli.main(["validate", os.path.join(EXTREME, "sharp_conductor.xml"), "--resolution", "48x36", "--spp",
                     "32", "--batches", "4", "--no-posterior", "--material", "mirror_gold", "--out", str(out)]) == 0
    m = json.loads((out / "fit.json").read_text())["materials"]["mirror_gold"]
    assert all(math.isfinite(v) for _, v in _numbers(m["optimum"]))
    # at 48x36 and k = 4 the lobe (n ~ 1.2e5 from alpha = 0.002) spans a few percent of a stratum: the fit must say
    # that n is not identifiable rather than report the n of a broad lobe as a measurement
    assert "not identifiable" in m["diagnostics"].get("not_identifiable", ""), m["diagnostics"]


def test_light_touching_the_surface_is_exact():
    """The pixel centre at the light's foot: L = (rho / pi) I / h^2 with h = 1e-6 (closed form, point light)."""
    scene = load_scene(os.path.join(EXTREME, "light_touching.xml"))
    img = render(scene, "lit", supersample=1)
    assert np.all(np.isfinite(img)) and img.min() >= 0
    centre = img[16, 16, 1]
    want = 0.5 / math.pi * 1e-6 / (1e-6) ** 2
    assert centre == pytest.approx(want, rel=1e-6)  # the hit point is 1e-16 off the foot; float64 rounding


def test_far_bright_light_is_exact():
    """A light 1e6 away with I = 1e12 gives irradiance I / d^2 = 1 at the top of the sphere (closed form)."""
    scene = load_scene(os.path.join(EXTREME, "far_light.xml"))
    caster = RayCaster(scene)
    from phongval.caster import sample_terms

    o = np.array([[0.0, 3.0, 0.0]])
    g = caster.intersect(o, np.array([[0.0, -1.0, 0.0]]), np.array([0.0]), np.array([10.0]))
    t = sample_terms(caster, g)
    d = 1e6 - 2.0  # the sphere's top is at y = 2
    # Mitsuba stores the intensity in float32: 1e12 becomes 999999995904
    assert t.diffuse[0, 1] == pytest.approx(float(np.float32(1e12)) / d ** 2, rel=1e-12)


def test_narrow_spot_sd_1e4_and_a_tenth_of_a_degree():
    """The seed's spot with sd = 1e4 and a 0.1 degree cutoff: (cos theta)^sd inside the cone, 0 outside, finite."""
    scene = load_scene(os.path.join(EXTREME, "narrow_spot.xml"), spot_falloff="seed")
    spot = dataclasses.replace(scene.lights[0], sd=1e4, cutoff=math.radians(0.1))
    scene = dataclasses.replace(scene, lights=(spot,))
    caster = RayCaster(scene)
    from phongval.caster import sample_terms

    thetas = np.radians([0.0, 0.03, 0.06, 0.0999, 0.1001, 0.5])
    p = np.stack([np.tan(thetas), np.zeros_like(thetas), np.zeros_like(thetas)], 1)  # on the plane y = 0
    o = p + np.array([0.0, 0.01, 0.0])
    g = caster.intersect(o, np.tile([0.0, -1.0, 0.0], (len(p), 1)), np.zeros(len(p)), np.full(len(p), 1.0))
    t = sample_terms(caster, g)
    d2 = 1 + np.tan(thetas) ** 2  # squared distance from the light at height 1
    cos_i = 1 / np.sqrt(d2)  # N.L on the plane = cos theta
    inside = thetas <= math.radians(0.1)
    want = np.where(inside, 1e4 * np.cos(thetas) ** 1e4 / d2 * cos_i, 0.0)
    assert np.all(np.isfinite(t.diffuse))
    np.testing.assert_allclose(t.diffuse[:, 0], want, rtol=1e-9)


def test_scale_invariance_no_acne_no_leaking():
    """The same scene at scales 1e-4 and 1e4 (intensity x s^2) renders the same image: shadows neither acne nor
    leak at either scale (relative ray offsets)."""
    a = render(load_scene(os.path.join(EXTREME, "scale_tiny.xml")), "lit", supersample=2)
    b = render(load_scene(os.path.join(EXTREME, "scale_huge.xml")), "lit", supersample=2)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    # float32 scene parameters from the XML (Mitsuba's transforms) and float64 hits: agreement to 1e-5 relative
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 * b.max())


def test_float64_specular_against_float32():
    """(V.R)^n at n = 1e4..1e6 near the highlight's peak: phongval's float64 h = |V - R|^2 / 2 with exp(n log1p(-h))
    matches the closed form cos(theta)^n; the same product with V.R formed in float32 is off by far more: the reason
    the caster works in float64."""
    for n in (1e4, 1e5, 1e6):
        theta = np.sqrt(2 * np.array([0.1, 1.0, 3.0]) / n)  # n theta^2 / 2 = 0.1, 1, 3: across the lobe
        V = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], 1)
        R = np.tile([0.0, 0.0, 1.0], (len(theta), 1))
        h64 = 0.5 * np.sum((V - R) ** 2, axis=1)
        vr32 = np.sum(V.astype(np.float32) * R.astype(np.float32), axis=1, dtype=np.float32).astype(np.float64)
        exact = np.exp(n * np.log(np.cos(theta)))  # log(cos) of a float64 angle: ~1e-16 relative
        np.testing.assert_allclose(specular_power(h64, n), exact, rtol=1e-9)
        worst = float(np.max(np.abs(vr32 ** n - exact) / exact))
        if n >= 1e5:
            # float32 V.R near 1 is rounded to its ulp 6e-8: an error of ~n * 3e-8 in (V.R)^n (0.3% at 1e5)
            assert worst > 1e-3, (n, worst)
    assert np.all(np.isfinite(specular_power(np.array([0.0, 1e-300, 1e-12, 2.0, np.inf]), 1e8)))


def test_degenerate_mesh_is_reported_and_left_out():
    """Zero-area triangles and NaN or zero-length normals: a warning naming the mesh, finite images, and the pixels
    where Mitsuba (black: its film drops NaN samples) and the caster (face normal) disagree marked for the fit."""
    path = os.path.join(EXTREME, "degenerate_mesh.xml")
    with pytest.warns(RuntimeWarning) as rec:
        scene = load_scene(path)
    text = " ".join(str(w.message) for w in rec)
    assert "'floor'" in text and "NaN or zero-length" in text and "zero-area" in text
    for mode in ("lit", "unlit", "wireframe"):
        assert np.all(np.isfinite(render(scene, mode, supersample=2)))
    from phongval.reference import check_correspondence

    corr = check_correspondence(scene)
    floor = RayCaster(scene).primary(1).shape.reshape(48, 64) == 0
    assert corr.mismatch[floor].all() and not corr.mismatch[~floor].any()
