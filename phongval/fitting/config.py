"""The settings of a fit."""

from __future__ import annotations

from dataclasses import dataclass


# ------------------------------------------------------------------------------------------------- fit
@dataclass(frozen=True)
class FitConfig:
    """Settings of a fit. walkers/max_steps for emcee; starts = local polishes after the global stage; weights:
    the likelihood's variance of each pixel (phongval.fitting.weights: "unlimited", "measured" or "model")."""
    walkers: int = 32
    max_steps: int = 10000
    min_steps: int = 500
    global_evals: int = 150
    starts: int = 3
    seed: int = 0
    posterior: bool = True
    moves: str = "de+laplace"  # emcee moves: "de+laplace" (DE and independence draws from the Laplace approximation, 50/50), "de" (differential evolution alone) or "de+snooker" (80/20; benchmarks/bench_moves.py)
    weights: str = "unlimited"  # the likelihood's var_p: one of phongval.fitting.weights.WEIGHTS
