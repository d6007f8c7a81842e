"""Why a misfit material's optimum moves with spp under --spp auto: the weights, not the noise. The scene's
--spp auto parts (64, 64, 128, ... spp, from the cache or rendered) give a low-spp reference L (the first part)
and a high-spp one H (all of them); each material is fitted (no posterior, no family) five times:

    a  L as it is                                  (the low-spp answer)
    b  H as it is                                  (the high-spp answer)
    c  H's mean, H's variances x (H spp / L spp)    (the high-spp data weighted as at low spp)
    d  L's mean, H's variances x (H spp / L spp)    (the low-spp data, its variances from H: smoother weights)
    e  L's mean, L's variances / (H spp / L spp)    (the low-spp data weighted as at high spp)

If c lands on a and e on b, the move from a to b is the weights' (1 / (var_p + sigma_model^2) shifts from the
noise to the model's misfit as the noise falls), and the low-spp data already hold the high-spp answer.

    python benchmarks/weights_drift.py [SCENE.xml] [--max-spp 2048] [--resolution WxH] [--cache-dir DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from phongval import pipeline  # noqa: E402
from phongval.pipeline import spp_auto
from phongval.reference import Reference, combine_references


def parts(scene, config, max_spp: int) -> tuple[list[Reference], str]:
    """The --spp auto parts up to max_spp, in auto_reference's layout (AUTO_BATCHES batches each, seeds after),
    and the reference's integrator."""
    out, integrator = [], None
    while not out or sum(int(r.meta["spp"]) for r in out) < max_spp:
        spp = pipeline.AUTO_START_SPP if not out else sum(int(r.meta["spp"]) for r in out)
        opts = dataclasses.replace(config.reference, spp=spp, batches=spp_auto.AUTO_BATCHES,
                                   seed=config.reference.seed + spp_auto.AUTO_BATCHES * len(out))
        ref, integrator = pipeline.reference_for(scene, opts)
        out.append(ref)
    return out, integrator


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default=os.path.join(ROOT, "reference_scenes", "plastic_and_clay_room.xml"))
    ap.add_argument("--max-spp", type=int, default=2048)
    ap.add_argument("--resolution", default=None)
    ap.add_argument("--cache-dir", default=None)
    args = ap.parse_args(argv)
    res = tuple(int(x) for x in args.resolution.lower().split("x")) if args.resolution else None
    config = pipeline.ValidateConfig(scene=pipeline.SceneOptions(resolution=res),
                                     reference=pipeline.ReferenceOptions(spp="auto", cache_dir=args.cache_dir),
                                     fit=pipeline.FitOptions(posterior=False))
    scene = pipeline.load(args.scene, config.scene)
    ps, integrator = parts(scene, config, args.max_spp)
    low, high = combine_references(ps[:1]), combine_references(ps)
    ratio = int(high.meta["spp"]) / int(low.meta["spp"])
    cases = {"a": low, "b": high,
             "c": Reference(high.mean, high.variance * ratio, dict(high.meta, spp=low.meta["spp"])),
             "d": Reference(low.mean, high.variance * ratio, dict(low.meta)),
             "e": Reference(low.mean, low.variance / ratio, dict(low.meta, spp=high.meta["spp"]))}
    print(f"{os.path.basename(args.scene)}: L = {low.meta['spp']} spp, H = {high.meta['spp']} spp")
    print("| case | material | K_D (g) | K_S (g) | n | sigma_model | weights |")
    print("|---|---|---|---|---|---|---|")
    for case, ref in cases.items():
        run = pipeline.fit_scene(scene, ref, integrator, config, family=False)
        for name, f in run.fits.items():
            p = f.params
            n = "-" if p.n is None else f"{p.n:.4g}"
            print(f"| {case} | {name} | {p.k_d[1]:.4f} | {p.k_s[1]:.4f} | {n} | {p.sigma_model:.4f} | "
                  f"{f.diagnostics['weights']['variance']} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
