"""Benchmark of the transport-aware fit (phongval.fitting.transport) on the default scene, beside the caster's fit.

    PYTHONPATH=. python benchmarks/bench_transport_fit.py [--resolution 80x60] [--spp 4] [--ref-spp 256]
        [--steps 1000] [--ad]

The reference (Mitsuba, path traced, --ref-spp) and the caster's fit (with a posterior of --steps steps, for the
68% widths) are made first, then the transport-aware fit: Levenberg-Marquardt on fixed-seed renders of the
phongval_phong plugin at --spp. Prints the wall time and the renders of each stage, the seconds per render, and
per material the caster's optimum and 68% width beside the transport-aware optimum and standard error, with the
distance in the caster's widths. The walls and the clay are Lambertian (diffuse, K_D = rho / pi, K_S = 0: the
answer for those two is known), the plastic is GGX.

--ad: also time one Dr.Jit reverse-mode gradient of the objective with respect to every K_D and K_S (Mitsuba's
`prb` integrator, llvm_ad_rgb) against a primal render of the same scene, to say which is cheaper per iteration.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

SCENE = os.path.join(os.path.dirname(HERE), "reference_scenes", "plastic_and_clay_room.xml")
KNOWN = {"walls": (0.6 / math.pi,) * 3, "clay": (0.7 / math.pi, 0.5 / math.pi, 0.3 / math.pi)}  # rho / pi, K_S = 0


def _ad_gradient(scene_xml: str, tf, run, spp: int) -> tuple[float, float]:
    """(seconds of one primal prb render, seconds of one render with a reverse-mode gradient of sum (y - R)^2 over
    the image with respect to every K_D and K_S), at the transport-aware optimum; each the second of two runs."""
    import drjit as dr
    import mitsuba as mi

    from phongval.reference import mitsuba_scene_and_sensor
    from phongval.reference.phong_bsdf import export_fitted_xml, register
    from phongval.scene import PhongParams, load_scene

    with tempfile.TemporaryDirectory() as d:
        params = {n: PhongParams(k_d=m.to_dict()["optimum"]["k_d"], k_s=m.values["k_s"], shininess=m.values["n"])
                  for n, m in tf.materials.items()}
        xml = export_fitted_xml(scene_xml, params, os.path.join(d, "ad.xml"))
        cam = run.scene.camera
        scene = load_scene(xml, resolution=(cam.width, cam.height))
        mi.set_variant("llvm_ad_rgb")
        register("llvm_ad_rgb")
        ms, sensor = mitsuba_scene_and_sensor(mi, scene, spp)
    integ = mi.load_dict({"type": "prb", "max_depth": int(run.reference.meta.get("max_depth") or 6)})
    p = mi.traverse(ms)
    keys = [k for k in p.keys() if k.endswith("k_d.value") or k.endswith("k_s.value")]
    y = mi.TensorXf(np.asarray(run.reference.mean, dtype=np.float32))
    for _ in range(2):  # the second of two: the first compiles the kernel
        t = time.perf_counter()
        np.array(mi.render(ms, sensor=sensor, integrator=integ, spp=spp, seed=1))
        primal = time.perf_counter() - t
    p.keep(keys)
    for _ in range(2):
        for k in keys:
            dr.enable_grad(p[k])
        p.update()
        t = time.perf_counter()
        img = mi.render(ms, p, sensor=sensor, integrator=integ, spp=spp, seed=1)
        loss = dr.sum(dr.square(img - y), axis=None)
        dr.backward(loss)
        grads = [np.array(dr.grad(p[k])) for k in keys]
        seconds = time.perf_counter() - t
    if not all(np.all(np.isfinite(g)) for g in grads):
        raise RuntimeError("prb gave non-finite gradients")
    return primal, seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="80x60")
    ap.add_argument("--spp", type=int, default=4, help="samples per pixel of each render of the transport fit")
    ap.add_argument("--ref-spp", type=int, default=256)
    ap.add_argument("--steps", type=int, default=1000, help="posterior steps of the caster's fit")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--ad", action="store_true")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.lower().split("x"))

    from phongval import pipeline
    from phongval.fitting.transport import PARAMS, TransportFitOptions, caster_comparison, transport_fit

    cfg = pipeline.ValidateConfig(scene=pipeline.SceneOptions(resolution=(w, h)),
                                  reference=pipeline.ReferenceOptions(spp=args.ref_spp, batches=8,
                                                                      cache_dir=args.cache_dir),
                                  fit=pipeline.FitOptions(steps=args.steps, walkers=32))
    t = time.perf_counter()
    run = pipeline.fit(SCENE, cfg)
    t_caster = time.perf_counter() - t
    print(f"scene {os.path.basename(SCENE)} at {w}x{h}; reference {run.reference.meta['spp']} spp "
          f"({run.reference.meta.get('render_seconds', 0.0):.1f} s, or a cache hit), caster's fit with posterior: "
          f"{t_caster:.1f} s in all")
    cam = run.scene.camera
    tf = transport_fit(SCENE, run.reference, run.fits, run.integrator, (cam.width, cam.height),
                       TransportFitOptions(spp=args.spp))
    print(f"transport-aware fit (LM, {args.spp} spp per render): {tf.seconds:.1f} s wall, {tf.renders} renders "
          f"({tf.seconds / max(tf.renders, 1):.2f} s per render including the fit's own arithmetic), "
          f"{tf.iterations} iterations, converged {tf.converged}")
    for name, m in tf.materials.items():
        comp = caster_comparison(run.fits[name], m)
        print(f"\n{name}: sigma_model {m.sigma_model:.4g}, at bound {list(m.at_bound) or '-'}")
        print(f"  {'param':8s} {'caster':>9s} {'68% width':>9s} {'transport':>9s} {'stderr':>9s} {'dist/w68':>9s}"
              f"{'  known' if name in KNOWN else ''}")
        for i, p in enumerate(PARAMS):
            c = comp["parameters"][p]

            def g(v, fmt="9.4g"):
                return format(v, fmt) if v is not None else f"{'-':>9s}"

            known = ""
            if name in KNOWN:
                known = f"  {KNOWN[name][i]:.4g}" if i < 3 else ("  0" if p == "k_s" else "")
            print(f"  {p:8s} {g(c['caster'])} {g(c['caster_width68'])} {g(c['transport'])} "
                  f"{g(c['transport_stderr'])} {g(c['distance_widths'], '9.3g')}{known}")
    if args.ad:
        primal, grad = _ad_gradient(SCENE, tf, run, args.spp)
        print(f"\nDr.Jit AD (prb, llvm_ad_rgb): a primal render {primal:.2f} s, a render with the reverse-mode "
              f"gradient of every K_D and K_S {grad:.2f} s ({grad / primal:.2f} primal renders); the LM fit's "
              f"Jacobian costs one render per parameter ({5 * len(tf.materials)} here)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
