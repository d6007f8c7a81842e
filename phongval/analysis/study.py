"""Error against run time: what Phong buys in time, and what it costs in accuracy, against path tracing.

(a) the reference's own error against a high-spp ("converged") reference as spp grows, with its time: log-log,
    with the fitted slope (about -1 for the MSE of unbiased Monte Carlo);
(b) the caster at supersampling k = 1, 2, 4, 8 with the fitted Phong parameters: time and error against the
    converged reference (the error stops falling where the model error dominates);
(c) the equal-time crossover: the spp at which the reference's MSE drops below the fitted Phong image's, from the
    fitted MSE ~ C / spp, and how long that render takes (time ~ t0 + t1 spp);
(d) fit accuracy against fit time: the optimum's -log L gap for global budgets, and the posterior's 68% width of
    log10 n for chain lengths.
Errors are over all pixels the fitted materials cover fully, for the materials fitted.
"""

from __future__ import annotations

import time

import numpy as np

from ..caster.basis import compute_basis
from ..caster.raycast import RayCaster
from ..caster.render import render
from ..errors import PhongvalError
from ..fitting.config import FitConfig
from ..fitting.data import material_data
from ..fitting.fit import fit_material
from ..reference.render import render_reference

CONVERGED_SPP = 4096  # the converged reference Mitsuba's error is measured against
SPPS = (4, 8, 16, 32, 64, 128, 256)


SUPERSAMPLES = (1, 2, 4, 8)


def _mse(a, b, mask):
    return float(np.mean((a[mask] - b[mask]) ** 2))


def _fit_all(scene, basis, conv, integrator: str) -> tuple[dict, dict, dict, np.ndarray]:
    """Optimum-only fits of every fittable material to the converged reference: (fits {name: (FitResult, seconds,
    MaterialData)}, fitted PhongParams {name}, not fitted {name: reason}, the (H, W) mask of their pixels)."""
    fits, params, skipped = {}, {}, {}
    mask = np.zeros(basis.shape, bool)
    for m in scene.materials:
        if not m.fittable:
            continue
        try:
            data = material_data(scene, basis, conv, m.name, integrator)
        except PhongvalError as exc:  # a material with no usable pixels is left out of the study, and says why
            skipped[m.name] = str(exc)
            continue
        t0 = time.perf_counter()
        f = fit_material(data, FitConfig(posterior=False))
        fits[m.name] = (f, time.perf_counter() - t0, data)
        params[m.name] = f.params.to_phong_params(k_e=m.phong.k_e)
        flat = np.zeros(basis.shape[0] * basis.shape[1], bool)
        flat[data.pixels] = True
        mask |= flat.reshape(basis.shape)
    if not fits:
        raise PhongvalError(f"{scene.path}: no fittable material with fully covered pixels; nothing to study")
    return fits, params, skipped, mask


def _reference_rows(scene, integrator, conv, mask, spps, variant, tick) -> tuple[list, dict]:
    """(a) the reference as spp grows (fresh renders, no cache, seeds apart from the converged one), with the fitted
    laws MSE ~ C / spp (slope fixed at -1, the unbiased-estimator law) and time ~ t0 + t1 spp."""
    rows = []
    for i, spp in enumerate(spps):
        t0 = time.perf_counter()
        r = render_reference(scene, integrator, spp=spp, batches=2, seed=100 * i, variant=variant, cache=None)
        rows.append({"spp": spp, "seconds": time.perf_counter() - t0, "mse": _mse(r.mean, conv.mean, mask)})
        tick()
    x = np.log([r["spp"] for r in rows])
    y = np.log([max(r["mse"], 1e-300) for r in rows])
    slope, intercept = np.polyfit(x, y, 1)
    t1, t0_ = np.polyfit([r["spp"] for r in rows], [r["seconds"] for r in rows], 1)
    return rows, {"slope": float(slope), "intercept": float(intercept), "C": float(np.exp(np.mean(y + x))),
                  "time_per_spp_s": float(t1), "time_offset_s": float(t0_)}


def _caster_rows(scene, params, basis, conv, mask, supersamples, unit: bool, tick) -> list:
    """(b) the caster at k = 1, 2, 4, 8 with the fitted parameters: time (warm) and MSE."""
    caster = RayCaster(scene)
    rows = []
    for k in supersamples:
        render(scene, "lit", params=params, supersample=k, caster=caster)  # warm
        t0 = time.perf_counter()
        img = render(scene, "lit", params=params, supersample=k, caster=caster)
        dt = time.perf_counter() - t0
        if unit:  # the fit's ambient basis is 1: K_A is an indirect radiance
            img = img + sum(np.asarray(params[n].k_a) * basis.coverage[scene.material_index(n)][..., None]
                            for n in params)
        rows.append({"supersample": k, "seconds": dt, "mse": _mse(img, conv.mean, mask)})
        tick()
    return rows


def _budget_rows(f0, data) -> tuple[list, list]:
    """(d) fit accuracy against fit time: the optimum's -log L gap for global budgets, and the posterior's 68%
    width for chain lengths."""
    best = f0.chi2["neg_loglike"]
    opt_rows = []
    for evals in (10, 20, 50, 100, 150, 300):
        t0 = time.perf_counter()
        f = fit_material(data, FitConfig(posterior=False, global_evals=evals, starts=1))
        opt_rows.append({"global_evals": evals, "seconds": time.perf_counter() - t0,
                         "neg_loglike_gap": float(f.chi2["neg_loglike"] - best),
                         "evaluations": f.timings["evaluations"]})
    post_rows = []
    for steps in (250, 500, 1000, 2000):
        t0 = time.perf_counter()
        f = fit_material(data, FitConfig(min_steps=steps, max_steps=steps))
        p = f.posterior.get("log10_n") or f.posterior.get("k_d.g")
        post_rows.append({"steps": steps, "seconds": time.perf_counter() - t0, "ess": f.diagnostics["ess"],
                          "parameter": "log10_n" if "log10_n" in f.posterior else "k_d.g",
                          "ci68_width": float(p["ci68"][1] - p["ci68"][0])})
    return opt_rows, post_rows


def study_time(scene, integrator: str, converged_spp: int = CONVERGED_SPP, spps=SPPS, supersamples=SUPERSAMPLES,
               variant: str | None = None, cache=None, progress=None) -> dict:
    """Run the study on a loaded scene; returns a JSON-ready dict (see the module docstring)."""
    conv = render_reference(scene, integrator, spp=converged_spp, batches=16, seed=10_000, variant=variant,
                            cache=cache)
    basis = compute_basis(scene, supersample=4)
    fits, params, skipped, mask = _fit_all(scene, basis, conv, integrator)
    unit = {f.ambient_kind for f, _, _ in fits.values()} == {"unit"}
    steps = {"done": 0}

    def tick():
        steps["done"] += 1
        if progress:
            progress(steps["done"], len(spps) + len(supersamples))

    ref_rows, law = _reference_rows(scene, integrator, conv, mask, spps, variant, tick)
    cas_rows = _caster_rows(scene, params, basis, conv, mask, supersamples, unit, tick)
    # (c) the equal-error crossover
    best_k = min(cas_rows, key=lambda r: r["mse"])
    phong_mse = best_k["mse"]
    crossover_spp = law["C"] / phong_mse if phong_mse > 0 else float("inf")
    crossover = {"phong_mse": phong_mse, "reference_mse_law": f"MSE = {law['C']:.4g} / spp",
                 "spp": crossover_spp, "seconds": float(law["time_offset_s"] + law["time_per_spp_s"] * crossover_spp),
                 "phong_seconds": best_k["seconds"], "phong_supersample": best_k["supersample"]}
    # (d) on a material whose model has the highlight (else the first)
    with_s = [n for n, (f, _, _) in fits.items() if "S" in f.model]
    name = with_s[0] if with_s else next(iter(fits))
    opt_rows, post_rows = _budget_rows(fits[name][0], fits[name][2])
    return {"scene": scene.path, "integrator": integrator, "converged_spp": converged_spp,
            "pixels": int(mask.sum()), "materials": list(fits), "not_fitted": skipped, "reference": ref_rows,
            "reference_fit": law, "caster": cas_rows, "crossover": crossover, "optimizer": opt_rows,
            "posterior": post_rows, "fit_material": name}


def study_markdown(st: dict, label: str) -> list[str]:
    """study.md's lines: the reference and caster tables, the crossover and the fit budget."""
    lines = [f"# Error against run time: {label} ({st['integrator']})", "", "![study](study.png)", "",
             "| Mitsuba spp | seconds | MSE |", "|---|---|---|"]
    lines += [f"| {r['spp']} | {r['seconds']:.3f} | {r['mse']:.4g} |" for r in st["reference"]]
    lines += ["", f"Fitted slope of log MSE against log spp: {st['reference_fit']['slope']:.3f}", "",
              "| caster k | seconds | MSE |", "|---|---|---|"]
    lines += [f"| {r['supersample']} | {r['seconds']:.4f} | {r['mse']:.4g} |" for r in st["caster"]]
    c = st["crossover"]
    lines += ["", f"Equal-error crossover: Mitsuba needs {c['spp']:.0f} spp ({c['seconds']:.3f} s) to reach the Phong "
              f"fit's MSE {c['phong_mse']:.4g}, which the caster renders in {c['phong_seconds']:.4f} s (k = "
              f"{c['phong_supersample']}).", "", f"Fit budget, material {st['fit_material']}:", "",
              "| global evaluations | fit seconds | -log L gap |", "|---|---|---|"]
    lines += [f"| {r['global_evals']} | {r['seconds']:.3f} | {r['neg_loglike_gap']:.3g} |" for r in st["optimizer"]]
    lines += ["", "| posterior steps | seconds | ESS | 68% width |", "|---|---|---|---|"]
    lines += [f"| {r['steps']} | {r['seconds']:.2f} | {r['ess']:.0f} | {r['ci68_width']:.4g} |" for r in st["posterior"]]
    for name, why in st.get("not_fitted", {}).items():
        lines.append(f"\n{name}: not in the study: {why}")
    return lines
