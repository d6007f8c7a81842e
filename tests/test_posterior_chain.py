"""The posterior's chain: what its burn-in discards (issue 23's surviving mutants of phongval.fitting.posterior)."""

import math

import numpy as np
import pytest
from test_fitting import PLASTIC, synthetic

from phongval import fitting as F
from phongval.fitting import posterior as posterior_module
from phongval.fitting.model import N_MAX

FAR_SD = 30.0  # walkers started this many Laplace standard deviations above the optimum in every coordinate
LONG_STEPS = 4000  # the reference chain's length (min_steps): its quantiles' Monte Carlo error is ~0.03 sd
BURN_TOL_SD = 0.3  # the far-started chain's 95% interval endpoints within this many posterior sd of the long one's


@pytest.mark.slow  # two chains of 3000-4000 steps (12 s)
def test_burn_in_discards_a_far_start(monkeypatch):
    """Walkers started FAR_SD Laplace standard deviations away from the optimum, moved by differential evolution
    alone (`moves="de"`: the default's independence draws from the Laplace approximation bring a far walker in
    within a few steps, too few draws for any burn-in to matter; DE takes about tau steps, ~50 here). What the
    burn-in discards (2 tau, at least a fifth of the chain) holds their way in, so the reported 95% intervals of
    K_D, K_S and log10 n match those of a LONG_STEPS chain started at the optimum within BURN_TOL_SD posterior
    standard deviations (measured: at most 0.14; the Monte Carlo error of a 2.5% quantile at the far chain's ESS of
    ~2000 is ~0.06 sd). With nothing discarded (the surviving mutant of issue 23: get_chain(discard=0)) the same
    chains read 0.44-0.93 sd off at the upper ends, the side the walkers came from."""
    data = synthetic("roughplastic_sphere_spot.xml", "blue_plastic", PLASTIC, 2e-3, seed=3)
    long = F.fit_material(data, F.FitConfig(min_steps=LONG_STEPS, seed=1))
    assert long.diagnostics["converged"]
    real = posterior_module._walker_start

    def far(lp, x0, prob, nw, rng, cov):
        start = real(lp, x0, prob, nw, rng, cov)
        hi = np.full(len(x0), np.inf)  # inside the prior box: log10 n and log10 sigma_model have upper bounds
        if prob.has_S:
            hi[3 * len(prob.terms)] = math.log10(N_MAX)
        hi[-1] = prob.v_hi
        return np.minimum(start + FAR_SD * np.sqrt(np.diag(cov)), hi)

    monkeypatch.setattr(posterior_module, "_walker_start", far)
    moved = F.fit_material(data, F.FitConfig(seed=2, moves="de"))
    assert moved.diagnostics["converged"]
    for key in ("k_d.g", "k_s.g", "log10_n"):
        ref, got = long.posterior[key], moved.posterior[key]
        for end in (0, 1):
            assert abs(got["ci95"][end] - ref["ci95"][end]) <= BURN_TOL_SD * ref["std"], (key, end, got, ref)
