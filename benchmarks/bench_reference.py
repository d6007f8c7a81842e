"""Reference benchmark: Mitsuba throughput of llvm_ad_rgb against scalar_rgb on the same scene in one run, and the
time of a cache hit against a render.

    bash tools/env.sh python benchmarks/bench_reference.py [--scene reference_scenes/roughplastic_sphere_spot.xml]

Prints Msamples/s (camera samples per second) for `path` (max_depth 8) and `direct`, medians of --repeat runs after
a warm-up, the llvm / scalar ratios, and the median time of render_reference from a warm cache against rendering.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.timing import median_time  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=os.path.join(os.path.dirname(HERE), "reference_scenes",
                                                    "roughplastic_sphere_spot.xml"))
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--scalar-spp", type=int, default=8, help="fewer samples for the slow scalar variant")
    args = ap.parse_args(argv)

    from phongval.reference import ReferenceCache, render_reference
    from phongval.scene import load_scene

    scene = load_scene(args.scene)
    npx = scene.camera.width * scene.camera.height
    print(f"scene {os.path.basename(args.scene)}, {scene.camera.width}x{scene.camera.height}; medians of "
          f"{args.repeat} after a warm-up")
    print(f"{'integrator':10s} {'variant':12s} {'spp':>5s} {'s':>8s} {'Msamples/s':>11s}")
    rates = {}
    for integ in ("path", "direct"):
        for variant, spp in (("llvm_ad_rgb", args.spp), ("scalar_rgb", args.scalar_spp)):
            t = median_time(lambda: render_reference(scene, integ, spp=spp, batches=2, variant=variant,
                                                     max_depth=8), args.repeat)
            rates[(integ, variant)] = npx * spp / t / 1e6
            print(f"{integ:10s} {variant:12s} {spp:5d} {t:8.3f} {rates[(integ, variant)]:11.2f}")
        print(f"  {integ}: llvm_ad_rgb / scalar_rgb = {rates[(integ, 'llvm_ad_rgb')] / rates[(integ, 'scalar_rgb')]:.1f}x")

    cache = ReferenceCache(tempfile.mkdtemp(prefix="phongval-cache-"))
    render = lambda: render_reference(scene, "path", spp=args.spp, batches=8, cache=None, max_depth=8)  # noqa: E731
    hit = lambda: render_reference(scene, "path", spp=args.spp, batches=8, cache=cache, max_depth=8)  # noqa: E731
    hit()  # fills the cache
    t_render = median_time(render, args.repeat)
    t_hit = median_time(hit, args.repeat)
    print(f"path {args.spp} spp x 8 batches: render {t_render:.3f} s, cache hit {t_hit * 1e3:.1f} ms "
          f"(ratio {t_hit / t_render:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
