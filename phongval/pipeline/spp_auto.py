"""`--spp auto`: the reference rendered in doublings, and the rule that stops them."""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from .. import clock
from ..analysis.spp import WIDTH_PARAMS, optimum_values, posterior_widths
from ..caster.raycast import RayCaster
from ..errors import PhongvalError
from ..fitting.fit import FitResult
from ..fitting.posterior import laplace_widths
from ..fitting.summary import PREDICTED_DOUBLINGS
from ..reference.image import Reference, combine_references
from ..reference.textures import texture_evaluator
from ..scene.model import Scene
from .options import AUTO_START_SPP, Progress, ValidateConfig
from .results import FitRun
from .stages import caster_basis, fit_scene, reference_for

log = logging.getLogger("phongval")


AUTO_BATCHES = 8  # batches of each doubling's new reference (its own noise estimate)
AUTO_SEED_STRIDE = 1 << 20  # part k of --seed s is rendered with seed s + k 2^20: no other --seed's part or reference
AUTO_MOVE = 0.5  # settled: one more doubling moves no optimum, on average, by more than this share of its 68%
# half-width. One more doubling renders as many new, independent samples as all before, and the combined reference
# is their mean: the optimum (whose estimand the unlimited weights fix) moves by half the difference of two
# independent estimates whose noise parts have equal variance, a normal move of sd sqrt(share / 2) standard
# deviations, share being the noise's part of the parameter's variance (fitting.sandwich), and of mean size
# sqrt(2 / pi) sqrt(share / 2) = sqrt(share / pi). That is under AUTO_MOVE where share < pi AUTO_MOVE^2 (0.785):
AUTO_NOISE_SHARE = math.pi * AUTO_MOVE ** 2
AUTO_PRECISION = 0.003  # ... or when every 68% width is under this fraction of its value (K_D = rho/pi within 0.5%
# at over 3 sd): a Phong-exact material, whose every share stays 1, is then known to the precision its check asks


def fit_widths(f: FitResult) -> dict[str, float]:
    """The 68% widths of K_D, K_S (green) and n where the fit has them: the posterior's, else the Laplace
    approximation's at the optimum (2 sd; n's through its log10, 2 sd n ln 10), which --spp auto's intermediate
    doublings use instead of a posterior of their own. A checkpoint fit on every k-th pixel (extra["pixel_step"])
    states the widths all the pixels would give, its own over sqrt(k) (a width falls as 1 / sqrt(pixels))."""
    if f.posterior:
        return posterior_widths(f)
    shrink = 1.0 / math.sqrt(f.extra.get("pixel_step", 1))
    try:
        lap = laplace_widths(f)
    except PhongvalError:
        return {}
    if lap.get("sd") is None:
        return {}
    sd = dict(zip(lap["names"], lap["sd"]))
    out = {k: 2.0 * sd[k] * shrink for k in WIDTH_PARAMS if k in sd}
    if "log10_n" in sd and f.params.n:
        out["n"] = 2.0 * sd["log10_n"] * f.params.n * math.log(10.0) * shrink
    return out


def _relative_widths(f: FitResult) -> dict[str, float]:
    widths, values = fit_widths(f), optimum_values(f)
    return {k: w / abs(values[k]) if values.get(k) else math.inf for k, w in widths.items()}


def _label(k: str) -> str:
    return k.split(".")[0].upper()


def settled(f: FitResult, doublings: int = 0) -> str | None:
    """Why one more doubling of spp would not change this material's fit, or None when it might; doublings > 0:
    the same, predicted for the fit after that many more doublings (fit.json's noise_share_by_doubling).

    Settled when one more doubling moves none of K_D, K_S (green) and n, on average, by more than AUTO_MOVE of its
    68% half-width (the noise's share of each under AUTO_NOISE_SHARE), or when every 68% width is under
    AUTO_PRECISION of its value (the precision rule, for the materials Phong reproduces within the noise, whose
    shares stay 1)."""
    now = fit_widths(f)
    shares = f.chi2.get("noise_share") if doublings == 0 else (f.chi2.get("noise_share_by_doubling") or [])[
        doublings - 1] if doublings <= len(f.chi2.get("noise_share_by_doubling") or []) else None
    if shares is None:
        return None
    shares = {k: v for k, v in shares.items() if k in now}
    if shares and max(shares.values()) < AUTO_NOISE_SHARE:
        moves = {k: math.sqrt(v / math.pi) for k, v in shares.items()}
        return ("one more doubling moves " + ", ".join(f"{_label(k)} {m:.2g}" for k, m in moves.items())
                + f" of its 68% half-width on average (under {AUTO_MOVE:g})")
    # each width's noise part falls with the doublings, its misfit part stays
    base = f.chi2.get("noise_share") or {}
    rel = {k: r * math.sqrt(base.get(k, 1.0) * 0.5 ** doublings + (1 - base.get(k, 1.0)))
           for k, r in _relative_widths(f).items()}
    if rel and max(rel.values()) < AUTO_PRECISION:
        return ("68% widths " + ", ".join(f"{_label(k)} {100 * r:.2g}%" for k, r in rel.items())
                + f" of the values, under {100 * AUTO_PRECISION:g}%")
    return None


def predicted_doublings(f: FitResult) -> int | None:
    """How many more doublings this material needs before `settled` holds, by its own prediction (None: more than
    fitting.summary.PREDICTED_DOUBLINGS)."""
    for d in range(1, len(f.chi2.get("noise_share_by_doubling") or []) + 1):
        if settled(f, d):
            return d
    return None


def auto_reference(scene: Scene, config: ValidateConfig, exclude: np.ndarray | None = None,
                   progress: Progress | None = None, centres=None) -> tuple[Reference, str, FitRun, dict]:
    """`--spp auto`: render the reference in doublings, fitting where the rule must be checked, and stop when every
    fitted material is settled (`settled`) or the next doubling would pass config.reference.max_spp.

    The first reference has AUTO_START_SPP samples; each doubling renders a new, independent reference with as
    many samples as all before it (AUTO_BATCHES batches, seed + k AUTO_SEED_STRIDE for part k) and combines them
    (`combine_references`: spp-weighted mean, the variances of the parts' means). The materials are fitted on the
    first reference; where one is not settled, its own fit predicts how many doublings it needs (its noise shares
    with the noise halved, `predicted_doublings`), and the doublings up to the largest of those are rendered
    before the next fit, which checks the rule (the basis is computed once; these fits have no posterior and no
    model family). Every part is a reference of its own in the cache, so a later run continues from the parts an
    earlier one rendered and one that asks for fewer takes a prefix of them. Returns the combined reference, its
    integrator, its fits and the record of every fit's stage for fit.json."""
    opts = config.reference
    texture = texture_evaluator(scene, opts.variant)
    with clock.stage("cast"):
        basis = None if config.caster.supersample == "auto" else caster_basis(scene, None, config.caster, texture)
    parts, stages, rule = [], [], None
    target = AUTO_START_SPP
    # the doublings decide with the optimum and Laplace widths; the posterior runs once, on the final reference
    stage_config = dataclasses.replace(config, fit=dataclasses.replace(config.fit, posterior=False))
    while True:
        t0 = time.perf_counter()
        render = 0.0
        while sum(int(r.meta["spp"]) for r in parts) < target:
            new_spp = AUTO_START_SPP if not parts else sum(int(r.meta["spp"]) for r in parts)
            part_opts = dataclasses.replace(opts, spp=new_spp, batches=AUTO_BATCHES,
                                            seed=opts.seed + AUTO_SEED_STRIDE * len(parts))
            part, integrator = reference_for(scene, part_opts, progress)
            parts.append(part)
            render += part.meta.get("render_seconds", 0.0) if part.meta.get("cache") != "hit" else 0.0
        ref = combine_references(parts)
        t_ref = time.perf_counter() - t0
        with clock.stage("cast"):
            centres = centres if centres is not None else RayCaster(scene).primary(1)
        run = fit_scene(scene, ref, integrator, stage_config, exclude, progress, basis=basis, texture=texture,
                        centres=centres, family=False, checkpoint=True)
        basis = (run.basis, run.adaptive) if config.caster.supersample != "auto" else None
        why = {n: settled(f) for n, f in run.fits.items()}
        need = {n: predicted_doublings(f) for n, f in run.fits.items() if not why[n]}
        spp = int(ref.meta["spp"])
        stages.append({"spp": spp, "parts": len(parts), "render_seconds": render,
                       "seconds": time.perf_counter() - t0, "reference_seconds": t_ref,
                       "materials": {n: {"reduced_chi2_noise_only": f.chi2["reduced_chi2_noise_only"],
                                         "noise_share": f.chi2["noise_share"], "noise_rms": f.chi2["noise_rms"],
                                         "signal_rms": f.chi2["signal_rms"],
                                         "sigma_model": f.params.sigma_model,
                                         "widths_68": fit_widths(f), "optimum": optimum_values(f),
                                         "settled": why[n], "predicted_doublings": need.get(n),
                                         "pixel_step": f.extra.get("pixel_step", 1)}
                                     for n, f in run.fits.items()}})
        def state(n, w):
            more = need[n] if not w and need[n] else f">{PREDICTED_DOUBLINGS}"
            return w or f"not settled (predicts {more} more doublings)"
        log.info("spp auto: %d spp, %s", spp, "; ".join(f"{n}: {state(n, w)}" for n, w in why.items()))
        if all(why.values()):
            rule = "every material settled: " + "; ".join(f"{n}: {w}" for n, w in why.items())
            break
        if 2 * spp > opts.max_spp:
            rule = (f"--max-spp {opts.max_spp} reached; not settled: "
                    + ", ".join(n for n, w in why.items() if not w))
            break
        doublings = max(d or PREDICTED_DOUBLINGS for d in need.values())
        while doublings > 1 and spp * 2 ** doublings > opts.max_spp:
            doublings -= 1
        target = spp * 2 ** doublings
    # the last checkpoint's fits become the final ones: those made on all the pixels get their posterior and the
    # model family, those made on part of them are refitted on all
    t_final = time.perf_counter()
    run = fit_scene(scene, ref, integrator, config, exclude, progress, basis=basis or (run.basis, run.adaptive),
                    texture=texture, centres=centres, previous=run)
    stages[-1]["final_seconds"] = time.perf_counter() - t_final
    return ref, integrator, run, {"spp": spp, "max_spp": opts.max_spp, "rule": rule, "stages": stages,
                                  "move": AUTO_MOVE, "noise_share": AUTO_NOISE_SHARE, "precision": AUTO_PRECISION,
                                  "parts": len(parts)}
