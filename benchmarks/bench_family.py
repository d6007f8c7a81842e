"""The model family's cost in the Phong basis: `compute_basis` with the half-vector terms (1 - N.H and V.H per
specular sample and light, float32, phongval.fitting.family) against the classic-only basis (half=False), the same scene,
RayCaster and k in the same run, interleaved. Prints the medians and ranges of the wall time, the bytes the basis
holds (its arrays' nbytes) and the peak of numpy allocations during the call (tracemalloc), and each ratio
family / classic (target: time within ~1.1x). Also the float32 rounding of 1 - N.H: the largest relative error of
the Blinn lobe (N.H)^n it makes at n = 10, 100, 1e3, 1e4 over the samples where that lobe exceeds 1e-6, against
1 - N.H kept in float64.

    /work/main/.venv/bin/python benchmarks/bench_family.py [--scene S] [--size 320x240] [--k 2] [--repeat 7]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import tracemalloc

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def basis_bytes(basis) -> int:
    total = 0
    for v in vars(basis).values():
        if isinstance(v, np.ndarray):
            total += v.nbytes
        elif isinstance(v, tuple):
            total += sum(a.nbytes for part in v if isinstance(part, tuple) for a in part if isinstance(a, np.ndarray))
    return total


def peak_bytes(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def float32_error(scene, caster, k: int) -> dict:
    """max |(N.H)^n from float32 1 - N.H / from float64 - 1| over samples where the float64 lobe > 1e-6."""
    from phongval import caster as shading

    g = caster.primary(k)
    N, reflect, _ = shading.orient(scene, g)
    out = {}
    for ls in shading.light_geometry(caster, g, N, reflect):
        Hv = ls.L + g.view
        Hv /= np.linalg.norm(Hv, axis=1, keepdims=True)
        hb64 = 0.5 * np.sum((Hv - N) ** 2, axis=1)[ls.lit]
        hb32 = hb64.astype(np.float32).astype(np.float64)
        for n in (10.0, 100.0, 1e3, 1e4):
            a, b = shading.specular_power(hb64, n), shading.specular_power(hb32, n)
            sel = a > 1e-6
            err = float(np.max(np.abs(b[sel] / a[sel] - 1))) if sel.any() else 0.0
            out[n] = max(out.get(n, 0.0), err)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=os.path.join(ROOT, "reference_scenes", "plastic_and_clay_room.xml"))
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--k", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    from phongval.caster import RayCaster, compute_basis
    from phongval.scene import load_scene

    w, h = (int(x) for x in a.size.split("x"))
    scene = load_scene(a.scene, resolution=(w, h))
    caster = RayCaster(scene)
    runs = {"classic": lambda: compute_basis(scene, a.k, caster=caster, half=False),
            "family": lambda: compute_basis(scene, a.k, caster=caster, half=True)}
    for fn in runs.values():
        fn()  # warm-up (JIT)
    ts = {name: [] for name in runs}
    for _ in range(a.repeat):  # interleaved, so the machine's load falls on both alike
        for name, fn in runs.items():
            t = time.perf_counter()
            fn()
            ts[name].append(time.perf_counter() - t)
    size = {name: basis_bytes(fn()) for name, fn in runs.items()}
    peak = {name: peak_bytes(fn) for name, fn in runs.items()}
    print(f"scene {os.path.basename(a.scene)} at {w}x{h}, k = {a.k}, {len(scene.lights)} lights, "
          f"{a.repeat} repeats each (interleaved)")
    for name in runs:
        t = np.array(ts[name])
        print(f"  {name:8s} time median {np.median(t):.4f} s (range {t.min():.4f}-{t.max():.4f}), basis "
              f"{size[name] / 2 ** 20:.2f} MiB, peak numpy allocations {peak[name] / 2 ** 20:.2f} MiB")
    ratio = np.array(ts["family"]) / np.array(ts["classic"])
    print(f"ratio family / classic: time {np.median(ts['family']) / np.median(ts['classic']):.3f} (per-pair range "
          f"{ratio.min():.3f}-{ratio.max():.3f}), basis bytes {size['family'] / size['classic']:.3f}, peak "
          f"{peak['family'] / peak['classic']:.3f}")
    err = float32_error(scene, caster, a.k)
    print("float32 1 - N.H: largest relative error of (N.H)^n where it exceeds 1e-6: "
          + ", ".join(f"n = {n:g}: {e:.2g}" for n, e in err.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
