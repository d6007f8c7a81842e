"""The settings of a fit."""

from __future__ import annotations

from dataclasses import dataclass


# ------------------------------------------------------------------------------------------------- fit
@dataclass(frozen=True)
class FitConfig:
    """Settings of a fit. walkers/max_steps for emcee; starts = local polishes after the global stage."""
    walkers: int = 32
    max_steps: int = 10000
    min_steps: int = 1000
    global_evals: int = 150
    starts: int = 3
    seed: int = 0
    posterior: bool = True
    moves: str = "de"  # emcee moves: "de" (differential evolution) or "de+snooker" (80/20; benchmarks/bench_moves.py)
    weights: str = "measured"  # the likelihood's var_p: "measured" (data.var) or "model" (`model_weighted`)
