"""A material's statistics built once, for every weighting of its pixels.

The per-pixel sums (phongval.fitting.statistics: the Gram sums per variance bin, and the n-dependent sums at every
Chebyshev node, the costly part) are taken once over fine bins: the (pixel, channel) values that share the
quantized variance of every weighting asked for (FitConfig.weights' and the measured one, which the noise check
of phongval.fitting.fit uses). Each weighting's SufficientStats then merges the fine bins that share its variance:
the Gram sums add, and the n-dependent sums add in the log domain node by node (log V = env n + F, the merged
envelope the largest), before its Chebyshev coefficients are taken. A change of weights or of sigma_model never
rebuilds a per-pixel sum; the weights enter after the sums, as the likelihood's own do.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .data import MaterialData
from .statistics import VARIANCE_BIN, BinSums, SufficientStats, bin_sums, node_us, stats_from_sums, variance_levels

__all__ = ["StatisticsTable", "statistics_table"]


@dataclass(frozen=True)
class StatisticsTable:
    """names: the weightings; levels (B, W): the quantized log-variance level (multiples of VARIANCE_BIN) of
    weighting w in fine bin b; sums: BinSums over the fine bins."""
    names: tuple
    levels: np.ndarray
    sums: BinSums
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def stats(self, name: str) -> SufficientStats:
        """The SufficientStats of weighting `name` (made once)."""
        if name not in self._cache:
            self._cache[name] = _merged(self.sums, self.levels[:, self.names.index(name)])
        return self._cache[name]


def _merged(sums: BinSums, level: np.ndarray) -> SufficientStats:
    """SufficientStats of the fine bins grouped by `level` (B,)."""
    groups, inv = np.unique(level, return_inverse=True)
    var_g = np.exp(groups * VARIANCE_BIN)
    if len(groups) == len(level):  # every fine bin is its own group: in the groups' order
        order = np.argsort(inv)
        s = sums
        return stats_from_sums(BinSums(count=s.count[order], theta0=s.theta0, fixed=s.fixed[order], env=s.env[order],
                                       logs=s.logs[:, order], has_S=s.has_S), var_g)
    G = len(groups)
    count = np.zeros((G, 3))
    np.add.at(count, inv, sums.count)
    fixed = np.zeros((G,) + sums.fixed.shape[1:])
    np.add.at(fixed, inv, sums.fixed)
    env = np.full((G,) + sums.env.shape[1:], -np.inf)
    np.maximum.at(env, inv, sums.env)
    logs = np.zeros((sums.logs.shape[0], G) + sums.logs.shape[2:])
    if sums.has_S:
        n = (10.0 ** node_us())[:, None, None, None]
        with np.errstate(invalid="ignore"):
            # each fine bin's sum relative to its group's envelope, slopes differenced first: log V_b - env_g n
            x = np.where(np.isfinite(sums.env), (sums.env - env[inv]) * n + sums.logs, -np.inf)
        top = np.full_like(logs, -np.inf)
        np.maximum.at(top, (slice(None), inv), x)
        safe = np.where(np.isfinite(top), top, 0.0)
        acc = np.zeros_like(logs)
        np.add.at(acc, (slice(None), inv), np.exp(x - safe[:, inv]))
        with np.errstate(divide="ignore"):
            logs = np.where(acc > 0, safe + np.log(acc), 0.0)
    merged = BinSums(count=count, theta0=sums.theta0, fixed=fixed, env=env, logs=logs, has_S=sums.has_S)
    return stats_from_sums(merged, var_g)


def statistics_table(data: MaterialData, variances: dict[str, np.ndarray]) -> StatisticsTable:
    """The StatisticsTable of `data` for the weightings {name: the likelihood's variance (P, 3) before
    sigma_model}; centred with the first weighting's."""
    names = tuple(variances)
    keys = np.stack([variance_levels(variances[k]).reshape(-1) for k in names], 1)  # (3P, W)
    fine, idx = np.unique(keys, axis=0, return_inverse=True)
    sums = bin_sums(data, idx.reshape(data.y.shape), len(fine), variances[names[0]])
    return StatisticsTable(names=names, levels=fine, sums=sums)
