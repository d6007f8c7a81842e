"""Textured basis benchmark (issue 13 item 6): a bitmap-textured material's basis at k = 4 against the untextured one.

The scene is reference_scenes/diffuse_directional.xml (a diffuse floor and a clay sphere under a directional light)
with the floor's reflectance replaced by a bitmap (a random 256 x 256 RGB EXR, bilinear, repeat, written here with
OpenImageIO). Both bases are of that same scene with the same RayCaster: `compute_basis(k = 4)` without a texture
evaluator (the baseline, T = 1) and with the scene's `TextureEvaluator` (Mitsuba traces each textured camera sample
and evaluates the bitmap there). The two are timed alternately, --repeat times each after one warm-up of each, so
both see the same load on the shared machine. Printed: median, min and max of each, the ratio of the medians and
the median of the per-pair ratios; the evaluator's one-off construction (Mitsuba's scene load) separately.

    bash tools/env.sh python benchmarks/bench_textures.py [--resolution 320x240] [--repeat 7] [--supersample 4]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

SCENE = os.path.join(ROOT, "reference_scenes", "diffuse_directional.xml")
FLOOR = '<rgb name="reflectance" value="0.5, 0.5, 0.5"/>'
BITMAP = ('<texture type="bitmap" name="reflectance"><string name="filename" value="{file}"/>'
          '<string name="filter_type" value="bilinear"/><string name="wrap_mode" value="repeat"/>'
          '<transform name="to_uv"><scale x="4" y="4"/></transform></texture>')
TARGET_RATIO = 1.5  # issue 13 item 6


def textured_scene(folder: str) -> str:
    """The benchmark scene in `folder`: diffuse_directional.xml with a bitmap on the floor."""
    import OpenImageIO as oiio

    tex = os.path.join(folder, "floor.exr")
    img = np.random.default_rng(0).uniform(0.1, 0.9, (256, 256, 3)).astype(np.float32)
    out = oiio.ImageOutput.create(tex)
    out.open(tex, oiio.ImageSpec(256, 256, 3, "float"))
    out.write_image(img)
    out.close()
    with open(SCENE) as fh:
        xml = fh.read()
    assert FLOOR in xml, "diffuse_directional.xml changed: update the benchmark's floor"
    path = os.path.join(folder, "textured_floor.xml")
    with open(path, "w") as fh:
        fh.write(xml.replace(FLOOR, BITMAP.format(file=tex), 1))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--supersample", type=int, default=4)
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.split("x"))
    k = args.supersample
    from phongval.caster import RayCaster, compute_basis
    from phongval.reference.textures import texture_evaluator
    from phongval.scene import load_scene

    with tempfile.TemporaryDirectory() as folder:
        scene = load_scene(textured_scene(folder), resolution=(w, h))
        caster = RayCaster(scene)
        t0 = time.perf_counter()
        ev = texture_evaluator(scene)
        build = time.perf_counter() - t0
        assert ev is not None and set(ev.textures) == {"floor_white"}
        runs = {"untextured": lambda: compute_basis(scene, k, caster=caster),
                "textured": lambda: compute_basis(scene, k, caster=caster, texture=ev)}
        times = {name: [] for name in runs}
        for fn in runs.values():  # warm-up: numba and drjit kernels compiled, caches filled
            fn()
        for _ in range(args.repeat):
            for name, fn in runs.items():
                t = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t)
        samples = ev.stats.samples // (args.repeat + 1)
        print(f"{os.path.basename(SCENE)} with a 256x256 bitmap floor at {w}x{h}, k = {k} ({w * h * k * k} camera "
              f"samples, {samples} of them on the textured floor); {args.repeat} alternating repeats; "
              f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
        print(f"texture evaluator construction (Mitsuba scene load, once per scene): {build:.3f} s")
        print(f"{'basis':12s} {'median s':>9s} {'min s':>8s} {'max s':>8s}")
        for name, ts in times.items():
            print(f"{name:12s} {np.median(ts):9.3f} {min(ts):8.3f} {max(ts):8.3f}")
        ratio = float(np.median(times["textured"]) / np.median(times["untextured"]))
        pair = float(np.median(np.array(times["textured"]) / np.array(times["untextured"])))
        print(f"textured / untextured: {ratio:.2f}x (ratio of medians), {pair:.2f}x (median of per-pair ratios); "
              f"target <= {TARGET_RATIO}x: {'met' if ratio <= TARGET_RATIO else 'NOT met'}")
        st = ev.stats
        print(f"Mitsuba's hits vs the caster's: {st.shape_mismatches} shape and {st.position_mismatches} position "
              f"mismatches of {st.samples} samples (rebuilt from the caster's hit: {st.rebuilt})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
