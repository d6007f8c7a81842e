"""Posterior moves: emcee's DE moves alone against DE with a 20% snooker share, on three materials and two seeds
(the default validate reference: path, 64 spp in 8 batches, caster k = 1). Prints per run the chosen model, steps
to 50 autocorrelation times, tau_max, ESS and the posterior's wall time, and the median time ratio.

    bash tools/env.sh python benchmarks/bench_moves.py
"""

from __future__ import annotations

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CASES = (("diffuse_sphere_point.xml", "clay"), ("roughplastic_sphere_spot.xml", "floor_white"),
         ("plastic_ggx_a0.15.xml", "plastic"))


def main() -> int:
    from phongval import fitting as F
    from phongval.caster import compute_basis
    from phongval.reference import ReferenceCache, render_reference
    from phongval.scene import load_scene

    data = []
    for scene_name, mat in CASES:
        scene = load_scene(os.path.join(ROOT, "reference_scenes", scene_name))
        ref = render_reference(scene, "path", spp=64, batches=8, cache=ReferenceCache())
        data.append((f"{scene_name}:{mat}", F.material_data(scene, compute_basis(scene, 1), ref, mat, "path")))
    times = {}
    print(f"{'moves':11s} {'material':38s} {'seed':>4s} {'model':6s} {'steps':>6s} {'tau':>6s} {'ESS':>6s} {'s':>6s}")
    for moves in ("de", "de+snooker"):
        for name, d in data:
            for seed in (0, 1):
                r = F.fit_material(d, F.FitConfig(seed=seed, moves=moves))
                g = r.diagnostics
                times.setdefault(moves, []).append(r.timings["posterior_s"])
                print(f"{moves:11s} {name:38s} {seed:4d} {r.model:6s} {g['steps']:6d} {g['tau_max']:6.1f} "
                      f"{g['ess']:6.0f} {r.timings['posterior_s']:6.2f}")
    print(f"median posterior time, de+snooker / de: {np.median(times['de+snooker']) / np.median(times['de']):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
