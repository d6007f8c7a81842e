"""Ray caster benchmark: a 1024x1024 lit frame of a ~20k-triangle sphere on a plane, one point light, shadows on.

Prints medians (after a warm-up) of: the whole lit frame (primary rays + shadow rays + Phong shading), primary rays
alone and shadow rays alone through phongval's caster, and, in the same run, the same primary rays through one
plain embreex `EmbreeScene.run` call and through Mitsuba's `ray_intersect_preliminary(coherent=True)`; the ratios
against the embreex call; and the peak memory of a k = 4 supersampled frame (measured in a subprocess).

    bash tools/env.sh python benchmarks/bench_raycast.py [--size 1024] [--repeat 7]

Target (issue 2): frame / embreex primary <= 1.0, and peak memory at k = 4 under 2 GiB.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.scenes import sphere_on_plane  # noqa: E402
from benchmarks.timing import median_time  # noqa: E402


def peak_memory_child(xml: str, supersample: int) -> dict:
    """Render in a fresh interpreter and report its peak RSS, and that of one that only loads the scene."""
    code = (
        "import resource, sys, json\n"
        "from phongval.scene import load_scene\n"
        "from phongval.caster import render\n"
        f"s = load_scene({xml!r})\n"
        "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        f"img = render(s, supersample={supersample})\n"
        "print(json.dumps({'after_load_kib': base, 'peak_kib': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(HERE))
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--no-mitsuba", action="store_true")
    args = ap.parse_args(argv)

    from phongval.caster import RayCaster, render, tile_rays
    from phongval.scene import load_scene

    folder = tempfile.mkdtemp(prefix="phongval-bench-")
    xml = sphere_on_plane(folder, size=args.size)
    scene = load_scene(xml)
    t0 = time.perf_counter()
    caster = RayCaster(scene)
    build = time.perf_counter() - t0
    ntri = sum(len(m.faces) for m in scene.meshes)
    cam = scene.camera
    npx = cam.width * cam.height
    rows = slice(0, cam.height)

    frame = median_time(lambda: render(scene, "lit", supersample=1, shadows=True, caster=caster), args.repeat)

    o, d, tn, tf = tile_rays(cam, 1, rows)
    primary = median_time(lambda: caster.nearest_triangles(o, d, tn, tf), args.repeat)
    prim = caster.nearest_triangles(o, d, tn, tf)
    hit_fraction = float(np.mean(prim >= 0))

    # the frame's shadow rays, as the lit path builds them
    g = caster.primary(1, rows)
    import phongval.caster.shading as sh

    N, reflect, _ = sh.orient(scene, g)
    first = next(sh.light_geometry(caster, g, N, reflect))
    L, origin, tmax, lit = first.L, first.origin, first.tmax, first.lit
    n_shadow = int(lit.sum())
    shadow = median_time(lambda: caster.occluded(origin, L, tmax, mask=lit), args.repeat)

    # baseline 1: the same primary rays through one plain embreex call (float32, output=0: primID only)
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh as EmbreeMesh

    V = np.concatenate([m.vertices for m in scene.meshes])
    offsets = np.cumsum([0] + [len(m.vertices) for m in scene.meshes[:-1]])
    F = np.concatenate([m.faces + off for m, off in zip(scene.meshes, offsets)])
    es = rtcs.EmbreeScene()
    EmbreeMesh(es, V.astype(np.float32), F.astype(np.int32))
    o32 = np.ascontiguousarray(np.broadcast_to(o, d.shape), dtype=np.float32)
    d32 = np.ascontiguousarray(d, dtype=np.float32)
    embreex_primary = median_time(lambda: es.run(o32, d32, output=0), args.repeat)
    agree = float(np.mean(es.run(o32, d32, output=0) == np.where(prim >= 0, prim, -1)))

    results = {
        "size": f"{cam.width}x{cam.height}", "triangles": ntri, "hit_fraction": hit_fraction,
        "bvh_build_s": build, "frame_s": frame, "primary_s": primary, "shadow_s": shadow,
        "shadow_rays": n_shadow, "embreex_primary_s": embreex_primary, "primID_agreement": agree,
    }

    # baseline 2: Mitsuba llvm_ad_rgb coherent intersection of the same rays (when the llvm variant runs here)
    if not args.no_mitsuba:
        from phongval._mitsuba import probe_variant

        if probe_variant("llvm_ad_rgb"):
            import drjit as dr
            import mitsuba as mi

            mi.set_variant("llvm_ad_rgb")
            ms = mi.load_file(xml)
            o64 = np.ascontiguousarray(np.broadcast_to(o, d.shape))

            def to_ray():
                return mi.Ray3f(mi.Point3f(o64[:, 0], o64[:, 1], o64[:, 2]), mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]))

            ray = to_ray()
            dr.eval(ray)

            def mitsuba_only():
                pi = ms.ray_intersect_preliminary(ray, coherent=True)
                dr.eval(pi.t)
                dr.sync_thread()  # kernels launch asynchronously

            def mitsuba_numpy():
                pi = ms.ray_intersect_preliminary(to_ray(), coherent=True)
                return np.array(pi.t)

            results["mitsuba_coherent_s"] = median_time(mitsuba_only, args.repeat)
            results["mitsuba_coherent_numpy_s"] = median_time(mitsuba_numpy, args.repeat)
        else:
            results["mitsuba_coherent_s"] = None

    mem = peak_memory_child(xml, 4)
    results.update(peak_rss_k4_mib=mem["peak_kib"] / 1024, rss_after_load_mib=mem["after_load_kib"] / 1024)

    mrays = lambda n, s: n / s / 1e6  # noqa: E731
    print(f"scene: {results['size']}, {ntri} triangles + plane, hit fraction {hit_fraction:.3f}, "
          f"BVH build {build * 1e3:.0f} ms; medians of {args.repeat} after a warm-up")
    print(f"{'what':44s} {'ms':>8s} {'Mrays/s':>8s} {'/ embreex':>10s}")
    rows_out = [
        ("phongval lit frame (primary+shadow+shading)", frame, npx + n_shadow),
        ("phongval primary rays (Embree packets)", primary, npx),
        (f"phongval shadow rays ({n_shadow})", shadow, n_shadow),
        ("embreex EmbreeScene.run, one call, output=0", embreex_primary, npx),
    ]
    if results.get("mitsuba_coherent_s"):
        rows_out += [("Mitsuba ray_intersect_preliminary coherent", results["mitsuba_coherent_s"], npx),
                     ("  the same, NumPy rays in and t out", results["mitsuba_coherent_numpy_s"], npx)]
    for name, t, n in rows_out:
        print(f"{name:44s} {t * 1e3:8.1f} {mrays(n, t):8.1f} {t / embreex_primary:10.2f}")
    print(f"primID agreement with embreex: {agree:.6f}")
    print(f"peak RSS, k=4 frame: {results['peak_rss_k4_mib']:.0f} MiB (after loading the scene: "
          f"{results['rss_after_load_mib']:.0f} MiB)")
    print(f"RATIO frame / embreex primary = {frame / embreex_primary:.2f} (target <= 1.0); "
          f"peak memory k=4 {'under' if results['peak_rss_k4_mib'] < 2048 else 'OVER'} 2 GiB")
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
