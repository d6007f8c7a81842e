"""`--spp auto`: the reference rendered in doublings, and the rule that stops them."""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from typing import Sequence

import numpy as np

from .. import clock
from ..analysis.spp import WIDTH_PARAMS, optimum_values, posterior_widths
from ..caster.raycast import RayCaster
from ..errors import PhongvalError
from ..fitting.fit import FitResult
from ..fitting.posterior import laplace_widths
from ..reference.image import Reference, combine_references
from ..reference.textures import texture_evaluator
from ..scene.model import Scene
from .options import AUTO_START_SPP, Progress, ValidateConfig
from .results import FitRun
from .stages import caster_basis, fit_scene, reference_for

log = logging.getLogger("phongval")


AUTO_BATCHES = 8  # batches of each doubling's new reference (its own noise estimate)


AUTO_NOISE_SHARE = 0.10  # a material is settled when the noise explains under this share of the residual variance


AUTO_WIDTH_CHANGE = 0.10  # ... or when its 68% widths moved by less than this fraction over the last doubling


AUTO_DRIFT = 1.0  # ... and, either way, its optimum moved by less than this many of its 68% widths (the drift guard)


AUTO_DRIFT_WINDOW = 2  # ... over each of this many last doublings; the width rule needs them all (one small move


# can be chance: conductor_copper_directional's n moved 2.9, 0.15, 3.4 widths over its doublings from 64 spp)
AUTO_PRECISION = 0.003  # ... or when every 68% width is under this fraction of its value (K_D = rho/pi within 0.5%


# at over 3 sd: a noise-limited material known to that precision cannot change its answer by more samples)


def fit_widths(f: FitResult) -> dict[str, float]:
    """The 68% widths of K_D, K_S (green) and n where the fit has them: the posterior's, else the Laplace
    approximation's at the optimum (2 sd; n's through its log10, 2 sd n ln 10), which --spp auto's intermediate
    doublings use instead of a posterior of their own."""
    if f.posterior:
        return posterior_widths(f)
    try:
        lap = laplace_widths(f)
    except PhongvalError:
        return {}
    if lap.get("sd") is None:
        return {}
    sd = dict(zip(lap["names"], lap["sd"]))
    out = {k: 2.0 * sd[k] for k in WIDTH_PARAMS if k in sd}
    if "log10_n" in sd and f.params.n:
        out["n"] = 2.0 * sd["log10_n"] * f.params.n * math.log(10.0)
    return out


def optimum_drift(f: FitResult, before: FitResult) -> float:
    """The largest move of the optimum's K_D, K_S and n over the last doubling, in units of its 68% width now, or
    of AUTO_PRECISION of its value where that is larger: a move far below the precision the precision rule asks
    (a Phong-exact floor's K_D moving 2e-5 of its value, twice its 1e-5-wide interval) cannot change the answer."""
    now, then, widths = optimum_values(f), optimum_values(before), fit_widths(f)
    scale = {k: max(w, AUTO_PRECISION * abs(now.get(k, 0.0))) for k, w in widths.items()}
    moves = [abs(now[k] - then[k]) / scale[k] if scale[k] > 0 else float("inf")
             for k in widths if k in now and k in then]
    return max(moves, default=0.0)


def settled(f: FitResult, history: Sequence[FitResult] = ()) -> str | None:
    """Why one more doubling of spp would not change this material's fit, or None when it might: the noise is
    under AUTO_NOISE_SHARE of the fit's information on each of K_D, K_S and n (fitting.noise_shares: the share of
    var_p in var_p + sigma_model^2, weighted by the pixels that fix that parameter), or every 68% width
    moved by less than AUTO_WIDTH_CHANGE since the last doubling (the widths no longer follow the noise) with
    AUTO_DRIFT_WINDOW doublings behind it; and in either case the optimum moved by less than AUTO_DRIFT of its 68%
    widths over each of the last AUTO_DRIFT_WINDOW doublings it has (the drift guard: the widths can settle while
    the optimum still moves with the noise's share of the weights). A material whose every 68% width is under
    AUTO_PRECISION of its value is settled as well: a noise-limited one (Phong exact) is then known to the
    precision its K_D = rho/pi check asks, and would otherwise take the run to the cap.
    history: this material's fits at the earlier doublings, oldest first."""
    chain = [*history, f][-(AUTO_DRIFT_WINDOW + 1):]
    drift = max((optimum_drift(b, a) for a, b in zip(chain, chain[1:])), default=0.0)
    if drift >= AUTO_DRIFT:
        return None
    now, values = fit_widths(f), optimum_values(f)
    shares = {k: v for k, v in (f.chi2.get("noise_share") or {}).items() if k in now}
    if shares and max(shares.values()) < AUTO_NOISE_SHARE:
        return ("noise " + ", ".join(f"{k.split('.')[0].upper()} {100 * v:.2g}%" for k, v in shares.items())
                + " of the fit's information")
    rel = {k: w / abs(values[k]) if values.get(k) else math.inf for k, w in now.items()}
    if rel and max(rel.values()) < AUTO_PRECISION:
        return ("68% widths " + ", ".join(f"{k.split('.')[0].upper()} {100 * r:.2g}%" for k, r in rel.items())
                + f" of the values, under {100 * AUTO_PRECISION:g}%")
    if len(chain) <= AUTO_DRIFT_WINDOW:
        return None
    then = fit_widths(chain[-2])
    if not now or set(now) != set(then):
        return None
    moved = max(abs(now[k] - then[k]) / then[k] if then[k] > 0 else float("inf") for k in now)
    return (f"68% widths moved {100 * moved:.1f}% over the last doubling and the optimum at most {drift:.2f}"
            f" widths over each of the last {AUTO_DRIFT_WINDOW}"
            if moved < AUTO_WIDTH_CHANGE else None)


def auto_reference(scene: Scene, config: ValidateConfig, exclude: np.ndarray | None = None,
                   progress: Progress | None = None, centres=None) -> tuple[Reference, str, FitRun, dict]:
    """`--spp auto`: render the reference in doublings and refit after each (the basis is computed once); stop
    when every fitted material is settled (`settled`) or the next doubling would pass config.reference.max_spp.

    The first reference has AUTO_START_SPP samples; each doubling renders a new, independent reference with as
    many samples as all before it (AUTO_BATCHES batches, seeds after the earlier ones') and combines them
    (`combine_references`: spp-weighted mean, the variances of the parts' means). Every part is a reference of its
    own in the cache, so a later run continues from the parts an earlier one rendered and one that asks for fewer
    takes a prefix of them; batches grow with the doublings, so Mitsuba's per-render cost stays small. Returns the
    combined reference, its integrator, its fits and the record of every doubling for fit.json."""
    opts = config.reference
    texture = texture_evaluator(scene, opts.variant)
    with clock.stage("cast"):
        basis = None if config.caster.supersample == "auto" else caster_basis(scene, None, config.caster, texture)
    parts, stages, history, rule = [], [], [], None
    # the doublings decide with the optimum and Laplace widths; the posterior runs once, on the final reference
    stage_config = dataclasses.replace(config, fit=dataclasses.replace(config.fit, posterior=False))
    while True:
        t0 = time.perf_counter()
        new_spp = AUTO_START_SPP if not parts else sum(int(r.meta["spp"]) for r in parts)
        part_opts = dataclasses.replace(opts, spp=new_spp, batches=AUTO_BATCHES,
                                        seed=opts.seed + AUTO_BATCHES * len(parts))
        part, integrator = reference_for(scene, part_opts, progress)
        parts.append(part)
        ref = combine_references(parts)
        t_ref = time.perf_counter() - t0
        with clock.stage("cast"):
            centres = centres if centres is not None else RayCaster(scene).primary(1)
        run = fit_scene(scene, ref, integrator, stage_config, exclude, progress, basis=basis, texture=texture,
                        centres=centres, family=False)
        basis = (run.basis, run.adaptive) if config.caster.supersample != "auto" else None
        why = {n: settled(f, [h[n] for h in history if n in h]) for n, f in run.fits.items()}
        spp = int(ref.meta["spp"])
        stages.append({"spp": spp, "render_seconds": part.meta.get("render_seconds", 0.0)
                       if part.meta.get("cache") != "hit" else 0.0, "seconds": time.perf_counter() - t0,
                       "reference_seconds": t_ref,
                       "materials": {n: {"reduced_chi2_noise_only": f.chi2["reduced_chi2_noise_only"],
                                         "noise_share": f.chi2["noise_share"], "noise_rms": f.chi2["noise_rms"],
                                         "signal_rms": f.chi2["signal_rms"],
                                         "sigma_model": f.params.sigma_model,
                                         "widths_68": fit_widths(f), "optimum": optimum_values(f),
                                         "settled": why[n]} for n, f in run.fits.items()}})
        log.info("spp auto: %d spp, %s", spp, "; ".join(f"{n}: {w or 'not settled'}" for n, w in why.items()))
        if all(why.values()):
            rule = "every material settled: " + "; ".join(f"{n}: {w}" for n, w in why.items())
            break
        if 2 * spp > opts.max_spp:
            rule = (f"--max-spp {opts.max_spp} reached; not settled: "
                    + ", ".join(n for n, w in why.items() if not w))
            break
        history = (history + [run.fits])[-AUTO_DRIFT_WINDOW:]
    # the last doubling's fits are the final ones: each adds its posterior and the model family, nothing is refitted
    t_final = time.perf_counter()
    run = fit_scene(scene, ref, integrator, config, exclude, progress, basis=basis or (run.basis, run.adaptive),
                    texture=texture, centres=centres, previous=run)
    stages[-1]["final_seconds"] = time.perf_counter() - t_final
    return ref, integrator, run, {"spp": spp, "max_spp": opts.max_spp, "rule": rule, "stages": stages,
                                  "noise_share": AUTO_NOISE_SHARE, "width_change": AUTO_WIDTH_CHANGE,
                                  "precision": AUTO_PRECISION,
                                  "drift": AUTO_DRIFT, "drift_window": AUTO_DRIFT_WINDOW}
