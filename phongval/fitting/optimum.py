"""The optimum by variable projection: the profile likelihood over (log10 n, log10 sigma_model).

For fixed (n, sigma_model) the linear K >= 0 solve a 3-variable non-negative least squares exactly (all active sets
are enumerated, phongval.fitting.nnls), so nlopt searches only log10 n and log10 sigma_model: a global stage
(GN_DIRECT_L, deterministic) and local polishes (LN_BOBYQA) from the best points found."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..errors import PhongvalError
from .config import FitConfig
from .model import N_MAX, N_MIN, TERMS
from .nnls import nnls3
from .statistics import N_KINDS, SufficientStats, assemble_gram


@nb.njit(cache=True)
def _profile(u, s2, e_chan, e_bin, e_var, e_count, e_fixed, theta0, env, cheb, u_lo, width, has_S, free_mask,
             thetas):
    """(chi^2, sum log var) at (u, s2) with the linear parameters solved exactly (written to thetas (3, 3), K_S in
    its own units)."""
    spec = np.empty((cheb.shape[2], 3, N_KINDS))
    G = np.empty((3, 3, 3))
    g = np.empty((3, 3))
    yy = np.empty(3)
    lsc = np.empty(3)
    logdet = assemble_gram(u, s2, e_chan, e_bin, e_var, e_count, e_fixed, theta0, env, cheb, u_lo, width, has_S, spec,
                       G, g, yy, lsc)
    chi2 = 0.0
    for c in range(3):
        chi2 += yy[c] + nnls3(G[c], g[c], theta0[c], free_mask, thetas[c])
        if thetas[c, 2] != 0.0:
            thetas[c, 2] *= math.exp(-lsc[c])  # back from the scaled S column
    return chi2, logdet


class ProfileLikelihood:
    """The profile likelihood of one model (a subset of the terms A, D, S) on the sufficient statistics."""

    def __init__(self, stats: SufficientStats, terms: tuple[str, ...], s_bounds: tuple[float, float]):
        self.stats = stats
        self.terms = terms
        self.free = tuple(TERMS.index(t) for t in terms)
        self.free_mask = sum(1 << i for i in self.free)
        self.has_S = "S" in terms
        self.v_lo, self.v_hi = math.log10(s_bounds[0]), math.log10(s_bounds[1])
        self.N = float(np.nansum(stats.count))
        self.evals = 0

    def linear(self, u: float, v: float) -> tuple[np.ndarray, float, float]:
        """(thetas (3, 3) float64 [channel, K_A K_D K_S], chi^2, sum log var) at (u = log10 n, v = log10 sigma_model),
        the K >= 0 solved exactly. The chi^2 is not clamped: the centred sums keep it >= 0 to rounding, and a
        negative one is a broken Gram that the fit's invariants must see."""
        st = self.stats
        thetas = np.zeros((3, 3))
        chi2, logdet = _profile(float(u), 10.0 ** (2 * v), *st.kernel_args(), self.has_S and st.has_S,
                                self.free_mask, thetas)
        return thetas, float(chi2), float(logdet)

    def neg_loglike(self, u: float, v: float) -> float:
        """-log L profiled over the linear parameters (constants dropped)."""
        self.evals += 1
        _, chi2, logdet = self.linear(u, v)
        return 0.5 * (chi2 + logdet)

    def k(self) -> int:
        return 3 * len(self.terms) + (1 if self.has_S else 0) + 1


@dataclass(frozen=True)
class ProfileOptimum:
    """The optimum of one model's profile likelihood: u = log10 n, v = log10 sigma_model, -log L there; stages: one
    dict per nlopt stage (stage, ok, result); failures: why a stage or an evaluation is not trusted ('' if none)."""
    u: float
    v: float
    neg_loglike: float
    stages: tuple
    failures: tuple


NLOPT_RESULTS = {1: "SUCCESS", 2: "STOPVAL_REACHED", 3: "FTOL_REACHED", 4: "XTOL_REACHED", 5: "MAXEVAL_REACHED",
                 6: "MAXTIME_REACHED", -1: "FAILURE", -2: "INVALID_ARGS", -3: "OUT_OF_MEMORY", -4: "ROUNDOFF_LIMITED",
                 -5: "FORCED_STOP"}


POLISH_EVALS = 400  # evaluation cap of one LN_BOBYQA polish; reaching it means the polish did not converge


def _run_stage(opt, x0: list, name: str, converged_codes: tuple[int, ...]) -> dict:
    """Run one nlopt stage: {stage, ok, result}. ok is False on an nlopt failure (an exception other than
    roundoff) or when the result code is not one of converged_codes; the caller flags it (no silent fallback) and
    takes the stage's best point from the evaluations it saw. ROUNDOFF_LIMITED is nlopt's "the tolerances are
    below what rounding allows; the result is typically useful": ok, and so named."""
    import nlopt  # nlopt stays inside the fitting functions (README: heavy dependencies where used)

    try:
        opt.optimize(x0)
        code = int(opt.last_optimize_result())
    except nlopt.RoundoffLimited:
        return {"stage": name, "ok": True, "result": "ROUNDOFF_LIMITED"}
    except (nlopt.ForcedStop, RuntimeError) as exc:
        return {"stage": name, "ok": False, "result": f"{type(exc).__name__}: {exc}"}
    return {"stage": name, "ok": code in converged_codes, "result": NLOPT_RESULTS.get(code, str(code))}


def profile_optimum(problem: ProfileLikelihood, config: FitConfig, u_fixed: float = 0.0) -> ProfileOptimum:
    """The optimum over (u, v): GN_DIRECT_L over the box, then LN_BOBYQA from the best `starts` distinct points.
    A stage that raises or ends with a failure code, the polish that gave the optimum stopping at POLISH_EVALS,
    and a non-finite -log L (replaced by 1e300 for the optimiser) are listed in `failures`."""
    import nlopt  # see _run_stage

    dims = 2 if problem.has_S else 1
    lo = [math.log10(N_MIN), problem.v_lo][2 - dims:]
    hi = [math.log10(N_MAX), problem.v_hi][2 - dims:]
    seen: list[tuple[float, list[float]]] = []
    failures: list[str] = []

    def f(x, grad):
        u, v = (x[0], x[1]) if dims == 2 else (u_fixed, x[0])
        val = problem.neg_loglike(u, v)
        if not math.isfinite(val):
            failures.append(f"-log L is {val} at n = {10 ** u:.6g}, sigma_model = {10 ** v:.6g}")
            val = 1e300
        seen.append((val, list(x)))
        return val

    def box(opt):
        opt.set_lower_bounds(lo)
        opt.set_upper_bounds(hi)
        opt.set_min_objective(f)
        return opt

    g = box(nlopt.opt(nlopt.GN_DIRECT_L, dims))
    g.set_maxeval(config.global_evals)
    stages = [_run_stage(g, [0.5 * (a + b) for a, b in zip(lo, hi)], "global GN_DIRECT_L", (1, 2, 3, 4, 5, 6))]
    if not seen:
        raise PhongvalError(f"the global stage made no evaluation ({stages[0]['result']})")
    seen.sort(key=lambda t: t[0])
    starts: list[list[float]] = []
    for val, x in seen:  # the best distinct points
        if all(np.max(np.abs(np.subtract(x, p)) / np.subtract(hi, lo)) > 0.05 for p in starts):
            starts.append(x)
        if len(starts) >= config.starts:
            break
    best = (seen[0][0], seen[0][1])
    best_stage = 0
    for i, x0 in enumerate(starts):
        loc = box(nlopt.opt(nlopt.LN_BOBYQA, dims))
        loc.set_xtol_abs(1e-10)
        loc.set_ftol_abs(1e-12)
        loc.set_maxeval(POLISH_EVALS)
        first = len(seen)
        stages.append(_run_stage(loc, x0, f"polish {i + 1} LN_BOBYQA", (1, 2, 3, 4)))
        if len(seen) > first and min(seen[first:], key=lambda t: t[0])[0] < best[0]:
            best, best_stage = min(seen[first:], key=lambda t: t[0]), len(stages) - 1
    if stages[best_stage]["result"] == "MAXEVAL_REACHED" and best_stage > 0:
        # the polish that gave the optimum ran to its cap: BOBYQA's quadratic model can stall in a valley many
        # decades steeper in n than in sigma_model (a noiseless image); one fresh polish from its best point
        # restarts the model, and the optimum is that polish's when it converges
        loc = box(nlopt.opt(nlopt.LN_BOBYQA, dims))
        loc.set_xtol_abs(1e-10)
        loc.set_ftol_abs(1e-12)
        loc.set_maxeval(POLISH_EVALS)
        first = len(seen)
        stages.append(_run_stage(loc, list(best[1]), "restart LN_BOBYQA", (1, 2, 3, 4)))
        if stages[-1]["ok"]:
            if len(seen) > first and min(seen[first:], key=lambda t: t[0])[0] <= best[0]:
                best = min(seen[first:], key=lambda t: t[0])
            best_stage = len(stages) - 1
    # an nlopt failure anywhere is a flag; a polish stopped at its cap only when the optimum is its point (another
    # polish that converged to a better point makes it harmless), and the global stage only if it failed
    failures += [f"{s['stage']}: {s['result']}" for i, s in enumerate(stages)
                 if not s["ok"] and (i == best_stage or s["result"] not in ("MAXEVAL_REACHED",))]
    x = best[1]
    u, v = (x[0], x[1]) if dims == 2 else (u_fixed, x[0])
    return ProfileOptimum(u=u, v=v, neg_loglike=best[0], stages=tuple(stages), failures=tuple(failures))
