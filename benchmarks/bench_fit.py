"""Fitting benchmark: one material at 256x256 (rough plastic under a spot, Mitsuba direct reference, 256 spp).

Times, medians of --repeat runs: phongval's optimum (sufficient statistics + variable projection, the chosen model
D+S alone and the full four-model choice), (i) a plain all-parameter nlopt fit (LN_BOBYQA over K_D, K_S per
channel, log10 n, log10 sigma_model) that re-shades the material's pixels from the caster's per-sample basis at
every evaluation, (ii) lmfit (least_squares) on the same weighted residuals with sigma_model fixed at phongval's
optimum, and the posterior: effective samples and its wall time.

    bash tools/env.sh python benchmarks/bench_fit.py
    bash tools/env.sh python benchmarks/bench_fit.py --invariants-only   # the invariants' share of a fit

Targets (issue 4): the optimum at least 100x faster than (i); at least 1000 effective samples in at most 5 s.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.timing import median_time  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--invariants-only", action="store_true",
                    help="only the cost of the fit's invariants against the fit itself (issue 12 item 2)")
    args = ap.parse_args(argv)

    import lmfit
    import nlopt

    from phongval import fitting as F
    from phongval.caster import compute_basis
    from phongval.reference import ReferenceCache, render_reference
    from phongval.scene import load_scene

    scene = load_scene(os.path.join(os.path.dirname(HERE), "reference_scenes", "roughplastic_sphere_spot.xml"),
                       resolution=(args.size, args.size))
    ref = render_reference(scene, "direct", spp=256, batches=16, cache=ReferenceCache())
    basis = compute_basis(scene, supersample=2)
    data = F.material_data(scene, basis, ref, "blue_plastic", "direct")
    print(f"{args.size}x{args.size}, material blue_plastic: {data.n_pixels} pixels, {len(data.spix)} specular "
          f"samples; medians of {args.repeat}")

    cfg = F.FitConfig(posterior=False)
    invariant_costs(F, data, args.repeat)
    if args.invariants_only:
        return 0
    t_stats = median_time(lambda: F.sufficient_stats(data), args.repeat)
    stats = F.sufficient_stats(data)
    r = F.fit_material(data, cfg)
    scale = float(np.sqrt(np.mean(data.y ** 2)))
    noise = float(np.sqrt(np.median(data.var)))
    bounds = (max(1e-6 * scale, F.SIGMA_MODEL_FLOOR * noise), 10 * scale)

    def one_model():
        prob = F.ProfileLikelihood(stats, ("D", "S"), bounds)
        return F.profile_optimum(prob, cfg), prob.evals

    t_one = median_time(one_model, args.repeat)
    opt, evals = one_model()
    u, nll = opt.u, opt.neg_loglike
    t_all = median_time(lambda: F.fit_material(data, cfg), args.repeat)

    # (i) plain all-parameter nlopt fit, re-shading the pixels at every evaluation
    varq = F.quantize_variance(data.var)
    counter = {"n": 0}

    def neg_loglike(x):
        counter["n"] += 1
        S = data.specular(10 ** x[6])
        model = x[:3] * data.D + x[3:6] * S
        var = varq + 10 ** (2 * x[7])
        return 0.5 * float(np.sum((data.y - model) ** 2 / var + np.log(var)))

    start = np.concatenate([np.full(3, 0.1), np.full(3, 0.15), [1.3], [math.log10(bounds[0] * 10)]])

    def bobyqa(objective):
        """A plain LN_BOBYQA fit of all 8 parameters from `start`: (x, -log L, evaluations)."""
        counter["n"] = 0
        opt = nlopt.opt(nlopt.LN_BOBYQA, 8)
        opt.set_lower_bounds([0] * 6 + [-1, math.log10(bounds[0])])
        opt.set_upper_bounds([10] * 6 + [6, math.log10(bounds[1])])
        opt.set_min_objective(lambda x, g: objective(x))
        opt.set_ftol_rel(1e-12)
        opt.set_maxeval(50000)
        x = opt.optimize(start)
        return x, opt.last_optimum_value(), counter["n"]

    def plain():
        return bobyqa(neg_loglike)

    t_plain = median_time(plain, max(1, args.repeat // 2))
    x_plain, nll_plain, evals_plain = plain()

    # (i-a) the literal baseline: a plain nlopt fit that renders the Phong image with phongval's renderer at every
    # evaluation (what a user without the basis would do); fewer repeats, it is slow
    from phongval.caster import RayCaster, render
    from phongval.scene import PhongParams

    caster = RayCaster(scene)
    pix = data.pixels

    def neg_loglike_render(x):
        counter["n"] += 1
        p = {"blue_plastic": PhongParams(k_d=x[:3], k_s=x[3:6], shininess=10 ** x[6])}
        img = render(scene, "lit", params=p, supersample=2, caster=caster).reshape(-1, 3)[pix]
        var = varq + 10 ** (2 * x[7])
        return 0.5 * float(np.sum((data.y - img) ** 2 / var + np.log(var)))

    def plain_render():
        return bobyqa(neg_loglike_render)

    t_plain_render = median_time(plain_render, 1)
    _, nll_render, evals_render = plain_render()

    # (ii) lmfit least squares on the weighted residuals, sigma_model fixed at phongval's optimum
    w = 1 / np.sqrt(varq + r.params.sigma_model ** 2)
    params = lmfit.Parameters()
    for i, c in enumerate("rgb"):
        params.add(f"kd_{c}", value=0.1, min=0)
        params.add(f"ks_{c}", value=0.15, min=0)
    params.add("log10_n", value=1.3, min=-1, max=6)

    def resid(p):
        kd = np.array([p[f"kd_{c}"].value for c in "rgb"])
        ks = np.array([p[f"ks_{c}"].value for c in "rgb"])
        return ((data.y - kd * data.D - ks * data.specular(10 ** p["log10_n"].value)) * w).ravel()

    t_lmfit = median_time(lambda: lmfit.minimize(resid, params, method="least_squares"), max(1, args.repeat // 2))
    res_lm = lmfit.minimize(resid, params, method="least_squares")

    # posterior, and one call of its log density for a half-ensemble (16 walkers of the D+S model) at the optimum
    rp = F.fit_material(data, F.FitConfig())
    t_post = rp.timings["posterior_s"]
    d = rp.diagnostics
    lp = F.LogPosterior(F.ProfileLikelihood(stats, ("D", "S"), bounds))
    p = rp.params
    x0 = np.concatenate([p.k_d, p.k_s, [np.log10(p.n or 1.0), np.log10(p.sigma_model)]])
    walkers = x0 * (1 + 1e-3 * np.random.default_rng(0).standard_normal((16, len(x0))))
    assert np.all(np.isfinite(lp(walkers))), "the timed walkers must lie inside the prior box"
    t_lp = median_time(lambda: lp(walkers), max(20, args.repeat))

    print(f"{'what':58s} {'s':>9s} {'evals':>7s} {'(i-a)/x':>8s} {'(i-b)/x':>8s}")
    rows = [("phongval sufficient statistics (once per material)", t_stats, None),
            ("phongval optimum, model D+S (statistics built)", t_one, evals),
            ("phongval optimum + model choice (4 models, with statistics)", t_all, r.timings["evaluations"]),
            ("(i-a) plain nlopt LN_BOBYQA, re-rendering the image", t_plain_render, evals_render),
            ("(i-b) plain nlopt LN_BOBYQA, re-shading the cached basis", t_plain, evals_plain),
            ("(ii) lmfit least_squares, 7 parameters, re-shading", t_lmfit, res_lm.nfev)]
    for name, t, n in rows:
        print(f"{name:58s} {t:9.4f} {n if n is not None else '':>7} {t_plain_render / t:8.1f} {t_plain / t:8.1f}")
    print(f"optimum agreement: -logL phongval {nll:.6f}, plain {nll_plain:.6f}; n phongval {10 ** u:.5f}, "
          f"plain {10 ** x_plain[6]:.5f}, lmfit {10 ** res_lm.params['log10_n'].value:.5f}")
    print(f"posterior: {d['steps']} steps x {d['walkers']} walkers, tau_max {d['tau_max']:.1f}, ESS {d['ess']:.0f}, "
          f"R-hat {d['rhat_max']:.3f}, acceptance {d['acceptance_fraction']:.2f}, {t_post:.2f} s "
          f"({d['ess'] / t_post:.0f} effective samples/s); log density of 16 walkers: {1e6 * t_lp:.0f} us per call")
    # which global stage: each algorithm gets the same 300-evaluation budget on the profile (log10 n, log10 sigma),
    # then one LN_BOBYQA polish from its best point; reported: evaluations and the gap to the best -log L found
    print("global stage on the profile likelihood (300 evaluations, then one LN_BOBYQA polish):")
    results = {}
    for alg in ("GN_DIRECT_L", "GN_CRS2_LM", "GN_ESCH", "GN_ISRES", "GN_MLSL_LDS"):
        prob = F.ProfileLikelihood(stats, ("D", "S"), bounds)
        lo, hi = [math.log10(F.N_MIN), prob.v_lo], [math.log10(F.N_MAX), prob.v_hi]
        best = [np.inf, None]

        def f(x, g, prob=prob, best=best):
            val = prob.neg_loglike(x[0], x[1])
            if val < best[0]:
                best[0], best[1] = val, list(x)
            return val

        opt = nlopt.opt(getattr(nlopt, alg), 2)
        if alg == "GN_MLSL_LDS":
            loc = nlopt.opt(nlopt.LN_BOBYQA, 2)
            loc.set_xtol_abs(1e-8)
            opt.set_local_optimizer(loc)
        opt.set_lower_bounds(lo)
        opt.set_upper_bounds(hi)
        opt.set_min_objective(f)
        opt.set_maxeval(300)
        opt.set_population(0)
        try:
            opt.optimize([0.5 * (a + b) for a, b in zip(lo, hi)])
        except (nlopt.RoundoffLimited, RuntimeError):
            pass
        pol = nlopt.opt(nlopt.LN_BOBYQA, 2)
        pol.set_lower_bounds(lo)
        pol.set_upper_bounds(hi)
        pol.set_min_objective(f)
        pol.set_xtol_abs(1e-10)
        pol.set_maxeval(400)
        try:
            pol.optimize(best[1])
        except (nlopt.RoundoffLimited, RuntimeError):
            pass
        results[alg] = (best[0], prob.evals)
    top = min(v[0] for v in results.values())
    for alg, (val, n) in results.items():
        print(f"  {alg:12s} evaluations {n:5d}   -logL - best = {val - top:.2e}")
    print(f"-logL of the re-rendering fit: {nll_render:.6f}")
    print(f"RATIO (i-a) / phongval optimum = {t_plain_render / t_one:.0f}x, with the statistics "
          f"{t_plain_render / (t_one + t_stats):.0f}x; (i-b) / optimum = {t_plain / t_one:.0f}x, with the statistics "
          f"{t_plain / (t_one + t_stats):.0f}x (target >= 100); posterior {'meets' if d['ess'] >= 1000 and t_post <= 5 else 'MISSES'} "
          f">= 1000 ESS in <= 5 s")
    return 0


def invariant_costs(F, data, repeat: int) -> None:
    """The invariants' time (timings['invariants_s']: Gram entries and chi-square against pixel sums, -log L at the
    starting values, nlopt codes) against the whole fit measured in the same runs, with and without the
    posterior; medians and ranges over `repeat` fits after a warm-up (target: <= 5%)."""
    for label, cfg in (("optimum only", F.FitConfig(posterior=False)), ("with posterior", F.FitConfig())):
        F.fit_material(data, cfg)  # warm-up (JIT, ArviZ import)
        inv, whole = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            r = F.fit_material(data, cfg)
            whole.append(time.perf_counter() - t0)
            inv.append(r.timings["invariants_s"])
        ratio = np.array(inv) / np.array(whole)
        print(f"invariants, fit {label}: {1e3 * np.median(inv):.2f} ms (range {1e3 * min(inv):.2f}-"
              f"{1e3 * max(inv):.2f}) of a {np.median(whole):.3f} s fit (range {min(whole):.3f}-{max(whole):.3f}): "
              f"RATIO {100 * np.median(ratio):.2f}% (range {100 * ratio.min():.2f}-{100 * ratio.max():.2f}%)")


if __name__ == "__main__":
    sys.exit(main())
