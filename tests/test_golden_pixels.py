"""An independent pixel check of the rough-BSDF golden scenes (issue 12 item 4): the golden arrays
(tests/golden/*.npz) are the caster's own output, so here every pixel-centre ray of roughconductor_directional.xml
and roughplastic_sphere_spot.xml is traced by hand in NumPy from the scene's XML (camera, sphere, floor rectangle,
lights, read with ElementTree, not through phongval's loader), shaded with the seed's Phong formula

    I = I_E + K_A I_AL + sum_i [K_D (N.L_i) + K_S (V.R_i)^n] I_i     (lights that N.L_i > 0 and no shadow)

with Mitsuba's units (point/spot I_i = intensity x falloff / d^2, directional I_i = irradiance, I_AL = pi L of the
constant emitter, which a missed ray sees as L), and compared with the caster's lit image at supersample 1 (the
pixel is its centre ray). Mitsuba holds the camera frame and the light directions in float32 (1.4e-8 off the
XML's float64 values here), and (V.R)^40 multiplies such an offset by ~40 at a highlight: the check asserts that
the loaded camera frame and light directions equal the XML's to FLOAT32_TOL and then traces with those (what both
renderers see); everything else, the intersections, normals, shadows, falloff and shading, is computed here."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from phongval.caster import render
from phongval.scene import PhongParams, load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
SIZE = (40, 30)  # regress.GOLDEN_SIZE: the golden arrays' resolution
PIXEL_RTOL = 1e-6  # both sides are float64; the closed form and the caster's ray-sphere solve differ by ~1e-13
PIXEL_ATOL = 1e-9  # relative to the image maximum, for pixels near 0 (shadowed floor of the spot scene)
FLOAT32_TOL = 1e-7  # the loaded unit vectors against the XML's (float32 rounding of Mitsuba's lookat: 1.4e-8)
DEGENERATE = 1e-6  # pixels this close to a silhouette, a shadow edge or the floor's border are not compared
# Phong parameters of every term, all non-zero, so that each term of the formula shows in the check
OBJECT = PhongParams(k_e=[0.01, 0.02, 0.03], k_a=[0.1, 0.2, 0.3], k_d=[0.2, 0.15, 0.1], k_s=[0.5, 0.6, 0.7],
                     shininess=40.0)
FLOOR = PhongParams(k_a=[0.05, 0.05, 0.05], k_d=[0.159, 0.159, 0.159], k_s=[0.2, 0.2, 0.2], shininess=5.0)


def _vec(text):
    return np.array([float(x) for x in text.split(",")])


def read_xml(path):
    """The scene's geometry and lights from its XML: camera (origin, target, up, fov), the sphere (centre, radius,
    BSDF id), the floor's half-size (a `rectangle` rotated -90 degrees about x: the plane y = 0), the emitters."""
    root = ET.parse(path).getroot()
    sensor = root.find("sensor")
    look = sensor.find("transform/lookat")
    cam = {"origin": _vec(look.get("origin")), "target": _vec(look.get("target")), "up": _vec(look.get("up")),
           "fov": float(sensor.find("float[@name='fov']").get("value"))}
    assert sensor.find("string[@name='fov_axis']") is None  # Mitsuba's default: fov along x
    sphere = root.find("shape[@type='sphere']")
    ball = {"centre": _vec(sphere.find("point[@name='center']").get("value")),
            "radius": float(sphere.find("float[@name='radius']").get("value")),
            "bsdf": sphere.find("ref").get("id")}
    rect = root.find("shape[@type='rectangle']")
    rot, scale = rect.find("transform/rotate"), rect.find("transform/scale")
    assert (rot.get("x"), rot.get("angle")) == ("1", "-90")  # the rectangle's +z normal becomes +y
    floor = {"half": float(scale.get("value")), "bsdf": rect.find("ref").get("id")}
    lights, sky = [], np.zeros(3)
    for e in root.findall("emitter"):
        kind = e.get("type")
        if kind == "directional":
            d = _vec(e.find("vector[@name='direction']").get("value"))
            lights.append({"kind": kind, "L": -d / np.linalg.norm(d),
                           "E": _vec(e.find("rgb[@name='irradiance']").get("value"))})
        elif kind == "spot":
            lk = e.find("transform/lookat")
            pos, tgt = _vec(lk.get("origin")), _vec(lk.get("target"))
            lights.append({"kind": kind, "pos": pos, "axis": (tgt - pos) / np.linalg.norm(tgt - pos),
                           "I": _vec(e.find("rgb[@name='intensity']").get("value")),
                           "cutoff": math.radians(float(e.find("float[@name='cutoff_angle']").get("value"))),
                           "beam": math.radians(float(e.find("float[@name='beam_width']").get("value")))})
        elif kind == "constant":
            sky = sky + _vec(e.find("rgb[@name='radiance']").get("value"))
        else:
            raise AssertionError(f"emitter {kind} not handled by this check")
    return cam, ball, floor, lights, sky


def camera_frame(cam):
    """(left, up, forward) of Mitsuba's lookat, in float64."""
    fwd = (cam["target"] - cam["origin"]) / np.linalg.norm(cam["target"] - cam["origin"])
    left = np.cross(cam["up"], fwd)
    left /= np.linalg.norm(left)
    return left, np.cross(fwd, left), fwd


def use_loaded_float32_values(cam, lights, scene):
    """Replace the XML's camera frame and light directions by the loaded scene's (float32 in Mitsuba), after
    checking that they agree to FLOAT32_TOL."""
    M = scene.camera.to_world
    for col, v in zip(range(3), camera_frame(cam)):
        np.testing.assert_allclose(M[:3, col], v, atol=FLOAT32_TOL)
    np.testing.assert_allclose(M[:3, 3], cam["origin"], atol=FLOAT32_TOL)
    cam = {**cam, "frame": (M[:3, 0], M[:3, 1], M[:3, 2])}
    out = []
    for li, loaded in zip(lights, scene.lights, strict=True):
        key = "L" if li["kind"] == "directional" else "axis"
        v = -loaded.direction if key == "L" else loaded.direction
        np.testing.assert_allclose(v, li[key], atol=FLOAT32_TOL)
        out.append({**li, key: np.asarray(v, float)})
    return cam, out


def camera_rays(cam, width, height):
    """Unit directions (H, W, 3) through the pixel centres of Mitsuba's perspective sensor (fov along x): camera
    space +x is the lookat's left, +y up, +z the view direction; image x grows to the right, y downwards."""
    left, up, fwd = cam.get("frame") or camera_frame(cam)
    tx = math.tan(math.radians(cam["fov"]) / 2)
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    sx = (1 - 2 * u)[None, :, None] * tx
    sy = (1 - 2 * v)[:, None, None] * tx * height / width
    d = fwd + sx * left + sy * up
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def hit_sphere(o, d, c, r):
    """(t, robust) of the nearest hit in front of o of unit rays d with the sphere; t = inf for a miss; robust
    False where the ray grazes the sphere (discriminant within DEGENERATE of 0, relative to r^2)."""
    oc = o - c
    b = np.einsum("...i,...i->...", oc, d)
    disc = b * b - (np.einsum("...i,...i->...", oc, oc) - r * r)
    sq = np.sqrt(np.maximum(disc, 0))
    t0, t1 = -b - sq, -b + sq
    t = np.where(disc < 0, np.inf, np.where(t0 > 1e-9, t0, np.where(t1 > 1e-9, t1, np.inf)))
    return t, np.abs(disc) > DEGENERATE * r * r


def phong_image(path, width, height, scene):
    """(image (H, W, 3), robust (H, W) bool, category (H, W) str) of the seed's Phong formula, traced by hand."""
    cam, ball, floor, lights, sky = read_xml(path)
    cam, lights = use_loaded_float32_values(cam, lights, scene)
    o = cam["origin"]
    d = camera_rays(cam, width, height)
    t_s, robust = hit_sphere(o, d, ball["centre"], ball["radius"])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_f = np.where(d[..., 1] < 0, -o[1] / d[..., 1], np.inf)
    pf = o + t_f[..., None] * d
    in_floor = np.isfinite(t_f) & (np.abs(pf[..., 0]) <= floor["half"]) & (np.abs(pf[..., 2]) <= floor["half"])
    robust &= ~(np.isfinite(t_f) & (np.abs(np.abs(pf[..., [0, 2]]) - floor["half"]) < DEGENERATE).any(-1))
    t_f = np.where(in_floor, t_f, np.inf)
    on_ball = t_s < t_f
    t = np.minimum(t_s, t_f)
    hit = np.isfinite(t)
    p = o + np.where(hit, t, 0)[..., None] * d
    N = np.where(on_ball[..., None], (p - ball["centre"]) / ball["radius"], np.array([0.0, 1.0, 0.0]))
    V = -d
    par = {m: (OBJECT if m == ball["bsdf"] else FLOOR) for m in (ball["bsdf"], floor["bsdf"])}
    k = {name: np.where(on_ball[..., None], getattr(par[ball["bsdf"]], name), getattr(par[floor["bsdf"]], name))
         for name in ("k_e", "k_a", "k_d", "k_s")}
    n = np.where(on_ball, par[ball["bsdf"]].shininess, par[floor["bsdf"]].shininess)
    img = k["k_e"] + k["k_a"] * math.pi * sky
    shadowed_any = np.zeros(hit.shape, bool)
    for li in lights:
        if li["kind"] == "directional":
            L, I, dist = np.broadcast_to(li["L"], p.shape), np.broadcast_to(li["E"], p.shape), np.full(t.shape, np.inf)
        else:
            to = li["pos"] - p
            dist = np.linalg.norm(to, axis=-1)
            L = to / dist[..., None]
            cos_t = np.einsum("...i,i->...", -L, li["axis"])
            theta = np.arctan2(np.linalg.norm(np.cross(-L, li["axis"]), axis=-1), cos_t)
            fall = np.where(theta <= li["beam"], 1.0, np.clip((li["cutoff"] - theta) / (li["cutoff"] - li["beam"]),
                                                              0.0, 1.0))
            I = li["I"] * (fall / dist ** 2)[..., None]
        ndl = np.einsum("...i,...i->...", N, L)
        # shadow: the floor's points can be hidden from the light by the sphere (the sphere's own lit points see
        # the light: it is convex, and both lights shine from above the floor)
        ts, rob = hit_sphere(p, L, ball["centre"], ball["radius"])
        blocked = ~on_ball & (ts < dist)
        robust &= ~(~on_ball & hit & ~rob)
        shadowed_any |= blocked & hit & (ndl > 0)
        R = 2 * ndl[..., None] * N - L
        vr = np.einsum("...i,...i->...", V, R)
        spec = np.where(vr > 0, np.maximum(vr, 0) ** n, 0.0)
        lit = (ndl > 0) & ~blocked
        img = img + np.where(lit[..., None], (k["k_d"] * ndl[..., None] + k["k_s"] * spec[..., None]) * I, 0.0)
    img = np.where(hit[..., None], img, sky)  # a missed ray sees the constant emitter's radiance
    cat = np.where(~hit, "miss", np.where(on_ball, "object", np.where(shadowed_any, "shadowed floor", "floor")))
    return img, robust, cat


@pytest.mark.parametrize("name", ["roughconductor_directional.xml", "roughplastic_sphere_spot.xml"])
def test_caster_pixels_equal_the_hand_traced_phong_formula(name):
    path = os.path.join(SCENES, name)
    cam, ball, floor, _, _ = read_xml(path)
    scene = load_scene(path, resolution=SIZE)
    want, robust, cat = phong_image(path, *SIZE, scene)
    got = render(scene, "lit", params={ball["bsdf"]: OBJECT, floor["bsdf"]: FLOOR}, supersample=1)
    # the chosen pixels: every pixel centre but the degenerate ones; each kind of pixel is among them, and the
    # specular term is large where V.R is near 1 (so (V.R)^n against (N.H)^n shows)
    assert robust.sum() >= 0.99 * robust.size
    assert {"miss", "object", "floor", "shadowed floor"} <= set(cat[robust].tolist()), set(cat[robust].tolist())
    scale = float(np.abs(want).max())
    bad = ~np.isclose(got, want, rtol=PIXEL_RTOL, atol=PIXEL_ATOL * scale).all(-1) & robust
    ys, xs = np.nonzero(bad)
    assert not bad.any(), (f"{bad.sum()} pixels differ, first at x={xs[0]}, y={ys[0]} ({cat[ys[0], xs[0]]}): "
                           f"caster {got[ys[0], xs[0]]}, closed form {want[ys[0], xs[0]]}")
