"""The posterior: emcee with differential-evolution moves, ArviZ's diagnostics, and the Laplace approximation.

Flat priors on 0 <= K <= K_MAX, log-uniform on n in [N_MIN, N_MAX] and on sigma_model in [SIGMA_MODEL_FLOOR x median
noise, 10 x the rms signal]; walkers start in a ball around the optimum shaped by the Laplace approximation; the run
stops when it has converged -- the chain is longer than 50 autocorrelation times (emcee's own criterion) and every
rank-normalised split R-hat is below 1.01 (ArviZ) -- or at exactly the cap of max_steps, which is reported as not
converged. ESS (bulk and tail) is ArviZ's."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..errors import PhongvalError
from .config import FitConfig
from .model import K_MAX, N_MAX, N_MIN, PARAM_NAMES, finite_or_none
from .nnls import centred_value
from .optimum import ProfileLikelihood
from .statistics import N_KINDS, assemble_gram

CHUNK = 250  # emcee steps between convergence checks (the last chunk is shortened to the cap)


@nb.njit(cache=True)
def _log_posterior(x, cols, lo, hi, has_u, e_chan, e_bin, e_var, e_count, e_fixed, theta0, env, cheb, u_lo, width,
                   has_S, out):
    """-(chi^2 + sum log var)/2 for each walker row of x = (K per free term and channel..., [log10 n], log10 sigma):
    cols[j] is the term of x[:, 3j:3j+3]; -inf outside the box lo <= x <= hi (the flat priors). One serial loop:
    for the 16-32 walkers of a half-ensemble a parallel region costs more than it saves."""
    nd = x.shape[1]
    spec = np.empty((cheb.shape[2], 3, N_KINDS))
    G = np.empty((3, 3, 3))
    g = np.empty((3, 3))
    yy = np.empty(3)
    lsc = np.empty(3)
    theta = np.zeros((3, 3))
    nt = cols.shape[0]
    for w in range(x.shape[0]):
        inside = True
        for i in range(nd):
            if not (x[w, i] >= lo[i] and x[w, i] <= hi[i]):
                inside = False
        if not inside:
            out[w] = -np.inf
            continue
        u = x[w, 3 * nt] if has_u else 0.0
        s2 = 10.0 ** (2.0 * x[w, nd - 1])
        logdet = assemble_gram(u, s2, e_chan, e_bin, e_var, e_count, e_fixed, theta0, env, cheb, u_lo, width, has_S,
                           spec, G, g, yy, lsc)
        for j in range(nt):
            for c in range(3):
                v = x[w, 3 * j + c]
                theta[c, cols[j]] = v * math.exp(lsc[c]) if cols[j] == 2 else v  # K_S onto the scaled column
        chi2 = 0.0
        for c in range(3):
            chi2 += yy[c] + centred_value(G[c], g[c], theta0[c], theta[c])
        out[w] = -0.5 * (chi2 + logdet)


# ------------------------------------------------------------------------------------------- posterior
class LogPosterior:
    """Vectorised log posterior over walkers: x = (K per free term and channel..., [u], v). The flat priors are the
    box 0 <= K <= K_MAX, N_MIN <= n <= N_MAX (log-uniform), v_lo <= v <= v_hi."""

    def __init__(self, prob: ProfileLikelihood):
        self.prob = prob
        self.nlin = 3 * len(prob.terms)
        self.u_lo, self.u_hi = math.log10(N_MIN), math.log10(N_MAX)
        self.cols = np.array(prob.free, np.int64)
        lo = [0.0] * self.nlin + ([self.u_lo] if prob.has_S else []) + [prob.v_lo]
        hi = [K_MAX] * self.nlin + ([self.u_hi] if prob.has_S else []) + [prob.v_hi]
        self.lo, self.hi = np.array(lo), np.array(hi)

    def __call__(self, x):
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=np.float64)
        st = self.prob.stats
        out = np.empty(len(x))
        _log_posterior(x, self.cols, self.lo, self.hi, self.prob.has_S, *st.kernel_args(), self.prob.has_S and st.has_S,
                       out)
        return np.where(np.isfinite(out), out, -np.inf)


def _parameter_names(prob: ProfileLikelihood) -> list[str]:
    names = [f"{PARAM_NAMES[t]}.{c}" for t in prob.terms for c in "rgb"]
    return names + (["log10_n"] if prob.has_S else []) + ["log10_sigma_model"]


PROPOSAL_DOF = 5  # degrees of freedom of the independence proposal's Student t (heavier tails than the posterior)
PROPOSAL_SCALE = 1.2  # ... and its scale over the Laplace approximation's


class LaplaceProposal:
    """An independence proposal for emcee's MHMove: a multivariate Student t (PROPOSAL_DOF) centred on the optimum,
    its scale PROPOSAL_SCALE times the Laplace approximation's covariance. Where the posterior is close to that
    Gaussian (the usual case: many pixels, a few parameters) a walker's proposals are nearly independent draws of
    it, accepted at a high rate, so its autocorrelation time is a few steps where the differential-evolution move's
    is ~ 4 ndim; the t's heavier tails keep the ratio of target over proposal bounded where the posterior is wider.
    Metropolis-Hastings with the ratio ln g(x) - ln g(x') keeps the posterior exact whatever g is.

    block: the coordinates it draws (None: all); the others keep their values, a Metropolis-within-Gibbs update
    of the block with the t's marginal over it (exact for the same reason). sample_posterior leaves sigma_model out
    where its optimum lies at the prior floor: there its posterior is one-sided, far from the Gaussian, and drawing
    it too had most proposals rejected (a Phong-exact synthetic plastic: tau 55-109 steps against 26-66 with the
    differential-evolution move alone)."""

    def __init__(self, mean: np.ndarray, cov: np.ndarray, block: np.ndarray | None = None):
        mean, cov = np.asarray(mean, float), np.asarray(cov, float)
        self.block = np.arange(len(mean)) if block is None else np.asarray(block, np.int64)
        self.mean = mean[self.block]
        self.L = np.linalg.cholesky(PROPOSAL_SCALE ** 2 * cov[np.ix_(self.block, self.block)])

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """ln g(x) up to a constant, for rows x (K, ndim) (of the block's coordinates)."""
        y = np.linalg.solve(self.L, (x[:, self.block] - self.mean).T)
        return -0.5 * (PROPOSAL_DOF + len(self.mean)) * np.log1p(np.sum(y * y, axis=0) / PROPOSAL_DOF)

    def __call__(self, coords: np.ndarray, random) -> tuple[np.ndarray, np.ndarray]:
        k, d = coords.shape[0], len(self.block)
        z = random.randn(k, d) @ self.L.T
        g = random.chisquare(PROPOSAL_DOF, k)
        x = coords.copy()
        x[:, self.block] = self.mean + z * np.sqrt(PROPOSAL_DOF / g)[:, None]
        return x, self.log_density(coords) - self.log_density(x)


FLOOR_SDS = 2.0  # sigma_model's optimum within this many Laplace sd of its prior floor: left out of the proposal


def _proposal_block(x0: np.ndarray, cov: np.ndarray, prob: ProfileLikelihood) -> np.ndarray | None:
    """The coordinates LaplaceProposal draws: all, or all but log10 sigma_model (the last) at its prior floor."""
    if x0[-1] - prob.v_lo < FLOOR_SDS * math.sqrt(max(float(cov[-1, -1]), 0.0)):
        return np.arange(len(x0) - 1)
    return None


FLOOR_WALK_SD = 0.5  # decades: at its floor (selection.SIGMA_MODEL_FLOOR, 1e-2 of the noise) sigma_model's posterior
# is nearly flat up to ~the noise, two decades, where the Laplace curvature says little


class FloorWalk:
    """A random-walk proposal for emcee's MHMove on log10 sigma_model alone (the last coordinate), of the Laplace
    approximation's sd or FLOOR_WALK_SD if larger: where sigma_model's optimum lies at its prior floor the block LaplaceProposal leaves it to
    this move and to differential evolution. Symmetric: the Metropolis ratio needs no correction."""

    def __init__(self, sd: float):
        self.sd = sd

    def __call__(self, coords: np.ndarray, random) -> tuple[np.ndarray, np.ndarray]:
        x = coords.copy()
        x[:, -1] += self.sd * random.randn(len(x))
        return x, np.zeros(len(x))


def _laplace_moves(emcee, x0: np.ndarray, cov: np.ndarray | None, prob: ProfileLikelihood) -> list:
    """emcee's moves of FitConfig.moves "de+laplace": half differential evolution, half LaplaceProposal; with
    sigma_model at its floor a quarter each of the block proposal and FloorWalk. DE alone where the Laplace
    approximation is not defined."""
    if not _ball_usable(cov, x0):
        return [(emcee.moves.DEMove(), 1.0)]
    block = _proposal_block(x0, cov, prob)
    if block is None:
        return [(emcee.moves.DEMove(), 0.5), (emcee.moves.MHMove(LaplaceProposal(x0, cov)), 0.5)]
    sd = max(math.sqrt(max(float(cov[-1, -1]), 0.0)), FLOOR_WALK_SD)
    return [(emcee.moves.DEMove(), 0.5), (emcee.moves.MHMove(LaplaceProposal(x0, cov, block)), 0.25),
            (emcee.moves.MHMove(FloorWalk(sd)), 0.25)]


def _walker_start(lp: LogPosterior, x0: np.ndarray, prob: ProfileLikelihood, nw: int,
                  rng: np.random.Generator, cov: np.ndarray | None) -> np.ndarray:
    """(nw, ndim) starting walkers: the Laplace ball (covariance cov, None where it is not defined) around the
    optimum x0, unless some direction is nearly flat (a huge variance): then a diagonal ball with each spread capped
    at half the parameter's size, so no walker starts far out where proposals could overflow; reflected into the
    prior box."""
    ndim = len(x0)
    cap = 0.5 * (np.abs(x0) + 1e-6)
    sd = np.sqrt(np.diag(cov)) if cov is not None else np.full(ndim, np.inf)
    if _ball_usable(cov, x0):
        start = rng.multivariate_normal(x0, cov, size=nw)
    else:
        sd = np.where(np.isfinite(sd), np.minimum(sd, cap), 1e-3 * cap)
        start = x0 + sd * rng.standard_normal((nw, ndim))
    nlin = 3 * len(prob.terms)
    start[:, :nlin] = np.abs(start[:, :nlin])  # reflect into K >= 0
    start[:, -1] = np.clip(start[:, -1], prob.v_lo, prob.v_hi)
    if prob.has_S:
        start[:, nlin] = np.clip(start[:, nlin], math.log10(N_MIN), math.log10(N_MAX))
    # a dimension whose spread collapsed (a parameter pinned at a bound) gets a small spread of its own, so the
    # walkers are linearly independent; emcee's own check compares scales across parameters and is skipped
    spread = start.std(axis=0)
    tiny = spread <= 1e-9 * (np.abs(x0) + 1e-12)
    if np.any(tiny):
        start[:, tiny] = np.abs(x0[tiny] + 1e-6 * (np.abs(x0[tiny]) + 1e-9) * rng.standard_normal((nw, tiny.sum())))
    return start


def _ball_usable(cov: np.ndarray | None, x0: np.ndarray) -> bool:
    """The Laplace covariance is defined and no spread exceeds half its parameter's size (no nearly flat direction)."""
    if cov is None:
        return False
    sd = np.sqrt(np.diag(cov))
    return bool(np.all(np.isfinite(sd)) and np.all(sd <= 0.5 * (np.abs(x0) + 1e-6)))


AUTOCORR_TOL = 50  # the chain must be this many autocorrelation times long (emcee's own default tol)
RHAT_MAX = 1.01  # the usual bar on rank-normalised split R-hat (Vehtari et al. 2021)


def _burn_and_thin(tau: np.ndarray, steps: int) -> tuple[int, int]:
    """(burn-in, thinning for ArviZ) of a chain of `steps` with autocorrelation times tau: burn max(2 tau, steps/5)
    capped at steps/2; thin tau/4 (ArviZ's cost is per draw; thinning below tau keeps the ESS)."""
    finite = np.isfinite(tau)
    tmax = float(np.max(tau[finite])) if finite.any() else float("nan")
    if not np.isfinite(tmax):
        return steps // 2, 1
    return int(min(steps // 2, max(math.ceil(2 * tmax), steps // 5))), max(1, int(tmax // 4))


def _max_rhat(sampler, tau: np.ndarray, steps: int) -> float:
    """The largest ArviZ R-hat over the parameters of the chain after burn-in (NaN for a parameter that does not
    move is left out; NaN if none is defined)."""
    burn, thin = _burn_and_thin(tau, steps)
    chain = sampler.get_chain(discard=burn)
    vals = [p["rhat"] for p in _arviz_diagnostics(chain, [str(i) for i in range(chain.shape[2])], thin,
                                                    ess=False).values()]
    vals = [v for v in vals if np.isfinite(v)]
    return max(vals) if vals else float("nan")


HOPELESS = 2.0  # a chain whose 50 tau already exceeds this many times the cap is stopped at that check


def check_thin(tau: np.ndarray) -> int:
    """The thinning of the next convergence check's tau estimate: a quarter of the largest finite tau (1 if none)."""
    finite = tau[np.isfinite(tau)]
    return max(1, int(np.max(finite) // 4)) if finite.size else 1


def _run_chain(sampler, start: np.ndarray, config: FitConfig, progress) -> tuple[int, bool, np.ndarray]:
    """Run emcee in chunks of CHUNK steps until the chain is converged -- 50 autocorrelation times long (emcee's
    criterion) and every R-hat below RHAT_MAX (ArviZ), checked from min(min_steps, max_steps) on -- or exactly
    max_steps is reached, or, at a check, 50 tau exceeds HOPELESS x max_steps: tau estimated from a chain shorter
    than it is biased low (emcee's documentation), so such a chain cannot converge within the cap, and its last
    steps would cost most of the run (a bias-absorbing K_S lobe that narrows onto a few pixels: tau 1340 at the
    10,000-step cap). Returns (steps, converged, tau (ndim,))."""
    first_check = min(config.min_steps, config.max_steps)
    state, steps, thin = start, 0, 1
    tau = np.full(start.shape[1], np.nan)
    converged = False
    while steps < config.max_steps:
        n = min(CHUNK, config.max_steps - steps)
        state = sampler.run_mcmc(state, n, progress=False, skip_initial_state_check=True)
        steps += n
        if progress:
            progress(steps, config.max_steps)
        if steps < first_check:
            continue
        # emcee's criterion, get_autocorr_time(tol=50), raises AutocorrError when any 50 tau exceed the steps; the
        # estimate is taken once (tol=0) and the same test applied to it, where a raise would have needed a second
        # estimate for the tau to report (each costs an FFT per walker and parameter over the whole chain). The
        # chain is thinned by a quarter of the last check's tau (emcee's own `thin`, which returns thin x the
        # thinned chain's tau): the FFTs shrink by that factor, and for an AR(1) chain of tau 40 thinned by 10 the
        # estimate reads 40.8 (k (1 + phi^k) / (1 - phi^k)), a little long, never short
        tau = sampler.get_autocorr_time(tol=0, thin=thin)
        thin = check_thin(tau)
        if np.any(AUTOCORR_TOL * tau > steps):  # emcee's test exactly (a NaN tau does not raise there either)
            if np.any(AUTOCORR_TOL * tau > HOPELESS * config.max_steps):
                break
            continue
        if _max_rhat(sampler, tau, steps) < RHAT_MAX:
            converged = True
            break
    if progress:
        progress(config.max_steps, config.max_steps)
    return steps, converged, tau


ESS_TAIL_PROB = (0.05, 0.95)  # the quantiles of ArviZ's tail ESS (its default)


def _arviz_diagnostics(chain: np.ndarray, names: list[str], thin: int, ess: bool = True) -> dict:
    """Rank-normalised split R-hat (max of bulk and folded) and bulk and tail ESS from ArviZ (arviz-stats, the
    array-level statistics of ArviZ 1.x), per parameter, of the chain (draws, walkers, ndim) thinned by `thin` (a
    fraction of tau: the cost is per draw; the ESS of a chain thinned below tau is that of the whole chain). The
    walkers are ArviZ's chains."""
    from arviz_stats.base import array_stats  # imported where used, like emcee (0.07 s)

    x = np.ascontiguousarray(np.transpose(chain[::thin], (2, 1, 0)))  # (ndim, chain, draw)
    with np.errstate(invalid="ignore", divide="ignore"):
        rhat = np.atleast_1d(array_stats.rhat(x, chain_axis=-2, draw_axis=-1, method="rank"))
        if ess:
            bulk = np.atleast_1d(array_stats.ess(x, chain_axis=-2, draw_axis=-1, method="bulk"))
            tail = np.atleast_1d(array_stats.ess(x, chain_axis=-2, draw_axis=-1, method="tail", prob=ESS_TAIL_PROB))
    out = {}
    for i, name in enumerate(names):
        out[name] = {"rhat": float(rhat[i])}
        if ess:
            out[name].update(ess_bulk=float(bulk[i]), ess_tail=float(tail[i]))
    return out


def _chain_diagnostics(sampler, steps: int, converged: bool, tau: np.ndarray, names: list[str], config: FitConfig,
                       nw: int) -> tuple[np.ndarray, dict, dict]:
    """(the chain after burn-in (draws, walkers, ndim), diagnostics, flags): emcee's autocorrelation times, ArviZ's
    R-hat and ESS, acceptance; parameters whose diagnostics are undefined (a walker set that does not move) are
    None in the diagnostics and flagged."""
    finite = np.isfinite(tau)
    tmax = float(np.max(tau[finite])) if finite.any() else float("nan")
    burn, thin = _burn_and_thin(tau, steps)
    chain = sampler.get_chain(discard=burn)  # (steps, walkers, ndim)
    per = _arviz_diagnostics(chain, names, thin)
    rhats = [p["rhat"] for p in per.values() if np.isfinite(p["rhat"])]
    ess = [p["ess_bulk"] for p in per.values() if np.isfinite(p["ess_bulk"])]
    tails = [p["ess_tail"] for p in per.values() if np.isfinite(p["ess_tail"])]
    rhat = max(rhats) if rhats else float("nan")
    flags = {}
    undefined = [n for n, p, t in zip(names, per.values(), tau) if not (np.isfinite(p["rhat"]) and np.isfinite(t))]
    if undefined:
        flags["chain_diagnostics_undefined"] = (f"R-hat or tau undefined for {', '.join(undefined)} (the walkers do "
                                                f"not move it: pinned at a bound?)")
    diagnostics = {"converged": converged, "steps": steps, "walkers": nw, "burn_in": burn, "thin_for_arviz": thin,
                   "tau": {n_: finite_or_none(t) for n_, t in zip(names, tau)}, "tau_max": finite_or_none(tmax),
                   "acceptance_fraction": float(np.mean(sampler.acceptance_fraction)),
                   "ess": finite_or_none(min(ess)) if ess else None, "ess_tail": finite_or_none(min(tails)) if tails else None,
                   "rhat_max": finite_or_none(rhat), "rhat_below_1.01": bool(rhat < RHAT_MAX),
                   "per_parameter": {n_: {k: finite_or_none(v) for k, v in p.items()} for n_, p in per.items()},
                   "estimators": "tau: emcee get_autocorr_time; R-hat (rank, split, bulk and folded) and ESS (bulk, "
                                 "tail; minimum over the parameters): ArviZ, " + _arviz_version(),
                   "criterion": f"chain longer than {AUTOCORR_TOL} autocorrelation times (emcee get_autocorr_time(tol={AUTOCORR_TOL})) and "
                                f"every R-hat below {RHAT_MAX} (ArviZ)",
                   "reason": "" if converged else _not_converged_reason(steps, config.max_steps, tmax, rhat)}
    return chain, diagnostics, flags


def _not_converged_reason(steps: int, cap: int, tmax: float, rhat: float) -> str:
    if steps < cap:  # stopped early by _run_chain's HOPELESS rule
        return (f"stopped at {steps} of the {cap}-step cap: 50 tau ({AUTOCORR_TOL * tmax:.0f} steps) already "
                f"exceeds {HOPELESS:g}x the cap (tau from a short chain is biased low), R-hat max {rhat:.4f}")
    return (f"cap of {cap} steps reached before 50 tau ({AUTOCORR_TOL * tmax:.0f} steps) with R-hat below "
            f"{RHAT_MAX} (max {rhat:.4f})")


def _arviz_version() -> str:
    from importlib.metadata import version

    return "arviz-stats " + version("arviz-stats")


def _posterior_summary(flat: np.ndarray, names: list[str]) -> dict:
    """Median, 68% and 95% intervals, std and stderr per parameter of the draws flat (draws, ndim); n and
    sigma_model also in their own units."""
    q = np.percentile(flat, [2.5, 16, 50, 84, 97.5], axis=0)
    post = {}
    for i, name in enumerate(names):
        post[name] = {"median": float(q[2, i]), "ci68": [float(q[1, i]), float(q[3, i])],
                      "ci95": [float(q[0, i]), float(q[4, i])], "std": float(flat[:, i].std()),
                      "stderr": float(0.5 * (q[3, i] - q[1, i]))}
    for key, col in (("n", "log10_n"), ("sigma_model", "log10_sigma_model")):
        if col in post:
            p = post[col]
            post[key] = {"median": 10 ** p["median"], "ci68": [10 ** p["ci68"][0], 10 ** p["ci68"][1]],
                         "ci95": [10 ** p["ci95"][0], 10 ** p["ci95"][1]]}
    return post


THINNED_KEEP = 2000  # thinned posterior samples kept (the corner plot; the samples file beside fit.json)


def chain_correlations(flat: np.ndarray, names: list[str], tmax: float | None) -> tuple[dict, dict]:
    """(correlations {names, matrix, samples_thinned}, flags): a correlation that is NaN (a parameter that does not
    vary) is None, with a flag naming the parameters."""
    ndim = flat.shape[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.corrcoef(flat.T) if ndim > 1 else np.ones((1, 1))
    bad = ~np.isfinite(corr)
    flags = {}
    if bad.any():
        which = sorted({names[i] for i in np.nonzero(bad.any(axis=1))[0]})
        flags["correlations_undefined"] = f"correlations of {', '.join(which)} are undefined (no variation): null"
    matrix = [[finite_or_none(c) for c in row] for row in corr]
    step = max(1, int(tmax // 2)) if tmax else 1
    # kept for the corner plot and for readers of the report: THINNED_KEEP samples as float32 (7 significant digits,
    # far below the chain's own Monte Carlo error), written beside fit.json in binary (phongval.pipeline.fit_json)
    kept = np.ascontiguousarray(flat[::step][:THINNED_KEEP], dtype=np.float32)
    return {"names": names, "matrix": matrix, "samples_thinned": kept}, flags


def widen(flat: np.ndarray, names: list[str], factors: dict | None) -> np.ndarray:
    """The draws flat (draws, ndim) with each parameter's spread about its median scaled by sqrt(factor), its
    interval factor (fitting.sandwich: the estimate's variance over the one the likelihood states; sigma_model has
    none and is kept)."""
    if not factors:
        return flat
    scale = np.array([math.sqrt(factors.get(n, 1.0)) for n in names])
    if np.all(scale == 1.0):
        return flat
    med = np.median(flat, axis=0)
    return med + (flat - med) * scale


def sample_posterior(prob: ProfileLikelihood, thetas: np.ndarray, u: float, v: float, config: FitConfig, progress,
                     factors: dict | None = None):
    """(posterior summary, correlations, diagnostics with their 'flags') from emcee started around the optimum;
    factors: the interval factors the draws are scaled by (`widen`), their square roots recorded in the
    diagnostics."""
    import emcee  # emcee stays inside the fitting functions (README: heavy dependencies where used)

    lp = LogPosterior(prob)
    names = _parameter_names(prob)
    x0 = np.concatenate([thetas[:, t] for t in prob.free] + ([np.array([u])] if prob.has_S else [])
                        + [np.array([v])])
    ndim = len(x0)
    nw = max(config.walkers, 2 * ndim + 2)
    cov = _laplace_covariance(lp, x0, prob)
    start = _walker_start(lp, x0, prob, nw, np.random.default_rng(config.seed), cov)
    # differential-evolution moves: on an 8-parameter rough-plastic posterior they cut the autocorrelation time from
    # 161 to 50 steps against emcee's default stretch move; adding the snooker variant at 20% gave no smaller tau
    # and 1.27x the median time on 3 materials x 2 seeds (benchmarks/bench_moves.py). Half the steps drawing from
    # the Laplace approximation (LaplaceProposal) where it is defined cut tau to a few steps (bench_moves.py).
    moves = {"de": [(emcee.moves.DEMove(), 1.0)],
             "de+snooker": [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)],
             "de+laplace": _laplace_moves(emcee, x0, cov, prob)}[config.moves]
    sampler = emcee.EnsembleSampler(nw, ndim, lp, vectorize=True, moves=moves)
    sampler.random_state = np.random.RandomState(config.seed).get_state()  # emcee's own generator, seeded
    steps, converged, tau = _run_chain(sampler, start, config, progress)
    chain, diagnostics, flags = _chain_diagnostics(sampler, steps, converged, tau, names, config, nw)
    flat = widen(chain.reshape(-1, ndim), names, factors)
    diagnostics["interval_scale"] = {n: math.sqrt(factors[n]) for n in names if factors and n in factors}
    correlations, cflags = chain_correlations(flat, names, diagnostics["tau_max"])
    flags.update(cflags)
    diagnostics["flags"] = flags
    return _posterior_summary(flat, names), correlations, diagnostics


def laplace_widths(result) -> dict:
    """The Laplace approximation at the optimum of a fit's chosen model, on the posterior's parameters (K per free
    term and channel, log10 n, log10 sigma_model): {"names", "optimum", "sd", "cov"}, each parameter's standard
    deviation sqrt(diag of the inverse Hessian of -log p); sd and cov None (with "reason") when that Hessian is not
    positive definite (a parameter at a bound of its prior)."""
    prob = result.profile
    if prob is None:
        raise PhongvalError(f"material {result.material!r}: the fit holds no profile likelihood (made elsewhere)")
    p = result.params
    x0 = np.concatenate([np.asarray(getattr(p, PARAM_NAMES[t]), float) for t in prob.terms]
                        + ([np.array([math.log10(p.n)])] if prob.has_S else [])
                        + [np.array([math.log10(p.sigma_model)])])
    cov = _laplace_covariance(LogPosterior(prob), x0, prob)
    out = {"names": _parameter_names(prob), "optimum": x0.tolist()}
    if cov is None:
        return {**out, "sd": None, "cov": None, "reason": "the Hessian of -log p at the optimum is not positive "
                                                           "definite (a parameter at a bound of its prior?)"}
    factors = (result.chi2 or {}).get("interval_factor") or {}
    scale = np.array([math.sqrt(factors.get(n, 1.0)) for n in out["names"]])
    cov = cov * np.outer(scale, scale)  # scaled as the posterior's draws are (`widen`)
    return {**out, "sd": np.sqrt(np.diag(cov)).tolist(), "cov": cov.tolist()}


def _laplace_covariance(lp: LogPosterior, x0: np.ndarray, prob: ProfileLikelihood):
    """Inverse of the numerical Hessian of -log p at x0 (None when it is not positive definite)."""
    nd = len(x0)
    h = 1e-4 * np.maximum(np.abs(x0), 1e-3)
    H = np.zeros((nd, nd))
    for i in range(nd):
        for j in range(i, nd):
            pts = []
            for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                x = x0.copy()
                x[i] += si * h[i]
                x[j] += sj * h[j]
                pts.append(x)
            vals = -lp(np.array(pts))
            if not np.all(np.isfinite(vals)):  # at a bound (K = 0): use a one-sided scale
                H[i, j] = H[j, i] = 0.0 if i != j else 1.0 / h[i] ** 2
                continue
            H[i, j] = H[j, i] = (vals[0] - vals[1] - vals[2] + vals[3]) / (4 * h[i] * h[j])
    try:
        cov = np.linalg.inv(H)
        np.linalg.cholesky(cov)
        return cov
    except np.linalg.LinAlgError:
        return None
