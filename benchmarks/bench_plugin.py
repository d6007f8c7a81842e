"""Benchmark of the phongval_phong plugin against Mitsuba's roughplastic, in one run, in llvm_ad_rgb.

    PYTHONPATH=. python benchmarks/bench_plugin.py [--repeat 7] [--spp 64] [--batches 8] [--resolution 160x120]

The scene (written to a temporary folder): a Beckmann rough plastic sphere (alpha 0.15) on a diffuse floor, lit by a
point light and a constant environment, path traced (max_depth 8). The plugin scene is the same file with the
sphere's BSDF swapped by export_fitted_xml for the classic plugin with phongval's starting values for that BSDF
(phongval.scene.phong_from_bsdf: K_D = rho / pi, K_S = f0 / (4 pi alpha^2), n = (2 / alpha^2 - 2) / 4), the
"matching lobe".

Prints, as medians and [min, max] over --repeat repeats (the two BSDFs alternate within each repeat, so both see
the same machine load), and the ratio plugin / roughplastic per repeat:
1. BSDF cost: ns per (sample + eval_pdf) for 2^20 random incident directions, on the BSDF objects alone;
2. render cost: ns per camera sample of the whole path-traced render (every bounce that hits the sphere calls it);
3. noise: the relative variance per sample, var / mean^2, of the sphere's pixels (median over them), estimated
   from --batches independent renders at --spp each: equal spp for both.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

SCENE = """<?xml version="1.0" encoding="utf-8"?>
<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="35"/>
        <transform name="to_world"><lookat origin="0, 2.2, 6" target="0, 0.9, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/>
            <rfilter type="box"/></film>
    </sensor>
    <bsdf type="diffuse" id="floor_grey"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="6"/></transform>
        <ref id="floor_grey"/>
    </shape>
    <bsdf type="roughplastic" id="plastic">
        <string name="distribution" value="beckmann"/>
        <float name="alpha" value="0.15"/>
        <rgb name="diffuse_reflectance" value="0.6, 0.3, 0.1"/>
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0"/><float name="radius" value="1"/>
        <ref id="plastic"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="2, 5, 3"/><rgb name="intensity" value="30, 30, 30"/>
    </emitter>
    <emitter type="constant" id="sky"><rgb name="radiance" value="0.5, 0.5, 0.5"/></emitter>
</scene>
"""


def _stats(xs) -> str:
    xs = np.asarray(xs, dtype=np.float64)
    return f"{np.median(xs):9.3f} [{xs.min():.3f}, {xs.max():.3f}]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--batches", type=int, default=8)
    ap.add_argument("--resolution", default="160x120")
    ap.add_argument("--bsdf-samples", type=int, default=1 << 20)
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.lower().split("x"))

    import drjit as dr
    import mitsuba as mi

    from phongval.reference import phong_bsdf as mp
    from phongval.reference import render_aov
    from phongval.scene import load_scene

    tmp = tempfile.mkdtemp(prefix="bench_plugin_")
    base = os.path.join(tmp, "roughplastic.xml")
    with open(base, "w") as f:
        f.write(SCENE.format(w=w, h=h))
    start = {m.name: m for m in load_scene(base).materials}["plastic"].phong
    plug = mp.export_fitted_xml(base, {"plastic": start}, os.path.join(tmp, "plugin.xml"))
    print(f"plugin: classic, K_D = {np.round(start.k_d, 4).tolist()}, K_S = {start.k_s[0]:.4f}, "
          f"n = {start.shininess:.2f} (phongval's starting values for roughplastic beckmann alpha 0.15)")

    mi.set_variant("llvm_ad_rgb")
    mp.register("llvm_ad_rgb")
    print(f"Mitsuba {mi.__version__}, variant {mi.variant()}, {w}x{h}, path max_depth 8, {args.spp} spp x "
          f"{args.batches} batches; {args.repeat} repeats; medians [min, max]")
    scenes = {"roughplastic": mi.load_file(base, optimize=False), "plugin": mi.load_file(plug, optimize=False)}
    bsdfs = {k: next(s.bsdf() for s in sc.shapes() if s.id() == "ball") for k, sc in scenes.items()}
    scene = load_scene(base)
    ball = next(q.index for q in scene.quadrics if q.name == "ball")
    mask = render_aov(scene)["shape"] == ball
    mi.set_variant("llvm_ad_rgb")

    # 1. the BSDF alone: sample + eval_pdf for random incident directions
    n = args.bsdf_samples
    rng = np.random.default_rng(0)
    wi = rng.normal(size=(3, n))
    wi[2] = np.abs(wi[2])
    wi /= np.linalg.norm(wi, axis=0)
    u = rng.random((3, n)).astype(np.float32)

    def bsdf_call(bsdf):
        si = dr.zeros(mi.SurfaceInteraction3f, n)
        si.wi = mi.Vector3f(wi.astype(np.float32))
        si.uv = mi.Point2f(0.5, 0.5)
        ctx = mi.BSDFContext()
        bs, weight = bsdf.sample(ctx, si, mi.Float(u[0]), mi.Point2f(mi.Float(u[1]), mi.Float(u[2])))
        val, pdf = bsdf.eval_pdf(ctx, si, bs.wo)
        dr.eval(weight, val, pdf, bs.wo)
        dr.sync_thread()

    def render_call(sc, seed, spp):
        img = mi.render(sc, spp=spp, seed=seed)
        dr.eval(img)
        dr.sync_thread()
        return np.array(img, dtype=np.float64)[..., :3]

    for k in scenes:  # warm-up: JIT compilation of every kernel, for both
        bsdf_call(bsdfs[k])
        render_call(scenes[k], 0, args.spp)

    cost = {k: [] for k in scenes}
    rcost = {k: [] for k in scenes}
    relvar = {k: [] for k in scenes}
    for r in range(args.repeat):
        for k in scenes:
            t = time.perf_counter()
            bsdf_call(bsdfs[k])
            cost[k].append((time.perf_counter() - t) / n * 1e9)
        for k in scenes:
            t = time.perf_counter()
            imgs = [render_call(scenes[k], 1000 * (r + 1) + b, args.spp) for b in range(args.batches)]
            rcost[k].append((time.perf_counter() - t) / (w * h * args.spp * args.batches) * 1e9)
            stack = np.stack(imgs)
            mean = stack.mean(axis=0)
            var_per_sample = stack.var(axis=0, ddof=1) * args.spp  # variance of one sample's estimate
            ok = mask[..., None] & (mean > 0)
            relvar[k].append(float(np.median((var_per_sample / np.maximum(mean, 1e-30) ** 2)[ok])))

    print(f"{'':34s}{'roughplastic':>26s}{'plugin':>26s}{'plugin / roughplastic':>28s}")
    for label, d in (("BSDF sample + eval_pdf, ns", cost), ("path-traced render, ns / sample", rcost),
                     ("relative variance per sample", relvar)):
        ratio = np.array(d["plugin"]) / np.array(d["roughplastic"])
        print(f"{label:34s}{_stats(d['roughplastic']):>26s}{_stats(d['plugin']):>26s}{_stats(ratio):>28s}")
    print("targets: cost ratio <= 2, variance ratio <= 2 (issue 14)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
