"""The transport-aware fit (phongval.fitting.transport) on a scene whose answer is known.

A small closed room (diffuse walls of albedo 0.7, which light the ball a second time) around a ball whose material
IS the classic phongval_phong plugin with known K_D, K_S and n, path traced. The transport-aware fit, with Mitsuba's
path tracer in the loop, must recover the ball's parameters within a few of its standard errors; the caster's fit
of the same pixels, whose K_A stands in for the light from the walls, is biased (its K_D takes some of that light).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from phongval import pipeline
from phongval.fitting.transport import PARAMS, TransportFitOptions, transport_fit

ROOM = """<?xml version="1.0" encoding="utf-8"?>
<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="5"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="60"/>
        <transform name="to_world"><lookat origin="0, 1, 1.8" target="0, 0.7, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/>
            <rfilter type="box"/></film>
    </sensor>
    <bsdf type="twosided" id="walls"><bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.7, 0.7"/></bsdf></bsdf>
    <shape type="cube" id="room">
        <transform name="to_world"><scale x="1.5" y="1.2" z="2.2"/><translate y="1.2"/></transform>
        <ref id="walls"/>
    </shape>
    <bsdf type="phongval_phong" id="ball_paint">
        <rgb name="k_d" value="0.12, 0.08, 0.04"/>
        <rgb name="k_s" value="0.3, 0.3, 0.3"/>
        <float name="n" value="12"/>
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 0.6, 0"/><float name="radius" value="0.6"/>
        <ref id="ball_paint"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="0.6, 2.0, 1.2"/><rgb name="intensity" value="6, 6, 6"/>
    </emitter>
</scene>
"""
# the answer: the ball's parameters as written in ROOM above; the walls are Mitsuba's diffuse of reflectance 0.7,
# which is exactly the classic plugin with K_D = 0.7 / pi and K_S = 0 (eval = rho / pi cos theta_o for both)
TRUTH = {"ball_paint": {"k_d.r": 0.12, "k_d.g": 0.08, "k_d.b": 0.04, "k_s": 0.3, "log10_n": math.log10(12.0)},
         "walls": {"k_d.r": 0.7 / math.pi, "k_d.g": 0.7 / math.pi, "k_d.b": 0.7 / math.pi, "k_s": 0.0}}
RESOLUTION = (48, 36)  # at 32x24 the highlight covers too few pixels for the lobe's standard errors to hold
REF_SPP, REF_BATCHES = 64, 8
FIT_SPP = 8
RECOVERY_SE = 4.0  # every parameter within this many of its standard errors of the truth (9 parameters; the
# largest measured here is 3.6, K_D.b of the ball: the per-pixel noise of 8 spp makes the errors a little optimistic)
CASTER_BIAS_SE = 10.0  # the caster's K_D (red) is further than this many transport-fit standard errors from truth
CASTER_BIAS_REL = 0.25  # ... and more than 25% above it (K_A takes the walls' light, K_D some of it too)


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    d = tmp_path_factory.mktemp("room")
    path = str(d / "room.xml")
    with open(path, "w") as fh:
        fh.write(ROOM)
    cfg = pipeline.ValidateConfig(scene=pipeline.SceneOptions(resolution=RESOLUTION),
                                  reference=pipeline.ReferenceOptions(spp=REF_SPP, batches=REF_BATCHES, seed=7,
                                                                      cache_dir=str(d / "cache")),
                                  fit=pipeline.FitOptions(posterior=False))
    run = pipeline.fit(path, cfg)
    tf = transport_fit(path, run.reference, run.fits, run.integrator, RESOLUTION, TransportFitOptions(spp=FIT_SPP))
    return run, tf


def test_transport_fit_recovers_the_plugin_parameters(room):
    run, tf = room
    assert tf.converged and set(tf.materials) == {"walls", "ball_paint"}
    ball, walls = tf.materials["ball_paint"], tf.materials["walls"]
    assert not ball.at_bound
    z = {p: (ball.values[p] - TRUTH["ball_paint"][p]) / ball.stderr[p] for p in PARAMS}
    assert all(abs(v) < RECOVERY_SE for v in z.values()), z
    zw = {p: (walls.values[p] - TRUTH["walls"][p]) / walls.stderr[p] for p in PARAMS[:3]}
    assert all(abs(v) < RECOVERY_SE for v in zw.values()), zw
    # K_S = 0 is the walls' answer: held at that bound, or within RECOVERY_SE standard errors of it
    assert "k_s" in walls.at_bound or walls.values["k_s"] < RECOVERY_SE * walls.stderr["k_s"], walls
    assert 0 < tf.renders < 150


def test_caster_fit_is_biased_where_the_transport_fit_is_not(room):
    run, tf = room
    m = tf.materials["ball_paint"]
    caster_kd = run.fits["ball_paint"].params.k_d[0]
    truth = TRUTH["ball_paint"]["k_d.r"]
    assert caster_kd - truth > CASTER_BIAS_SE * m.stderr["k_d.r"], (caster_kd, m.stderr["k_d.r"])
    assert caster_kd > (1 + CASTER_BIAS_REL) * truth, caster_kd
    assert run.fits["ball_paint"].params.k_a[0] > 0  # the caster's stand-in for the walls' light


def test_frozen_sampling_draws_the_same_directions_whatever_the_parameters():
    # with sampling_n and sampling_weight set, the plugin's sample() returns the same wo for the same random numbers
    # after k_s and n change (the fit's renders trace the same paths), and its weight is eval / pdf of the frozen
    # density: pdf() does not move with n, eval does
    import drjit as dr
    import mitsuba as mi

    from phongval.reference import phong_bsdf as mp

    mi.set_variant("llvm_ad_rgb")
    mp.register("llvm_ad_rgb")
    bsdf = mi.load_dict({"type": mp.PLUGIN_NAME, "k_d": 0.1, "k_s": 0.4, "n": 10.0, "sampling_n": 10.0,
                         "sampling_weight": 0.5})
    n = 4096
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(0.3, 0.0, math.sqrt(1 - 0.09))
    rng = mi.PCG32(size=n, initstate=3)
    s1, s2 = rng.next_float32(), mi.Point2f(rng.next_float32(), rng.next_float32())
    ctx = mi.BSDFContext()

    def draw():
        bs, w = bsdf.sample(ctx, si, s1, s2)
        return (np.array(bs.wo, dtype=np.float64), np.array(bs.pdf, dtype=np.float64),
                np.array(bsdf.eval(ctx, si, bs.wo), dtype=np.float64))

    wo0, pdf0, ev0 = draw()
    params = mi.traverse(bsdf)
    params["n"] = 40.0
    params["k_s.value"] = 0.1
    params.update()
    wo1, pdf1, ev1 = draw()
    np.testing.assert_array_equal(wo0, wo1)
    np.testing.assert_array_equal(pdf0, pdf1)
    assert np.max(np.abs(ev1 - ev0)) > 0.01  # the lobe itself changed
    # without freezing, the same change moves the sampled directions (the default follows the parameters)
    free = mi.load_dict({"type": mp.PLUGIN_NAME, "k_d": 0.1, "k_s": 0.4, "n": 10.0})
    wo_a = np.array(free.sample(ctx, si, s1, s2)[0].wo, dtype=np.float64)
    p = mi.traverse(free)
    p["n"] = 40.0
    p.update()
    wo_b = np.array(free.sample(ctx, si, s1, s2)[0].wo, dtype=np.float64)
    assert np.mean(np.any(wo_a != wo_b, axis=0)) > 0.1


def test_validate_transport_fit_goes_into_fit_json_and_the_page(tmp_path):
    # the flag through the command line's parser to the pipeline: fit.json's transport_fit holds each material's
    # optimum with its standard errors, renders and seconds, beside the caster's fit; the page has the table and
    # the sentence; without the flag there is no transport_fit (it is costly, off by default)
    from phongval.cli.args import build_parser, validate_config

    path = str(tmp_path / "room.xml")
    with open(path, "w") as fh:
        fh.write(ROOM)
    argv = ["validate", path, "--resolution", "32x24", "--spp", "32", "--batches", "4", "--no-posterior",
            "--material", "ball_paint", "--cache-dir", str(tmp_path / "cache")]
    off = validate_config(build_parser().parse_args(argv))
    assert off.report.transport_fit is False
    cfg = validate_config(build_parser().parse_args(argv + ["--transport-fit", "--transport-spp", "4"]))
    assert cfg.report.transport_fit and cfg.report.transport_spp == 4
    res = pipeline.validate(path, str(tmp_path / "out"), cfg)
    tf = res.document["transport_fit"]
    m = tf["materials"]["ball_paint"]
    assert tf["renders"] > 0 and tf["seconds"] > 0 and tf["settings"]["spp"] == 4
    assert set(m["values"]) == set(PARAMS) | {"n"} and m["stderr"]["k_d.r"] > 0
    comp = m["caster_comparison"]["parameters"]["k_d.r"]
    assert comp["caster"] == res.document["materials"]["ball_paint"]["optimum"]["k_d"][0]
    assert comp["distance_widths"] is None  # no posterior: no 68% widths to measure the distance in
    assert "no posterior" in m["sentence"]
    md = [f for f in os.listdir(tmp_path / "out") if f.endswith(".md") and "ball_paint" in f]
    assert len(md) == 1, os.listdir(tmp_path / "out")
    page = open(os.path.join(tmp_path, "out", md[0])).read()
    assert "Transport-aware fit" in page and m["sentence"] in page
    off_res = pipeline.validate(path, str(tmp_path / "out_off"), off)
    assert "transport_fit" not in off_res.document
