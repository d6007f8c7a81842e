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

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from ..threads import over_range
from .data import MaterialData
from .statistics import (
    UNDERFLOW,
    VARIANCE_BIN,
    BinSums,
    SufficientStats,
    bin_sums,
    node_us,
    stats_from_sums,
    variance_levels,
)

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
    # the fine bins sorted by group, each group one run: sums by reduceat (ufunc.at is ~20x slower here)
    order = np.argsort(inv, kind="stable")
    g_of = inv[order]
    starts = np.searchsorted(g_of, np.arange(len(groups)))
    count = np.add.reduceat(sums.count[order], starts, axis=0)
    fixed = np.add.reduceat(sums.fixed[order], starts, axis=0)
    env = np.maximum.reduceat(sums.env[order], starts, axis=0)
    logs = np.zeros((sums.logs.shape[0], len(groups)) + sums.logs.shape[2:])
    if sums.has_S:
        over_range(_merge_logs, sums.logs.shape[0], 10.0 ** node_us(), np.ascontiguousarray(sums.logs), sums.env,
                   env, inv.astype(np.int64), logs, min_chunk=8)
    merged = BinSums(count=count, theta0=sums.theta0, fixed=fixed, env=env, logs=logs, has_S=sums.has_S)
    return stats_from_sums(merged, var_g)


@nb.njit(cache=True, nogil=True)
def _merge_logs(ns, logs, env, genv, inv, out, lo, hi):
    """out[j, g] = log sum over the fine bins b of group inv[b] of exp((env_b - env_g) n_j + logs[j, b]), per
    (channel, kind): each fine bin's sum relative to its group's envelope (slopes differenced first), added in the
    log domain relative to the largest term (0 where no bin has a term: env_b = -inf). logs (N, B, 3, K), env
    (B, 3, K), genv (G, 3, K), out (N, G, 3, K)."""
    nb_, nc, nk = env.shape
    ng = genv.shape[0]
    for jj in range(lo, hi):  # nodes lo .. hi - 1 (phongval.threads.over_range)
        j = np.int64(jj)
        n = ns[j]
        top = np.full((ng, nc, nk), -np.inf)
        acc = np.zeros((ng, nc, nk))
        for b in range(nb_):
            g = inv[b]
            for c in range(nc):
                for k in range(nk):
                    if env[b, c, k] > -np.inf:
                        x = (env[b, c, k] - genv[g, c, k]) * n + logs[j, b, c, k]
                        if x > top[g, c, k]:
                            top[g, c, k] = x
        for b in range(nb_):
            g = inv[b]
            for c in range(nc):
                for k in range(nk):
                    if env[b, c, k] > -np.inf:
                        t = (env[b, c, k] - genv[g, c, k]) * n + logs[j, b, c, k] - top[g, c, k]
                        if t >= UNDERFLOW:
                            acc[g, c, k] += math.exp(t)
        for g in range(ng):
            for c in range(nc):
                for k in range(nk):
                    out[j, g, c, k] = top[g, c, k] + math.log(acc[g, c, k]) if acc[g, c, k] > 0.0 else 0.0


def unique_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(keys, axis=0, return_inverse=True) of integer rows (N, W), through one int64 key per row (mixed
    radix over each column's range, so the order is the rows' lexicographic one): a 1-d unique, about 12x faster
    than the row-wise one on 3 x 40,000 pixels (0.0077 against 0.092 s)."""
    lo = keys.min(axis=0)
    span = keys.max(axis=0) - lo + 1
    key = np.zeros(len(keys), np.int64)
    for w in range(keys.shape[1]):
        key = key * span[w] + (keys[:, w] - lo[w])
    _, first, idx = np.unique(key, return_index=True, return_inverse=True)
    return keys[first], idx.reshape(-1)


def statistics_table(data: MaterialData, variances: dict[str, np.ndarray]) -> StatisticsTable:
    """The StatisticsTable of `data` for the weightings {name: the likelihood's variance (P, 3) before
    sigma_model}; centred with the first weighting's."""
    names = tuple(variances)
    keys = np.stack([variance_levels(variances[k]).reshape(-1) for k in names], 1)  # (3P, W)
    fine, idx = unique_rows(keys)
    sums = bin_sums(data, idx.reshape(data.y.shape), len(fine), variances[names[0]])
    return StatisticsTable(names=names, levels=fine, sums=sums)
