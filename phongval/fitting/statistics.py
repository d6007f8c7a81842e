"""Sufficient statistics: per (variance bin, channel) sums that make a likelihood evaluation O(bins).

The reference variances are quantized to bins of VARIANCE_BIN (10%) in log sigma^2 -- finer than their own
uncertainty (a variance from B batches is uncertain by sqrt(2/(B-1)), 37% for B = 16) -- and the likelihood is
defined with the quantized values. Within a bin every weight 1/(sigma_b^2 + sigma_model^2) is the same, so the Gram
sums sum_p b_p b_p^T, sum_p b_p r_p and sum_p r_p^2 per (bin, channel) are exact; r = y - theta0 . b is the residual
about a first linear solution (K_A, K_D without S), so that the chi-square of a diffuse fit is a sum of small numbers
even when the noise is 1e-12 of the signal (a specular fit far below its signal remains a difference of large sums:
see phongval.fitting.invariants). Only the entries with S(n) depend on n. Where the highlight misses the material,
they fall by hundreds of decades across n (S ~ exp(n max log V.R)): a polynomial in log10 n cannot follow that even
relative to its own segment, and the Gram the optimiser saw was not the data's (issue 12: K_S = 1e16 on a diffuse
floor). So each is stored as log V(n) = env n + F(log10 n), with env the exact envelope slope of its largest sample
and F (bounded, smooth) tabulated with piecewise Chebyshev interpolation (CHEB_SEGMENTS per decade, CHEB_NODES nodes
each); the S column is scaled per channel by its own size when assembled (`assemble_gram`). Every entry is then
accurate relative to itself: 3e-13 on the floor of issue 12 up to n = 400, 7e-11 at n = 1e6 on a glossy material
(float64 rounding of n log V.R itself; tests/test_fit_trust.py). A likelihood evaluation costs O(bins), whatever the
image size.

This module holds the numba kernels that build and evaluate the statistics; it is longer than 500 lines' worth of
concepts would suggest only because each kernel is spelled out loop by loop (numba compiles loops, not NumPy
expressions, into the O(bins) evaluation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numba as nb
import numpy as np

from ..threads import over_range
from .data import MaterialData
from .model import N_MAX, N_MIN

VARIANCE_BIN = 0.1  # width of the variance bins in natural log (10%)
CHEB_SEGMENTS = 2  # per decade of n, 16 nodes each, interpolating log V - envelope (see "statistics" below)
CHEB_NODES = 16


# ---------------------------------------------------------------------------------------- statistics
# The n-dependent sums, one kind each per (bin, channel): S A, S D, S S, S r+ and S r-, with r = y - theta0 . b the
# residual about a first linear solution theta0 (split into its positive and negative parts so that every sum is of
# non-negative terms). Each such sum is V(n) = sum_p f_p S_p(n)^j (j = 2 for S S); S_p(n) = sum over samples of
# w (V.R)^n falls like exp(n max log V.R), by hundreds of decades over n where the highlight misses the material.
KIND_POWER = np.array([1, 1, 2, 1, 1], np.int64)  # j per kind: S A, S D, S S, S r+, S r-
N_KINDS = 5


def _cheb_nodes(a: float, b: float, q: int) -> np.ndarray:
    k = np.arange(q)
    return 0.5 * (a + b) + 0.5 * (b - a) * np.cos(np.pi * (k + 0.5) / q)


def _cheb_coefficients(values: np.ndarray) -> np.ndarray:
    """Chebyshev coefficients from values at the q Chebyshev nodes (first axis)."""
    q = values.shape[0]
    k = np.arange(q)
    T = np.cos(np.pi * np.outer(np.arange(q), k + 0.5) / q)  # T_j(x_k)
    c = (2.0 / q) * np.tensordot(T, values, axes=(1, 0))
    c[0] *= 0.5
    return c


@dataclass(frozen=True)
class SufficientStats:
    """Per (variance bin, channel) sums that make a likelihood evaluation O(bins).

    var_b (B, 3) float64: the quantized variance of bin b in channel c (1 where empty); count (B, 3); theta0 (3, 3):
    per channel the first linear solution (K_A, K_D, 0) about which the data are centred, r = y - theta0 . b (so that
    the chi-square is a sum of small numbers, not a difference of huge ones when the noise is tiny); fixed (B, 3, 6):
    sums of A^2, A D, D^2, A r, D r, r^2. The n-dependent sums V_k(n), k over KIND_POWER's kinds, are stored as
    log V_k(n) = env_k n + F_k(log10 n): env (B, 3, 5) the envelope slope (j times the largest log V.R among the
    contributing samples; -inf where the sum is 0 for every n) and F, bounded and smooth, as Chebyshev coefficients
    cheb (segments, q, B, 3, 5) in u = log10 n. The likelihood loops over the occupied (bin, channel) entries only,
    in channel-major order: e_chan, e_bin, e_var, e_count, e_fixed (E, 6)."""
    var_b: np.ndarray
    count: np.ndarray
    theta0: np.ndarray
    fixed: np.ndarray
    env: np.ndarray
    cheb: np.ndarray
    u_lo: float
    seg_width: float
    has_S: bool

    @cached_property
    def _entries(self) -> tuple:
        chan, b = np.nonzero(self.count.T > 0)  # channel-major, bins ascending
        return (chan.astype(np.int64), b.astype(np.int64), np.ascontiguousarray(self.var_b[b, chan]),
                np.ascontiguousarray(self.count[b, chan]), np.ascontiguousarray(self.fixed[b, chan]))

    def entries(self) -> tuple:
        """(e_chan, e_bin, e_var, e_count, e_fixed) of the occupied (bin, channel) entries."""
        return self._entries

    def kernel_args(self) -> tuple:
        """The arguments every likelihood kernel takes after (u, s2): the entries, theta0, env, cheb, u_lo, width."""
        return (*self.entries(), self.theta0, self.env, self.cheb, self.u_lo, self.seg_width)


def _bin_sums(idx: np.ndarray, nb_: int, vals: np.ndarray) -> np.ndarray:
    """Sum vals (P, 3, K) into bins idx (P, 3) -> (nb_, 3, K)."""
    out = np.zeros((nb_, 3, vals.shape[2]))
    for c in range(3):
        for k in range(vals.shape[2]):
            out[:, c, k] = np.bincount(idx[:, c], weights=vals[:, c, k], minlength=nb_)
    return out


@nb.njit(cache=True)
def _pixel_log_max(spix, logc, w, npix):
    """(P, 3): per pixel and channel the largest log V.R among the samples that reach it (w > 0); -inf if none."""
    out = np.full((npix, 3), -np.inf)
    for s in range(spix.shape[0]):
        p = spix[s]
        for li in range(logc.shape[1]):
            lc = logc[s, li]
            if lc > -np.inf:
                for c in range(3):
                    if w[s, li, c] > 0.0 and lc > out[p, c]:
                        out[p, c] = lc
    return out


UNDERFLOW = -746.0  # exp(x) is exactly 0.0 in float64 below this: such a term adds nothing to a sum


REACH_OCTAVES = 60  # the entries' octaves of reach run from 2^-60 (and 0) to 2^60
SKIP_MARGIN = 200.0  # e-folds: a sample further below its channel's largest S than UNDERFLOW + this is not summed


def _envelope_pixels(lmax: np.ndarray, idx: np.ndarray, fac: np.ndarray) -> np.ndarray:
    """(P,) bool: the pixels that carry some (bin, channel, kind)'s envelope, the largest lmax among the bin's
    pixels that contribute to that kind (f > 0)."""
    keep = np.zeros(lmax.shape[0], bool)
    for c in range(3):
        for k in range(N_KINDS):
            ok = np.nonzero((fac[:, c, k] > 0) & np.isfinite(lmax[:, c]))[0]
            if len(ok) == 0:
                continue
            order = np.lexsort((lmax[ok, c], idx[ok, c]))  # by bin, then lmax ascending: each bin's last is its top
            b = idx[ok[order], c]
            last = np.r_[b[1:] != b[:-1], True]
            keep[ok[order][last]] = True
    return keep


def _specular_entries(spix, logc, w, lmax, idx, fac) -> tuple:
    """The specular samples' (sample, light) entries that can contribute, from the farthest-reaching down:
    (pixel (E,), log V.R (E,), w (E, 3), reach (E,)). At a given n an entry with n reach < UNDERFLOW adds nothing
    the likelihood can see, and `_node_logs` stops at the first such entry:

    - reach <= dmax = max over the channels with w > 0 of log V.R - lmax_p (<= 0): below it the entry adds exactly
      0 to its pixel's sum;
    - for a pixel that carries no envelope (`_envelope_pixels`), reach <= the entry's log V.R less its channel's
      largest lmax, stretched by UNDERFLOW / (UNDERFLOW - SKIP_MARGIN): the entry is then more than 946 e-folds
      below the channel's largest S, which scales every n-dependent Gram entry (assemble_gram), and whatever its
      weight and factor (e^200 of room) it would add exactly 0 there. Each bin keeps its envelope pixels, so every
      sum that has a term keeps its largest one and stays continuous in n.
    At n = 1e6 only samples within 1e-3 of their channel's peak of log V.R remain."""
    s_idx, l_idx = np.nonzero(np.isfinite(logc))
    lc = logc[s_idx, l_idx]
    p = spix[s_idx]
    ww = w[s_idx, l_idx]  # (E, 3)
    with np.errstate(invalid="ignore"):
        d = np.where(ww > 0, lc[:, None] - lmax[p], -np.inf)
        top = np.array([np.max(lmax[np.isfinite(lmax[:, c]), c], initial=-np.inf) for c in range(3)])
        dc = np.where(ww > 0, lc[:, None] - top, -np.inf)
    dmax = d.max(axis=1)
    far = dc.max(axis=1) * (UNDERFLOW / (UNDERFLOW - SKIP_MARGIN))
    kept = _envelope_pixels(lmax, idx, fac)[p]
    reach = np.where(kept, dmax, np.minimum(dmax, far))
    ok = np.nonzero(np.isfinite(reach))[0]
    # in octaves of -reach, nearest first, and by pixel within each (the sums' memory order): a node stops at the
    # first octave wholly beyond its cut
    with np.errstate(divide="ignore"):
        octave = np.clip(np.floor(np.log2(-reach[ok])) + 1, -REACH_OCTAVES, REACH_OCTAVES).astype(np.int64)
    perm = np.lexsort((p[ok], octave))
    order, octave = ok[perm], octave[perm]
    # no octave where no specular sample reaches a sum (no light, or every entry underflows)
    starts = np.r_[0, np.nonzero(np.diff(octave))[0] + 1, len(order)].astype(np.int64)[:None if len(order) else 1]
    lows = np.where(octave[starts[:-1]] > -REACH_OCTAVES, 2.0 ** (octave[starts[:-1]] - 1), 0.0)
    return (np.ascontiguousarray(p[order]), np.ascontiguousarray(lc[order]), np.ascontiguousarray(ww[order]),
            np.ascontiguousarray(reach[order]), starts, np.ascontiguousarray(lows))


@nb.njit(cache=True)
def _log_positive(x):
    """log x where x > 0, else -inf (math.log, as the node kernel took it term by term)."""
    out = np.full(x.shape, -np.inf)
    flat_x, flat_o = x.reshape(-1), out.reshape(-1)
    for i in range(flat_x.shape[0]):
        if flat_x[i] > 0.0:
            flat_o[i] = math.log(flat_x[i])
    return out


LINEAR_LOG = -700.0  # a term whose log is above this is a normal float64 (the smallest is e^-708): summed as is
LINEAR_GAP = 30.0  # ... where its kind's envelope lies within this many e-folds below the bin's (else in logs)


@nb.njit(cache=True, nogil=True)
def _node_logs(ns, ent_p, ent_lc, ent_w, ent_dmax, oct_starts, oct_lows, lmax, idx, fac, logfac, power, env, out, lo,
               hi):
    """For the nodes lo .. hi - 1 of ns (phongval.threads.over_range): F_k = log V_k(n) - env_k n per (bin,
    channel, kind) into out (N, B, 3, 5).

    Per pixel, S_p(n) = exp(n lmax_p) r_p with r_p = sum w exp(n (log V.R - lmax_p)) >= the largest sample's w > 0,
    so no pixel underflows. Relative to its bin's envelope e = env_SS / 2 (the largest lmax among the bin's pixels),
    q_p = log r_p + n (lmax_p - e), slopes differenced first so that the envelope's own pixel is exact at any n, and
    a term is f S_p^j e^(-n env_k) = f exp(j q_p) exp(n (j e - env_k)). Where that is a normal float64 (its log
    above LINEAR_LOG) and its kind's envelope lies within LINEAR_GAP e-folds of the bin's (the last factor is then a
    number up to e^30, 1 for the kinds of every pixel: S A, S D, S S, and common to the bin's terms: its log is added
    after the sum), f exp(j q_p) is summed as is: one exponential per pixel and channel, at the small n where the
    highlight is broad and every term counts. The others are summed in the
    log domain relative to their entry's largest (a log-sum-exp; a term more than UNDERFLOW below it adds exactly
    0.0 and is not exponentiated), and the two sums are added in the log domain. An entry whose largest exponent
    n dmax is below UNDERFLOW (`_specular_entries`) is not exponentiated either: it would add exactly 0.0."""
    npix = lmax.shape[0]
    nbins = env.shape[0]
    for jj in range(lo, hi):
        j = np.int64(jj)
        n = ns[j]
        cut = UNDERFLOW / n
        r = np.zeros((npix, 3))
        seen = np.zeros(npix, np.bool_)
        touched = np.empty(npix, np.int64)
        nt = 0
        for o in range(oct_starts.shape[0] - 1):
            if -oct_lows[o] < cut:
                break  # the octaves run from the nearest out (`_specular_entries`): the rest are beyond the cut
            for e in range(oct_starts[o], oct_starts[o + 1]):
                if ent_dmax[e] < cut:
                    continue
                p = ent_p[e]
                if not seen[p]:
                    seen[p] = True
                    touched[nt] = p
                    nt += 1
                lc = ent_lc[e]
                e0 = math.exp(n * (lc - lmax[p, 0]))
                same = lmax[p, 1] == lmax[p, 0] and lmax[p, 2] == lmax[p, 0]
                for c in range(3):
                    wv = ent_w[e, c]
                    if wv > 0.0:
                        r[p, c] += wv * (e0 if same else math.exp(n * (lc - lmax[p, c])))
        gap = np.zeros((nbins, 3, N_KINDS))  # n (j e - env_k), >= 0
        for b in range(nbins):
            for c in range(3):
                for k in range(N_KINDS):
                    gap[b, c, k] = n * (0.5 * power[k] * env[b, c, 2] - env[b, c, k])
        lin = np.zeros((nbins, 3, N_KINDS))
        tmax = np.full((nbins, 3, N_KINDS), -np.inf)
        term_at = np.empty(nt * 3 * N_KINDS, np.int64)  # the log-domain terms: flat (bin, channel, kind) and value
        term_val = np.empty(nt * 3 * N_KINDS)
        nterm = 0
        for i in range(nt):
            p = touched[i]
            for c in range(3):
                if r[p, c] <= 0.0:
                    continue
                lr = math.log(r[p, c])
                b = idx[p, c]
                q = lr + n * (lmax[p, c] - 0.5 * env[b, c, 2])
                eq = math.exp(q) if q > 0.5 * LINEAR_LOG else 0.0
                for k in range(N_KINDS):
                    lf = logfac[p, c, k]
                    if lf > -np.inf:
                        if eq > 0.0 and gap[b, c, k] <= LINEAR_GAP and lf + power[k] * q > LINEAR_LOG:
                            lin[b, c, k] += fac[p, c, k] * (eq if power[k] == 1 else eq * eq)  # times e^gap below
                        else:
                            # the slopes differenced first: the envelope's own pixel is exact at any n
                            t = lf + power[k] * lr + n * (power[k] * lmax[p, c] - env[b, c, k])
                            term_at[nterm] = (b * 3 + c) * N_KINDS + k
                            term_val[nterm] = t
                            nterm += 1
                            if t > tmax[b, c, k]:
                                tmax[b, c, k] = t
        acc = np.zeros((nbins, 3, N_KINDS))
        flat_acc, flat_tmax = acc.reshape(-1), tmax.reshape(-1)
        for m in range(nterm):
            t = term_val[m] - flat_tmax[term_at[m]]
            if t >= UNDERFLOW:
                flat_acc[term_at[m]] += math.exp(t)
        for b in range(nbins):
            for c in range(3):
                for k in range(N_KINDS):
                    a = tmax[b, c, k] + math.log(acc[b, c, k]) if acc[b, c, k] > 0.0 else -np.inf
                    li = math.log(lin[b, c, k]) + gap[b, c, k] if lin[b, c, k] > 0.0 else -np.inf
                    hi, lo = (a, li) if a >= li else (li, a)
                    out[j, b, c, k] = hi + math.log1p(math.exp(lo - hi)) if hi > -np.inf else 0.0


def variance_levels(var: np.ndarray) -> np.ndarray:
    """Each variance's level: log variance in units of VARIANCE_BIN, rounded to the nearest integer."""
    return np.floor(np.log(np.maximum(var, 1e-300)) / VARIANCE_BIN + 0.5).astype(np.int64)


def quantize_variance(var: np.ndarray) -> np.ndarray:
    """The variances the likelihood uses: exp of log variance rounded to the nearest multiple of VARIANCE_BIN."""
    return np.exp(variance_levels(var) * VARIANCE_BIN)


def _first_solution(data: MaterialData, A: np.ndarray, var: np.ndarray) -> np.ndarray:
    """theta0 (3, 3): per channel the weighted least-squares (K_A, K_D) without S and without bounds (weights
    1 / var), the centre of the statistics (any value is exact; a close one keeps the sums small)."""
    th = np.zeros((3, 3))
    w = 1.0 / np.sqrt(quantize_variance(var))
    for c in range(3):
        cols = [k for k, col in ((0, A[:, c]), (1, data.D[:, c])) if np.any(col != 0)]
        if not cols:
            continue
        X = np.stack([(A[:, c], data.D[:, c])[k] for k in cols], 1) * w[:, c:c + 1]
        sol = np.linalg.lstsq(X, data.y[:, c] * w[:, c], rcond=None)[0]
        th[c, cols] = sol
    return th


def _envelopes(lmax: np.ndarray, idx: np.ndarray, fac: np.ndarray, nbins: int) -> np.ndarray:
    """env (B, 3, 5): per entry and kind the largest j lmax_p over its contributing pixels (f > 0); -inf if none."""
    env = np.full((nbins, 3, N_KINDS), -np.inf)
    for c in range(3):
        for k in range(N_KINDS):
            ok = (fac[:, c, k] > 0) & np.isfinite(lmax[:, c])
            np.maximum.at(env[:, c, k], idx[ok, c], KIND_POWER[k] * lmax[ok, c])
    return env


def segments() -> tuple[float, float, int]:
    """(u_lo, segment width, segments) of the piecewise Chebyshev tables in u = log10 n."""
    u_lo, u_hi = math.log10(N_MIN), math.log10(N_MAX)
    nseg = int(round((u_hi - u_lo) * CHEB_SEGMENTS))
    return u_lo, (u_hi - u_lo) / nseg, nseg


def node_us() -> np.ndarray:
    """The u = log10 n of every Chebyshev node, segment by segment (each from its top to its bottom)."""
    u_lo, width, nseg = segments()
    return np.concatenate([_cheb_nodes(u_lo + s * width, u_lo + (s + 1) * width, CHEB_NODES) for s in range(nseg)])


@dataclass(frozen=True)
class BinSums:
    """The per-pixel sums of a material, summed per bin: any partition of its (pixel, channel) values that every
    weighting respects (fitting.table). count (B, 3); theta0 (3, 3) the centre (SufficientStats); fixed (B, 3, 6);
    env (B, 3, 5) the envelopes of the n-dependent sums; logs (N, B, 3, 5) F_k = log V_k(n) - env_k n at the
    Chebyshev nodes (`node_us`), 0 where a sum is 0 for every n; has_S: any specular sample reaches the material."""
    count: np.ndarray
    theta0: np.ndarray
    fixed: np.ndarray
    env: np.ndarray
    logs: np.ndarray
    has_S: bool


def bin_sums(data: MaterialData, idx: np.ndarray, nbins: int, centre_var: np.ndarray) -> BinSums:
    """BinSums of `data` over the bins idx (P, 3) int (0 .. nbins - 1), centred on the first linear solution with
    weights 1 / centre_var. The expensive part, the n-dependent sums at every node (`_node_logs`), is here."""
    idx = np.ascontiguousarray(idx, dtype=np.int64)
    count = _bin_sums(idx, nbins, np.ones(data.y.shape + (1,)))[..., 0]
    A = np.ascontiguousarray(np.broadcast_to(data.A, data.y.shape))
    theta0 = _first_solution(data, A, centre_var)
    r = data.y - theta0[:, 0] * A - theta0[:, 1] * data.D
    fixed = _bin_sums(idx, nbins, np.stack([A * A, A * data.D, data.D * data.D, A * r, data.D * r, r * r], -1))
    nodes = node_us()
    logs = np.zeros((len(nodes), nbins, 3, N_KINDS))
    env = np.full((nbins, 3, N_KINDS), -np.inf)
    has_S = len(data.spix) > 0
    if has_S:
        logc = data.log_cos
        lmax = _pixel_log_max(data.spix, logc, data.w, data.n_pixels)
        fac = np.ascontiguousarray(np.stack([A, data.D, np.ones_like(r), np.maximum(r, 0), np.maximum(-r, 0)], -1))
        env = _envelopes(lmax, idx, fac, nbins)
        ent = _specular_entries(data.spix, logc, data.w, lmax, idx, fac)
        over_range(_node_logs, len(nodes), 10.0 ** nodes, *ent, lmax, idx, fac, _log_positive(fac), KIND_POWER,
                   np.where(np.isfinite(env), env, 0.0), logs, min_chunk=1)
        has_S = bool(np.any(np.isfinite(env[:, :, 2])))
    return BinSums(count=count, theta0=theta0, fixed=fixed, env=env, logs=logs, has_S=has_S)


def stats_from_sums(sums: BinSums, var_b: np.ndarray) -> SufficientStats:
    """The SufficientStats of BinSums whose bin b has the likelihood's variance var_b[b] (B,), every pixel of it
    alike: the Chebyshev coefficients of each segment from its nodes' logs."""
    u_lo, width, nseg = segments()
    nbins = sums.count.shape[0]
    cheb = np.zeros((nseg, CHEB_NODES, nbins, 3, N_KINDS))
    if sums.has_S:
        for s in range(nseg):
            # nodes run from the segment's top to its bottom (cos), matching _cheb_coefficients' x_k
            cheb[s] = _cheb_coefficients(sums.logs[s * CHEB_NODES:(s + 1) * CHEB_NODES])
    var = np.where(sums.count > 0, np.asarray(var_b, float)[:, None], 1.0)
    return SufficientStats(var_b=var, count=sums.count, theta0=sums.theta0, fixed=sums.fixed, env=sums.env,
                           cheb=cheb, u_lo=u_lo, seg_width=width, has_S=sums.has_S)


def sufficient_stats(data: MaterialData) -> SufficientStats:
    """The statistics of `data` with the likelihood's variances data.lik_var (fitting.table builds them once for
    several weightings)."""
    level = variance_levels(data.lik_var)  # the quantized log variance
    levels, idx = np.unique(level, return_inverse=True)  # only occupied bins are kept
    sums = bin_sums(data, idx.reshape(level.shape), len(levels), data.lik_var)
    return stats_from_sums(sums, np.exp(levels * VARIANCE_BIN))


@nb.njit(cache=True)
def _spec_at(cheb, u, u_lo, width, out):
    """F_k at one u = log10 n into out (B, 3, 5): sum_j T_j(x) c_j, with T_j from the three-term recurrence
    (|T_j| <= 1) and the sum taken elementwise over the contiguous coefficients."""
    nseg = cheb.shape[0]
    seg = int((u - u_lo) / width)
    seg = min(max(seg, 0), nseg - 1)
    x = 2.0 * (u - (u_lo + seg * width)) / width - 1.0
    x = min(max(x, -1.0), 1.0)
    q = cheb.shape[1]
    flat = out.reshape(-1)
    c = cheb[seg].reshape(q, -1)
    m = flat.shape[0]
    for i in range(m):
        flat[i] = c[0, i]
    t_prev = 1.0
    t = x
    for j in range(1, q):
        for i in range(m):
            flat[i] += t * c[j, i]
        t_prev, t = t, 2.0 * x * t - t_prev


@nb.njit(cache=True)
def _add_specular(w, b, c, t, n, env, spec, G, g):
    """Add entry (bin b, channel c)'s n-dependent sums, weight w, to G[c] and g[c], each as exp of its log less the
    channel's scale (that of bin t's S S): slopes and logs are differenced first, so the dominant entry is exact."""
    for k in range(N_KINDS):
        if env[b, c, k] > -np.inf:
            half = 0.5 * KIND_POWER[k]
            v = w * math.exp((env[b, c, k] - half * env[t, c, 2]) * n + spec[b, c, k] - half * spec[t, c, 2])
            if k == 0:
                G[c, 0, 2] += v
            elif k == 1:
                G[c, 1, 2] += v
            elif k == 2:
                G[c, 2, 2] += v
            elif k == 3:
                g[c, 2] += v
            else:
                g[c, 2] -= v


@nb.njit(cache=True)
def assemble_gram(u, s2, e_chan, e_bin, e_var, e_count, e_fixed, theta0, env, cheb, u_lo, width, has_S, spec, G, g,
              yy, lsc):
    """Weighted Gram G (3, 3, 3) [channel, term, term], g (3, 3) = sum w b r, yy (3,) = sum w r^2 over the occupied
    (bin, channel) entries, with the S column scaled by exp(-lsc[c]) per channel (lsc (3,) written here: half the
    log of the largest S S entry, so the scaled entries are O(1) however far S(n) has fallen); returns
    sum_p log(var_p + s2)."""
    n = 10.0 ** u
    for c in range(3):
        for i in range(3):
            g[c, i] = 0.0
            for j in range(3):
                G[c, i, j] = 0.0
        yy[c] = 0.0
        lsc[c] = 0.0
    top = np.full(3, -1, np.int64)  # per channel the bin of the largest S S entry
    if has_S:
        _spec_at(cheb, u, u_lo, width, spec)
        best = np.full(3, -np.inf)
        for e in range(e_var.shape[0]):
            c, b = e_chan[e], e_bin[e]
            if env[b, c, 2] > -np.inf:
                val = env[b, c, 2] * n + spec[b, c, 2]
                if val > best[c]:
                    best[c], top[c] = val, b
        for c in range(3):
            if top[c] >= 0:
                lsc[c] = 0.5 * best[c]
    logdet = 0.0
    for e in range(e_var.shape[0]):
        c = e_chan[e]
        vv = e_var[e] + s2
        w = 1.0 / vv
        logdet += e_count[e] * math.log(vv)
        f = e_fixed[e]
        G[c, 0, 0] += w * f[0]
        G[c, 0, 1] += w * f[1]
        G[c, 1, 1] += w * f[2]
        g[c, 0] += w * f[3]
        g[c, 1] += w * f[4]
        yy[c] += w * f[5]
        if top[c] >= 0:
            _add_specular(w, e_bin[e], c, top[c], n, env, spec, G, g)
    for c in range(3):
        G[c, 1, 0] = G[c, 0, 1]
        G[c, 2, 0] = G[c, 0, 2]
        G[c, 2, 1] = G[c, 1, 2]
    return logdet
