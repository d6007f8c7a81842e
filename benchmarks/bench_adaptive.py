"""Adaptive supersampling benchmark: rays cast against uniform k x k at equal error.

For each scene, the Phong image (the materials' own parameters) is computed with uniform k x k supersampling
(k = 1, 3, 9, 27) and adaptively (`phongval.caster.adaptive`, tolerance 1, cap 27), and compared with the uniform k = 81
image (6561 samples per pixel: the converged integral). The error of each pixel is in units of the Mitsuba
reference's sigma at that pixel (a 256-spp direct reference in 16 batches, with the fit's float32 floors). Printed per
method: camera rays, shadow rays, wall time (median of --repeat), the largest error / sigma, its 99.9th percentile,
and the fraction of pixels above 1 sigma. "Equal error": the cheapest uniform k whose fraction above 1 sigma and
largest error are both no worse than the adaptive run's; the rays saved are that k's rays over the adaptive rays.

    bash tools/env.sh python benchmarks/bench_adaptive.py [--resolution 80x60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from benchmarks.timing import median_time  # noqa: E402

SCENES = ("roughplastic_sphere_spot.xml", "extreme/sharp_conductor.xml", "diffuse_mesh_two_lights.xml")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="80x60")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.resolution.split("x"))
    from phongval.caster import RayCaster, adaptive_basis, compute_basis
    from phongval.reference import render_reference
    from phongval.reference.noise import noise_variance
    from phongval.scene import load_scene

    for name in SCENES:
        scene = load_scene(os.path.join(ROOT, "reference_scenes", name), resolution=(w, h))
        caster = RayCaster(scene)
        params = [m.phong for m in scene.materials]
        ref = render_reference(scene, "direct", spp=256, batches=16)
        sigma = np.sqrt(noise_variance(ref.mean, ref.variance))  # the fit's noise model
        sig = np.maximum(sigma.max(axis=-1), 1e-300)
        truth = compute_basis(scene, 81, caster=caster).radiance(params)

        def score(img):
            e = np.abs(img - truth).max(axis=-1) / sig
            return float(e.max()), float(np.percentile(e, 99.9)), float((e > 1).mean())

        print(f"\n{name} at {w}x{h}: error / sigma against uniform k=81; sigma median {np.median(sig):.3g}")
        print(f"{'method':12s} {'camera rays':>12s} {'shadow rays':>12s} {'time s':>8s} {'max':>9s} {'p99.9':>9s} "
              f"{'> 1 sigma':>10s}")
        rows = {}
        for k in (1, 3, 9, 27):
            t = median_time(lambda: compute_basis(scene, k, caster=caster), args.repeat)
            b = compute_basis(scene, k, caster=caster)
            # shadow rays of the uniform run: one per sample and light that faces it (counted as adaptive counts)
            from phongval.caster import sample_terms
            g = caster.primary(k)
            sh = int(np.isfinite(sample_terms(caster, g, False).spec_h).sum())
            rows[f"uniform {k}"] = (w * h * k * k, sh, t, *score(b.radiance(params)))
        t = median_time(lambda: adaptive_basis(scene, sigma, caster=caster), args.repeat)
        b, st = adaptive_basis(scene, sigma, caster=caster)
        rows["adaptive"] = (st.camera_rays, st.shadow_rays, t, *score(b.radiance(params)))
        for m, r in rows.items():
            print(f"{m:12s} {r[0]:12d} {r[1]:12d} {r[2]:8.3f} {r[3]:9.3g} {r[4]:9.3g} {100 * r[5]:9.3f}%")
        a = rows["adaptive"]
        print(f"adaptive: pixels per final level {st.pixels_per_level}, flagged {st.flagged}, "
              f"unresolved at the cap {st.unresolved}")
        equal = [m for m in ("uniform 1", "uniform 3", "uniform 9", "uniform 27")
                 if rows[m][5] <= a[5] and rows[m][3] <= a[3]]
        if equal:
            u = rows[equal[0]]
            print(f"equal error: {equal[0]} ({u[0]} camera rays, {u[3]:.3g} max, {100 * u[5]:.3f}% > 1 sigma) -> "
                  f"adaptive casts {u[0] / a[0]:.1f}x fewer camera rays and {u[1] / max(a[1], 1):.1f}x fewer "
                  f"shadow rays, in {a[2] / u[2]:.2f} of the time")
        else:
            print("equal error: no uniform k <= 27 reaches the adaptive run's error")
    return 0


if __name__ == "__main__":
    sys.exit(main())
