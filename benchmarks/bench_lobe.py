"""BSDF-space benchmark: the intrinsic fit of every model to bundled materials, and the Walter conversions.

Per material (Mitsuba's own BSDF from the bundled scenes): the tabulation (Mitsuba's bsdf.eval on the fit's
quadrature) and each model's intrinsic fit (variable projection), medians and [min, max] over --repeat runs after a
warm-up, and their sum per material and model against the 1 s target of issue 15. Baseline, measured in the same
run on the same table: a plain all-parameter nlopt fit of the classic model (LN_BOBYQA over K_D, K_S per channel
and log10 n, started from the material's BSDF-derived Phong values), with its loss against the projected optimum.

    PYTHONPATH=$PWD python benchmarks/bench_lobe.py [--repeat 5]
    PYTHONPATH=$PWD python benchmarks/bench_lobe.py --conversions [--max-theta 80]   # alpha sweeps, Ngan's ranking
    PYTHONPATH=$PWD python benchmarks/bench_lobe.py --figures /tmp/lobe_figures     # the PNGs of each material
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from phongval import bsdf as L  # noqa: E402
from phongval.plots import albedo as plots_albedo  # noqa: E402
from phongval.plots import halfdiff as plots_halfdiff  # noqa: E402
from phongval.plots import lobes as plots_lobes  # noqa: E402
from phongval.scene import load_scene

MATERIALS = (  # (scene, material)
    ("plastic_and_clay_room.xml", "clay"),
    ("plastic_and_clay_room.xml", "blue_plastic"),
    ("roughconductor_directional.xml", "gold"),
    ("principled_point.xml", "principled"),
)
TARGET_S = 1.0  # issue 15: at most 1 s per material and model


def timed(fn, repeat: int) -> tuple[float, float, float, object]:
    """(median, min, max) wall seconds of `repeat` calls after one warm-up call, and the last result."""
    out = fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), float(np.min(ts)), float(np.max(ts)), out


def plain_nlopt_fit(table: L.BsdfTable, start: L.PhongLobe, maxeval: int = 4000) -> tuple[float, int]:
    """(loss, evaluations) of LN_BOBYQA over all 7 parameters of the classic model on the same table."""
    import nlopt

    q = table.quadrature
    count = [0]

    def loss(x, grad):
        count[0] += 1
        lobe = L.PhongLobe(k_d=x[0:3], k_s=x[3:6], shininess=10.0 ** x[6])
        r = lobe(q.v, q.l) - table.values
        return float(np.einsum("n,nc,nc->", q.w, r, r))

    x0 = np.concatenate([start.k_d, start.k_s, [math.log10(max(start.shininess, 0.1))]])
    opt = nlopt.opt(nlopt.LN_BOBYQA, 7)
    opt.set_lower_bounds([0.0] * 6 + [-1.0])
    opt.set_upper_bounds([1e3] * 6 + [6.0])
    opt.set_min_objective(loss)
    opt.set_xtol_rel(1e-8)
    opt.set_maxeval(maxeval)
    x = opt.optimize(np.clip(x0, opt.get_lower_bounds(), opt.get_upper_bounds()))
    return loss(x, None), count[0]


def bench_fits(repeat: int) -> None:
    print(f"medians of {repeat} runs after a warm-up, [min, max]; target {TARGET_S:.1f} s per material and model")
    print("| material | plugin | tabulate (s) | model | fit (s) | tabulate + fit (s) | evaluations | n | rel RMS | "
          "grazing rel RMS | non-grazing rel RMS |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    baselines = []
    for scene_name, mat in MATERIALS:
        path = os.path.join(ROOT, "reference_scenes", scene_name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            start = {m.name: m for m in load_scene(path).materials}[mat].phong
        bsdf = L.physical_bsdf(path, mat)
        quad = L.fit_quadrature()
        tm, tlo, thi, table = timed(lambda: L.tabulate(bsdf, quad), repeat)
        for model in L.MODELS:
            fm, flo, fhi, fit = timed(lambda: L.intrinsic_fit(table, model), repeat)
            worst = max(worst, tm + fm)
            print(f"| {mat} | {bsdf.plugin} | {tm:.3f} [{tlo:.3f}, {thi:.3f}] | {model} | {fm:.3f} [{flo:.3f}, "
                  f"{fhi:.3f}] | {tm + fm:.3f} | {fit.evaluations} | {fit.shininess:.4g} | {fit.relative_rms:.3f} | "
                  f"{fit.grazing_relative_rms:.3f} | {fit.nongrazing_relative_rms:.3f} |")
            if model == "phong":
                proj, proj_time = fit, fm
        t0 = time.perf_counter()
        base_loss, base_evals = plain_nlopt_fit(table, L.phong_lobe_from_params(start))
        baselines.append((mat, time.perf_counter() - t0, base_evals, base_loss, proj.loss, proj_time))
    print(f"\nslowest material and model: {worst:.3f} s (target {TARGET_S:.1f} s)")
    print("\nbaseline, same run and table, classic model: plain LN_BOBYQA over all 7 parameters (one run) against "
          "variable projection (median above)")
    print("| material | plain nlopt (s) | its evaluations | its loss / projected loss | ratio of times |")
    print("|---|---|---|---|---|")
    for mat, tb, eb, lb, lp, tp in baselines:
        ratio = lb / lp if lp > 0 else float("nan")
        print(f"| {mat} | {tb:.2f} | {eb} | {ratio:.6f} | {tb / tp:.1f}x |")


def bench_conversions(tolerance: float, max_theta: float) -> None:
    print(f"fits over both directions within {max_theta:g} degrees of the normal")
    for material in ("roughconductor", "roughplastic"):
        for dist in ("beckmann", "ggx"):
            t = time.perf_counter()
            r = L.roughness_conversion(material, dist, models=("blinn", "phong", "normalized", "phong_schlick"),
                                       tolerance=tolerance, max_theta_deg=max_theta)
            print(f"\n{material}, {dist} ({time.perf_counter() - t:.1f} s); predicted n: blinn 2/alpha^2 - 2 "
                  f"(Walter et al. 2007), phong a quarter of it (mirror-lobe form)")
            print(r.table())
            print(f"relation within {tolerance:.0%}: " + ", ".join(
                f"{m}: alpha {h[0]:g}..{h[1]:g}" if h else f"{m}: nowhere" for m, h in r.holds.items()
                if m in ("blinn", "phong")))
            half = [i for i, a in enumerate(r.alphas) if r.relative_rms["blinn"][i] < r.relative_rms["phong"][i]]
            inner = [i for i, a in enumerate(r.alphas)
                     if r.nongrazing_relative_rms["blinn"][i] < r.nongrazing_relative_rms["phong"][i]]
            print(f"Ngan's ranking (blinn below phong in rel RMS) holds at {len(half)} of {len(r.alphas)} alphas; "
                  f"over the non-grazing pairs (both within 70 deg) at {len(inner)}: "
                  + ", ".join(f"{a:g}: blinn {r.nongrazing_relative_rms['blinn'][i]:.3f} phong "
                              f"{r.nongrazing_relative_rms['phong'][i]:.3f}" for i, a in enumerate(r.alphas)))


def write_figures(out: str) -> None:
    """The seed's lobe table, the white furnace and the (theta_h, theta_d) residual of each bench material's
    intrinsic classic Phong, as PNGs in `out`."""
    os.makedirs(out, exist_ok=True)
    for scene_name, mat in MATERIALS:
        bsdf = L.physical_bsdf(os.path.join(ROOT, "reference_scenes", scene_name), mat)
        fit = L.intrinsic_fit(bsdf, "phong")
        sl = L.lobe_slices(bsdf, fit.lobe, ambient=0.0)
        plots_lobes.plot_lobe_slices(sl, os.path.join(out, f"{mat}_lobes.png"),
                           title=f"{mat} ({bsdf.plugin}) and its intrinsic classic Phong")
        plots_albedo.plot_albedo([L.directional_albedo(bsdf, name=bsdf.plugin),
                       L.directional_albedo(fit.lobe, name="intrinsic phong")],
                      os.path.join(out, f"{mat}_albedo.png"), title=f"{mat}: white furnace")
        plots_halfdiff.plot_halfdiff_residual(L.halfdiff_residual(bsdf, fit.lobe), os.path.join(out, f"{mat}_halfdiff.png"),
                                 title=f"{mat}: intrinsic phong - {bsdf.plugin}")
        print(f"{mat}: n = {fit.shininess:.4g}, rel RMS {fit.relative_rms:.3f}; figures in {out}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--conversions", action="store_true", help="print the alpha sweeps instead of timings")
    ap.add_argument("--tolerance", type=float, default=0.1)
    ap.add_argument("--max-theta", type=float, default=90.0, help="conversions: fit within this angle only")
    ap.add_argument("--figures", metavar="DIR", help="write each material's lobe, albedo and residual PNGs to DIR")
    args = ap.parse_args(argv)
    if args.figures:
        write_figures(args.figures)
    elif args.conversions:
        bench_conversions(args.tolerance, args.max_theta)
    else:
        bench_fits(args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
