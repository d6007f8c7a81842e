"""Fitting the seed's Phong parameters to a physical reference, with honest uncertainty.

For material m and channel c, over the pixels fully covered by m (every k x k sample on m and reflecting):

    y_pc ~ K_A,c A_c + K_D,c D_pc + K_S,c S_pc(n),    sigma_pc^2 = var_pc + sigma_model^2

with A_c the ambient basis (I_AL,c; or 1 for a path reference of a scene without ambient light, so that K_A is the
indirect radiance; absent for a direct reference without ambient light), D and S(n) the caster's basis terms, and the
known emission K_E E_p subtracted from y. sigma_model, a nuisance parameter shared by the channels, is the model
discrepancy: without it the posterior of an approximate model is absurdly narrow.

Sufficient statistics. The reference variances are quantized to bins of VARIANCE_BIN (10%) in log sigma^2 -- finer
than their own uncertainty (a variance from B batches is uncertain by sqrt(2/(B-1)), 37% for B = 16) -- and
the likelihood is defined with the quantized values. Within a bin every weight 1/(sigma_b^2 + sigma_model^2) is the
same, so the Gram sums sum_p b_p b_p^T, sum_p b_p r_p and sum_p r_p^2 per (bin, channel) are exact; r = y - theta0 . b
is the residual about a first linear solution (K_A, K_D without S), so that the chi-square of a diffuse fit is a sum
of small numbers even when the noise is 1e-12 of the signal (a specular fit far below its signal remains a
difference of large sums: see "Invariants"). Only the entries with S(n) depend on n. Where the highlight misses the material, they fall by
hundreds of decades across n (S ~ exp(n max log V.R)): a polynomial in log10 n cannot follow that even relative to
its own segment, and the Gram the optimiser saw was not the data's (issue 12: K_S = 1e16 on a diffuse floor). So
each is stored as log V(n) = env n + F(log10 n), with env the exact envelope slope of its largest sample and F
(bounded, smooth) tabulated with piecewise Chebyshev interpolation (CHEB_SEGMENTS per decade, CHEB_NODES nodes
each); the S column is scaled per channel by its own size when assembled. Every entry is then accurate relative to
itself: 3e-13 on the floor of issue 12 up to n = 400, 7e-11 at n = 1e6 on a glossy material (float64 rounding of
n log V.R itself; tests/test_fit_trust.py). A likelihood evaluation costs O(bins), whatever the image size.

Optimum (variable projection). For fixed (n, sigma_model) the linear K >= 0 solve a 3-variable non-negative least
squares exactly (all active sets are enumerated), so nlopt searches only log10 n and log10 sigma_model: a global
stage (GN_DIRECT_L, deterministic) and local polishes (LN_BOBYQA) from the best points found.

Invariants (issue 12), checked in every fit at the optimum and recorded in diagnostics.invariants, each broken one a
flag in diagnostics.flags and a logging warning: every n-dependent Gram entry equals its pixel sum (GRAM_TOL); the
statistics' chi-square equals the pixel sum to CHI2_INVARIANT_TOL beyond the rounding its entries' measured errors
make of it at the optimum's K (chi2_precision, flagged when above CHI2_PRECISION_FLAG); -log L at the optimum is
no worse than at the BSDF-derived starting values; no nlopt stage failed; no correlation is undefined. Their cost
is under 1% of a fit (benchmarks/bench_fit.py --invariants-only).

Posterior (emcee, differential-evolution moves). Flat priors on 0 <= K <= K_MAX, log-uniform on n in [N_MIN, N_MAX] and on
sigma_model in [SIGMA_MODEL_FLOOR x median noise, 10 x the rms signal]; walkers start in a ball around the optimum
shaped by the Laplace approximation; the run stops when it has converged -- the chain is longer than 50
autocorrelation times (emcee's own criterion) and every rank-normalised split R-hat is below 1.01 (ArviZ) -- or at
exactly the cap of max_steps, which is reported as not converged. ESS (bulk and tail) is ArviZ's.

Leaving out what the data cannot support: a term whose basis column is (nearly) zero on the material's pixels is
fixed at 0 with the reason (no highlight visible -> K_S and n; no ambient light and a direct reference -> K_A); the
nested models (D, A+D, D+S, A+D+S) are compared by BIC and the choice is reported.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from functools import cached_property

import numba as nb
import numpy as np

from .errors import InputError, PhongvalError
from .noise import (OWN_REALISATION_CORR, footprint_variance, model_variance, noise_variance,
                    own_realisation_correlation)

__all__ = ["MaterialData", "material_data", "material_variance", "SufficientStats", "sufficient_stats", "quantize_variance", "FitConfig",
           "FitResult", "fit_material", "ProfileLikelihood", "ProfileOptimum", "LogPosterior", "profile_optimum",
           "N_MIN", "N_MAX", "K_MAX", "outside_prior", "VARIANCE_BIN", "MODELS", "MIN_PIXELS", "CHUNK", "RHAT_MAX",
           "CHI2_INVARIANT_TOL", "GRAM_TOL", "laplace_widths", "with_posterior"]

N_MIN, N_MAX = 0.1, 1e6
K_MAX = 1e6  # upper end of the flat prior on every K (far above any physical value)
VARIANCE_BIN = 0.1  # width of the variance bins in natural log (10%)
SIGMA_MODEL_FLOOR = 1e-2  # lower bound of sigma_model, relative to the median noise: below it sigma_model is unmeasurable
CHEB_SEGMENTS = 2  # per decade of n, 16 nodes each, interpolating log V - envelope (see "statistics" below)
CHEB_NODES = 16
TERMS = ("A", "D", "S")
MODELS = ("A", "D", "A+D", "D+S", "A+D+S")  # "A" only where no light but the ambient reaches a material
PARAM_NAMES = {"A": "k_a", "D": "k_d", "S": "k_s"}
FULL_MODEL_PARAMETERS = 11  # A+D+S: K_A, K_D, K_S per channel, n and sigma_model
MIN_PIXELS = FULL_MODEL_PARAMETERS // 3 + 1  # a material needs more values (3 per pixel) than that: 4 pixels
CHI2_INVARIANT_TOL = 1e-9  # issue 12: the statistics' chi-square equals the pixel sum at the optimum, relative
GRAM_TOL = 1e-9  # each n-dependent Gram entry against its pixel sum, relative to the sum of its terms' magnitudes
CHI2_PRECISION_FLAG = 0.1  # a chi-square rounding-limited beyond this (0.05 in log L) is flagged
NLL_START_TOL = 1e-9  # relative slack of "-log L at the optimum is no worse than at the starting values"
TINY_SPECULAR = 1e-3  # a specular term below this fraction of the diffuse signal absorbs a bias, not a highlight
CHUNK = 250  # emcee steps between convergence checks (the last chunk is shortened to the cap)

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------------------------------- data
@dataclass(frozen=True)
class MaterialData:
    """The fit's data for one material. y, var (P, 3); A (3,) ambient basis per channel; D (P, 3); the specular
    samples: spix (S,) index into the P pixels, h (S, n_l) = 1 - V.R, w (S, n_l, 3) = I_L v / (samples of the pixel)."""
    material: str
    pixels: np.ndarray
    y: np.ndarray
    var: np.ndarray
    A: np.ndarray
    D: np.ndarray
    spix: np.ndarray
    h: np.ndarray
    w: np.ndarray
    ambient_kind: str  # "I_AL", "unit" or "none"
    n_bsdf: float | None = None  # the shininess its BSDF converts to (the lobe the reference holds), if glossy
    samples: np.ndarray | None = None  # (P,) camera samples per pixel
    start: np.ndarray | None = None  # (3, 3) float64 [channel, K_A K_D K_S]: the BSDF-derived starting values
    n_start: float = 1.0  # the BSDF-derived starting shininess
    footprint: np.ndarray | None = None  # (P, 3) the part of var that shadow edges inside pixels add (material_variance)
    h_half: np.ndarray | None = None  # (S, n_l) float32 1 - N.H of the specular samples (the model family's Blinn)
    v_dot_h: np.ndarray | None = None  # (S, n_l) float32 V.H (the model family's Schlick); None without half vectors

    @property
    def n_pixels(self) -> int:
        return len(self.pixels)

    @property
    def log_cos(self) -> np.ndarray:
        """log(V.R) per specular sample and light, (S, n_l); -inf where V.R <= 0."""
        with np.errstate(divide="ignore"):
            return np.where(self.h < 1.0, np.log1p(-np.minimum(self.h, 1.0)), -np.inf)

    def specular(self, n: float) -> np.ndarray:
        """S_pc(n) = mean over the pixel's samples of sum_l (V.R_l)^n I_l v_l, shape (P, 3)."""
        out = np.zeros((self.n_pixels, 3))
        _accumulate_specular(self.spix, self.log_cos, self.w, float(n), out)
        return out


@nb.njit(cache=True)
def _accumulate_specular(spix, logc, w, n, out):
    """out[p] += sum over p's samples and lights of exp(n log(V.R)) I v (the only evaluation of S(n))."""
    for s in range(spix.shape[0]):
        p = spix[s]
        for li in range(logc.shape[1]):
            lc = logc[s, li]
            if lc > -np.inf:
                f = math.exp(n * lc)
                for c in range(3):
                    out[p, c] += f * w[s, li, c]


def material_variance(basis, reference, m: int, k_d, flat: np.ndarray) -> np.ndarray:
    """(P, 3) the variance the fit assumes at pixels `flat` (flattened indices) of material index m: the
    reference's noise (noise.noise_variance) with the footprint terms of shadow and terminator edges inside a pixel
    (noise.footprint_variance), weighted by k_d (the BSDF-derived K_D)."""
    mean = reference.mean.reshape(-1, 3)[flat]
    footprint = None
    if basis.diffuse_sq is not None and basis.light_set_varies is not None:
        footprint = footprint_variance(k_d, basis.diffuse[m].reshape(-1, 3)[flat],
                                       basis.diffuse_sq[m].reshape(-1, 3)[flat], basis.samples.reshape(-1)[flat],
                                       basis.light_set_varies.reshape(-1)[flat], reference.meta.get("spp"))
    return noise_variance(mean, reference.variance.reshape(-1, 3)[flat], footprint)


def material_data(scene, basis, reference, material: str, integrator: str, exclude: np.ndarray | None = None
                  ) -> MaterialData:
    """Collect the pixels fully covered by `material`, its basis and the reference there; `exclude` (H, W) bool
    marks pixels to leave out (where Mitsuba and the caster disagree)."""
    m = scene.material_index(material)
    mat = scene.materials[m]
    if not mat.fittable:
        raise InputError(f"material {material!r}: not fittable ({mat.reason})")
    H, W = basis.shape
    if reference.mean.shape[:2] != (H, W):
        raise InputError(f"reference is {reference.mean.shape[1]}x{reference.mean.shape[0]}, the scene renders "
                         f"{W}x{H}; expected the same size")
    reference.check_finite("reference")
    sel = basis.pure[m] & (basis.coverage[m] >= 1.0 - 1e-12)
    left_out = 0
    if exclude is not None:
        left_out = int((sel & np.asarray(exclude, bool)).sum())
        sel = sel & ~np.asarray(exclude, bool)
    flat = np.nonzero(sel.reshape(-1))[0]
    if len(flat) == 0 and left_out:
        raise PhongvalError(f"material {material!r}: all {left_out} of its pixels are left out, because Mitsuba and "
                            f"the caster disagree there (see the correspondence check); nothing to fit")
    if len(flat) == 0:
        raise PhongvalError(f"material {material!r}: no pixel is fully covered by it; nothing to fit")
    if len(flat) < MIN_PIXELS:
        raise PhongvalError(f"material {material!r}: only {len(flat)} fully covered pixel(s), {3 * len(flat)} values; "
                            f"expected at least {MIN_PIXELS} pixels, more values than the {FULL_MODEL_PARAMETERS} "
                            f"parameters of the full model A+D+S; render it larger (--resolution)")
    y = reference.mean.reshape(-1, 3)[flat] - mat.phong.k_e * basis.emission[m].reshape(-1)[flat, None]
    mean = reference.mean.reshape(-1, 3)[flat]
    var = material_variance(basis, reference, m, mat.phong.k_d, flat)
    footprint = var - noise_variance(reference.mean.reshape(-1, 3)[flat], reference.variance.reshape(-1, 3)[flat])
    if np.any(basis.ambient > 0):
        A, kind = np.asarray(basis.ambient, float), "I_AL"
    elif integrator == "path":
        A, kind = np.ones(3), "unit"
    else:
        A, kind = np.zeros(3), "none"
    D = basis.diffuse[m].reshape(-1, 3)[flat]
    pix, h, w, h_half, v_dot_h = (tuple(basis.specular_samples[m]) + (None, None))[:5]
    lut = np.full(H * W, -1, np.int64)
    lut[flat] = np.arange(len(flat))
    keep = lut[pix] >= 0
    glossy = np.any(np.asarray(mat.phong.k_s) > 0) and mat.phong.shininess > 1
    nsamp = basis.samples.reshape(-1)[flat]
    start = np.stack([mat.phong.k_a, mat.phong.k_d, mat.phong.k_s], 1).astype(np.float64)
    return MaterialData(n_bsdf=float(mat.phong.shininess) if glossy else None, samples=nsamp, start=start,
                        n_start=float(mat.phong.shininess),
                        material=material, pixels=flat, y=y, var=var, footprint=footprint, A=A, D=D, spix=lut[pix][keep],
                        h=np.ascontiguousarray(h[keep]),
                        w=np.ascontiguousarray(w[keep]), ambient_kind=kind,
                        h_half=None if h_half is None else np.ascontiguousarray(h_half[keep]),
                        v_dot_h=None if v_dot_h is None else np.ascontiguousarray(v_dot_h[keep]))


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


@nb.njit(cache=True, parallel=True)
def _node_logs(ns, spix, logc, w, lmax, idx, fac, power, env, out):
    """For every n in ns: F_k = log V_k(n) - env_k n per (bin, channel, kind) into out (N, B, 3, 5), summed in the
    log domain. Per pixel, S_p(n) = exp(n lmax_p) r_p with r_p = sum w exp(n (log V.R - lmax_p)) >= the largest
    sample's w > 0, so no pixel underflows; a pixel's term relative to its entry's envelope is
    log f + j log r_p + n (j lmax_p - env), at most log f + j log r_p, and a log-sum-exp adds the terms."""
    npix = lmax.shape[0]
    nbins = env.shape[0]
    for jj in nb.prange(ns.shape[0]):
        j = np.int64(jj)
        n = ns[j]
        r = np.zeros((npix, 3))
        for s in range(spix.shape[0]):
            p = spix[s]
            for li in range(logc.shape[1]):
                lc = logc[s, li]
                if lc > -np.inf:
                    e0 = math.exp(n * (lc - lmax[p, 0]))
                    same = lmax[p, 1] == lmax[p, 0] and lmax[p, 2] == lmax[p, 0]
                    for c in range(3):
                        wv = w[s, li, c]
                        if wv > 0.0:
                            r[p, c] += wv * (e0 if same else math.exp(n * (lc - lmax[p, c])))
        tmax = np.full((nbins, 3, N_KINDS), -np.inf)
        terms = np.full((npix, 3, N_KINDS), -np.inf)
        for p in range(npix):
            for c in range(3):
                if r[p, c] <= 0.0:
                    continue
                lr = math.log(r[p, c])
                b = idx[p, c]
                for k in range(N_KINDS):
                    f = fac[p, c, k]
                    if f > 0.0:
                        t = math.log(f) + power[k] * lr + n * (power[k] * lmax[p, c] - env[b, c, k])
                        terms[p, c, k] = t
                        if t > tmax[b, c, k]:
                            tmax[b, c, k] = t
        acc = np.zeros((nbins, 3, N_KINDS))
        for p in range(npix):
            for c in range(3):
                b = idx[p, c]
                for k in range(N_KINDS):
                    if terms[p, c, k] > -np.inf:
                        acc[b, c, k] += math.exp(terms[p, c, k] - tmax[b, c, k])
        for b in range(nbins):
            for c in range(3):
                for k in range(N_KINDS):
                    out[j, b, c, k] = tmax[b, c, k] + math.log(acc[b, c, k]) if acc[b, c, k] > 0.0 else 0.0


def _variance_levels(var: np.ndarray) -> np.ndarray:
    return np.floor(np.log(np.maximum(var, 1e-300)) / VARIANCE_BIN + 0.5).astype(np.int64)


def quantize_variance(var: np.ndarray) -> np.ndarray:
    """The variances the likelihood uses: exp of log variance rounded to the nearest multiple of VARIANCE_BIN."""
    return np.exp(_variance_levels(var) * VARIANCE_BIN)


def _first_solution(data: MaterialData, A: np.ndarray) -> np.ndarray:
    """theta0 (3, 3): per channel the weighted least-squares (K_A, K_D) without S and without bounds, the centre of
    the statistics (any value is exact; a close one keeps the sums small)."""
    th = np.zeros((3, 3))
    w = 1.0 / np.sqrt(quantize_variance(data.var))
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


def sufficient_stats(data: MaterialData) -> SufficientStats:
    level = _variance_levels(data.var)  # the quantized log variance
    levels, idx = np.unique(level, return_inverse=True)  # only occupied bins are kept
    idx = idx.reshape(level.shape)
    nbins = len(levels)
    count = _bin_sums(idx, nbins, np.ones(data.var.shape + (1,)))[..., 0]
    var_b = np.where(count > 0, np.exp(levels * VARIANCE_BIN)[:, None], 1.0)
    A = np.ascontiguousarray(np.broadcast_to(data.A, data.y.shape))
    theta0 = _first_solution(data, A)
    r = data.y - theta0[:, 0] * A - theta0[:, 1] * data.D
    fixed = _bin_sums(idx, nbins, np.stack([A * A, A * data.D, data.D * data.D, A * r, data.D * r, r * r], -1))
    has_S = len(data.spix) > 0
    u_lo, u_hi = math.log10(N_MIN), math.log10(N_MAX)
    nseg = int(round((u_hi - u_lo) * CHEB_SEGMENTS))
    width = (u_hi - u_lo) / nseg
    cheb = np.zeros((nseg, CHEB_NODES, nbins, 3, N_KINDS))
    env = np.full((nbins, 3, N_KINDS), -np.inf)
    if has_S:
        logc = data.log_cos
        lmax = _pixel_log_max(data.spix, logc, data.w, data.n_pixels)
        fac = np.ascontiguousarray(np.stack([A, data.D, np.ones_like(r), np.maximum(r, 0), np.maximum(-r, 0)], -1))
        env = _envelopes(lmax, idx, fac, nbins)
        nodes = np.concatenate([_cheb_nodes(u_lo + s * width, u_lo + (s + 1) * width, CHEB_NODES)
                                for s in range(nseg)])
        vals = np.zeros((len(nodes), nbins, 3, N_KINDS))
        _node_logs(10.0 ** nodes, data.spix, logc, data.w, lmax, np.ascontiguousarray(idx), fac, KIND_POWER,
                   np.where(np.isfinite(env), env, 0.0), vals)
        for s in range(nseg):
            # nodes run from the segment's top to its bottom (cos), matching _cheb_coefficients' x_k
            cheb[s] = _cheb_coefficients(vals[s * CHEB_NODES:(s + 1) * CHEB_NODES])
        has_S = bool(np.any(np.isfinite(env[:, :, 2])))
    return SufficientStats(var_b=var_b, count=count, theta0=theta0, fixed=fixed, env=env, cheb=cheb, u_lo=u_lo,
                           seg_width=width, has_S=has_S)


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
def _assemble(u, s2, e_chan, e_bin, e_var, e_count, e_fixed, theta0, env, cheb, u_lo, width, has_S, spec, G, g,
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


@nb.njit(cache=True)
def _solve_sub(G, h, mask, th):
    """Solve G_FF theta_F = h_F for the set F = bits of mask (<= 3 unknowns), Gaussian elimination. False if
    singular (a pivot below 1e-14 of the largest diagonal entry, or not positive)."""
    idx = np.empty(3, np.int64)
    m = 0
    scale = 0.0
    for i in range(3):
        if mask & (1 << i):
            idx[m] = i
            m += 1
            scale = max(scale, abs(G[i, i]))
    a = np.empty((3, 4))
    for r in range(m):
        for c in range(m):
            a[r, c] = G[idx[r], idx[c]]
        a[r, m] = h[idx[r]]
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if abs(a[piv, col]) <= max(1e-300, 1e-14 * scale):
            return False
        if piv != col:
            for c in range(m + 1):
                a[col, c], a[piv, c] = a[piv, c], a[col, c]
        for r in range(col + 1, m):
            f = a[r, col] / a[col, col]
            for c in range(col, m + 1):
                a[r, c] -= f * a[col, c]
    for i in range(3):
        th[i] = 0.0
    for r in range(m - 1, -1, -1):
        v = a[r, m]
        for c in range(r + 1, m):
            v -= a[r, c] * th[idx[c]]
        th[idx[r]] = v / a[r, r]
    return True


@nb.njit(cache=True)
def _centred_value(G, g, th0, th):
    """chi^2 - sum w r^2 at theta: d^T G d - 2 d^T g with d = theta - theta0 (small numbers, no cancellation)."""
    val = 0.0
    for i in range(3):
        di = th[i] - th0[i]
        for j in range(3):
            val += di * G[i, j] * (th[j] - th0[j])
        val -= 2.0 * di * g[i]
    return val


@nb.njit(cache=True)
def _nnls3(G, g, th0, free_mask, best):
    """Exact non-negative least squares over the terms in free_mask: every active set is tried (<= 7) and theta = 0.
    g is centred (sum w b r); returns chi^2 - sum w r^2 at the best theta (written to best)."""
    th = np.empty(3)
    h = np.empty(3)
    for i in range(3):
        h[i] = g[i]
        for j in range(3):
            h[i] += G[i, j] * th0[j]
        best[i] = 0.0
    best_val = _centred_value(G, g, th0, best)
    for mask in range(1, 8):
        if mask & ~free_mask:
            continue
        if not _solve_sub(G, h, mask, th):
            continue
        ok = True
        for i in range(3):
            if th[i] < 0.0:
                ok = False
        if not ok:
            continue
        val = _centred_value(G, g, th0, th)
        if val < best_val:
            best_val = val
            for i in range(3):
                best[i] = th[i]
    return best_val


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
    logdet = _assemble(u, s2, e_chan, e_bin, e_var, e_count, e_fixed, theta0, env, cheb, u_lo, width, has_S, spec,
                       G, g, yy, lsc)
    chi2 = 0.0
    for c in range(3):
        chi2 += yy[c] + _nnls3(G[c], g[c], theta0[c], free_mask, thetas[c])
        if thetas[c, 2] != 0.0:
            thetas[c, 2] *= math.exp(-lsc[c])  # back from the scaled S column
    return chi2, logdet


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
        logdet = _assemble(u, s2, e_chan, e_bin, e_var, e_count, e_fixed, theta0, env, cheb, u_lo, width, has_S,
                           spec, G, g, yy, lsc)
        for j in range(nt):
            for c in range(3):
                v = x[w, 3 * j + c]
                theta[c, cols[j]] = v * math.exp(lsc[c]) if cols[j] == 2 else v  # K_S onto the scaled column
        chi2 = 0.0
        for c in range(3):
            chi2 += yy[c] + _centred_value(G[c], g[c], theta0[c], theta[c])
        out[w] = -0.5 * (chi2 + logdet)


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


@dataclass(frozen=True)
class FitResult:
    """The fit of one material (see fit.json in README.md for every key)."""
    material: str
    model: str
    reason: str
    left_out: dict
    models: dict
    optimum: dict
    posterior: dict
    correlations: dict
    chi2: dict
    diagnostics: dict
    n_pixels: int
    timings: dict
    ambient_kind: str
    extra: dict = field(default_factory=dict)
    profile: object = field(default=None, repr=False, compare=False)  # the chosen model's ProfileLikelihood (not JSON)
    point: tuple | None = field(default=None, repr=False, compare=False)  # (thetas, u, v) of the optimum, exact

    def to_dict(self) -> dict:
        return {"material": self.material, "model": self.model, "model_reason": self.reason,
                "left_out": self.left_out, "models": self.models, "optimum": self.optimum,
                "posterior": self.posterior, "correlations": self.correlations, "chi2": self.chi2,
                "diagnostics": self.diagnostics, "pixels": self.n_pixels, "timings": self.timings,
                "ambient_basis": self.ambient_kind, **self.extra}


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
    # an nlopt failure anywhere is a flag; a polish stopped at its cap only when the optimum is its point (another
    # polish that converged to a better point makes it harmless), and the global stage only if it failed
    failures += [f"{s['stage']}: {s['result']}" for i, s in enumerate(stages)
                 if not s["ok"] and (i == best_stage or s["result"] not in ("MAXEVAL_REACHED",))]
    x = best[1]
    u, v = (x[0], x[1]) if dims == 2 else (u_fixed, x[0])
    return ProfileOptimum(u=u, v=v, neg_loglike=best[0], stages=tuple(stages), failures=tuple(failures))


def _profile_flatness(problem: ProfileLikelihood, v: float) -> float:
    """Range of -log L over n (on a grid, sigma_model fixed): ~0 means n (and K_S) are not constrained."""
    us = np.linspace(math.log10(N_MIN), math.log10(N_MAX), 57)
    vals = [problem.neg_loglike(u, v) for u in us]
    return float(max(vals) - min(vals))


def _column_strength(stats: SufficientStats, term: int, s2: float) -> float:
    """max over n of sqrt(sum_p w_p b_p^2) for basis column `term`: the change in chi^2^(1/2) per unit K."""
    us = np.linspace(math.log10(N_MIN), math.log10(N_MAX), 29) if term == 2 else np.array([0.0])
    spec = np.empty((stats.var_b.shape[0], 3, N_KINDS))
    G, g, yy, lsc = np.empty((3, 3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
    best = -np.inf  # log of the largest sqrt(sum w b^2)
    for u in us:
        _assemble(float(u), s2, *stats.kernel_args(), stats.has_S, spec, G, g, yy, lsc)
        with np.errstate(divide="ignore"):
            logs = 0.5 * np.log(G[:, term, term]) + (lsc if term == 2 else 0.0)
        best = max(best, float(np.max(logs)))
    return math.exp(min(best, 700.0))


def _sigma_bounds(data: MaterialData) -> tuple[float, float]:
    """The prior range of sigma_model: from SIGMA_MODEL_FLOOR x the median noise (and 1e-6 of the rms signal) to 10 x
    the rms signal."""
    scale = float(np.sqrt(np.mean(data.y ** 2))) or 1.0
    noise = float(np.sqrt(np.median(data.var)))
    return max(1e-6 * scale, SIGMA_MODEL_FLOOR * noise, 1e-300), 10 * scale


def _available_terms(data: MaterialData, stats: SufficientStats, s_bounds) -> tuple[list[str], dict[str, str]]:
    """The terms the data can support, and why each other one is left out."""
    left_out: dict[str, str] = {}
    available = ["D"]
    s2_probe = s_bounds[0] ** 2
    if data.ambient_kind == "none":
        left_out["k_a"] = "no ambient light in the scene and a direct reference: K_A I_AL is 0 on every pixel"
    else:
        available.append("A")
    if not stats.has_S or _column_strength(stats, 2, s2_probe) < 1.0:
        left_out["k_s, n"] = ("no highlight visible: K_S = 1 would change chi^2 by less than 1 for every n"
                              if stats.has_S else "no light reaches the material's pixels")
    else:
        available.append("S")
    if _column_strength(stats, 1, s2_probe) < 1.0:
        if "A" not in available or _column_strength(stats, 0, s2_probe) < 1.0:
            raise PhongvalError(f"material {data.material!r}: no light reaches its pixels (the diffuse basis is 0"
                                f"{'' if 'A' in available else ' and the scene has no ambient light'}); nothing to fit")
        # lit by the ambient term alone (a constant sky, say): the seed's K_A I_AL is the model, model A
        available.remove("D")
        left_out["k_d"] = "no light source other than the ambient reaches the material's pixels (the diffuse basis is 0)"
    return available, left_out


def _fit_models(data: MaterialData, stats: SufficientStats, available: list[str], s_bounds, config: FitConfig
                ) -> dict:
    """The optimum of every nested model the available terms allow, with its BIC, AIC and nlopt stages."""
    models = {}
    N = 3 * data.n_pixels
    for name in MODELS:
        terms = tuple(name.split("+"))
        if any(t not in available for t in terms) or (name == "A" and "D" in available):
            continue
        prob = ProfileLikelihood(stats, terms, s_bounds)
        opt = profile_optimum(prob, config)
        thetas, chi2, _ = prob.linear(opt.u, opt.v)
        models[name] = {"terms": terms, "u": opt.u, "v": opt.v, "neg_loglike": opt.neg_loglike, "k": prob.k(),
                        "bic": 2 * opt.neg_loglike + prob.k() * math.log(N),
                        "aic": 2 * opt.neg_loglike + 2 * prob.k(), "evals": prob.evals, "thetas": thetas,
                        "chi2": chi2, "chi2_statistics": chi2, "problem": prob, "nlopt": list(opt.stages),
                        "failures": list(opt.failures)}
    return models


def outside_prior(model: dict) -> str | None:
    """Why a model's optimum lies outside the prior box (every K in [0, K_MAX], n in [N_MIN, N_MAX]), or None.
    The profile solves the K's in closed form without an upper bound, so a lobe that misses the material's pixels
    can return K_S ~ 1e21 times an S(n) of ~1e-25: a model the prior gives zero probability (issue 12)."""
    for t in model["terms"]:
        k = model["thetas"][:, TERMS.index(t)]
        if not (np.all(k >= 0) and np.all(k <= K_MAX)):
            worst = float(k[np.argmax(np.abs(k))])
            return f"{PARAM_NAMES[t].upper()} = {worst:.3g} outside the prior's [0, {K_MAX:g}]"
    if "S" in model["terms"] and not N_MIN <= 10.0 ** model["u"] <= N_MAX:
        return f"n = {10.0 ** model['u']:.3g} outside the prior's [{N_MIN:g}, {N_MAX:g}]"
    return None


def _choose_model(models: dict, available: list[str], left_out: dict[str, str]) -> tuple[str, str, dict]:
    """(chosen model, the reason, left_out with the terms BIC, the prior box or a flat profile in n did not keep).
    Only models whose optimum lies inside the prior box are candidates (when none does, all are, and the reason
    says so)."""
    left_out = dict(left_out)
    outside = {m: why for m in models if (why := outside_prior(models[m]))}
    candidates = [m for m in models if m not in outside] or list(models)
    choice = min(candidates, key=lambda m: models[m]["bic"])
    reason = "lowest BIC among " + ", ".join(f"{m} ({models[m]['bic']:.1f})" for m in candidates)
    if outside:
        reason += "; not candidates, optimum outside the prior box: " + "; ".join(
            f"{m} ({why})" for m, why in outside.items())
        if len(outside) == len(models):
            reason += " (no model's optimum lies inside it)"
    if "S" in models[choice]["terms"]:
        flat = _profile_flatness(models[choice]["problem"], models[choice]["v"])
        alt = [m for m in candidates if "S" not in models[m]["terms"]]
        if flat < 0.5 and alt:
            # the profile in n is flat: the highlight does not constrain n; fall back to the best model without S
            choice = min(alt, key=lambda m: models[m]["bic"])
            left_out["k_s, n"] = f"the profile likelihood is flat in n (range {flat:.2f} in log L)"
            reason += f"; {choice} kept since n is not constrained"
    for t, key in (("A", "k_a"), ("S", "k_s, n")):
        if t in available and t not in models[choice]["terms"] and key not in left_out:
            bigger = "+".join(x for x in TERMS if x in models[choice]["terms"] or x == t)
            if bigger in outside:
                left_out[key] = f"the optimum of {bigger} lies outside the prior box: {outside[bigger]}"
            elif bigger in models:
                left_out[key] = (f"not supported by the data: BIC {models[choice]['bic']:.1f} for {choice} against "
                                 f"{models[bigger]['bic']:.1f} for {bigger}")
    return choice, reason, left_out


def _model_image(data: MaterialData, thetas: np.ndarray, n: float | None):
    """(S(n) or None, specular part, whole model), each (P, 3) float64, of the linear parameters thetas (3, 3) and
    n (None: no S)."""
    S = data.specular(n) if n is not None else None
    spec = thetas[:, 2] * S if n is not None else np.zeros_like(data.y)
    return S, spec, thetas[:, 0] * data.A + thetas[:, 1] * data.D + spec


def _optimum_summary(data: MaterialData, best: dict, v_hi: float) -> tuple[dict, dict, list[str], dict]:
    """(optimum, chi-square figures, parameters at a prior bound, pixel sums for the invariants) of the chosen
    model. The reported chi-square figures are summed over the pixels once, from the residuals."""
    u, v, thetas = best["u"], best["v"], best["thetas"]
    has_S = "S" in best["terms"]
    S, spec, model = _model_image(data, thetas, 10.0 ** u if has_S else None)
    resid = data.y - model
    varq = quantize_variance(data.var)
    var = varq + 10.0 ** (2 * v)
    chi2_noise = float(np.sum(resid ** 2 / varq))
    chi2 = float(np.sum(resid ** 2 / var))
    N = 3 * data.n_pixels
    dof = max(N - best["k"], 1)
    optimum = {PARAM_NAMES[t]: (thetas[:, TERMS.index(t)] if t in best["terms"] else np.zeros(3)).tolist()
               for t in TERMS}
    optimum["n"] = 10.0 ** u if has_S else None
    optimum["sigma_model"] = 10.0 ** v
    figures = {"chi2": chi2, "dof": dof, "reduced_chi2": chi2 / dof, "chi2_noise_only": chi2_noise,
               "reduced_chi2_noise_only": chi2_noise / dof, "aic": best["aic"], "bic": best["bic"],
               "neg_loglike": best["neg_loglike"],
               # the reference's Monte Carlo noise and signal levels (RMS over pixels and channels of its sigma_p,
               # without the footprint terms, which do not fall with spp, and of y): with sigma_model, where
               # Mitsuba's error per pixel, falling as 1/sqrt(spp), meets Phong's misfit
               "noise_rms": float(np.sqrt(np.mean(data.var - (0.0 if data.footprint is None else data.footprint)))),
               "signal_rms": float(np.sqrt(np.mean(data.y ** 2))),
               "noise_share": noise_shares(data, thetas, u if has_S else None, 10.0 ** (2 * v), S)}
    at_bound = []
    if has_S and min(abs(u - math.log10(N_MIN)), abs(u - math.log10(N_MAX))) < 1e-3:
        at_bound.append("n")
    if abs(v - v_hi) < 1e-3:
        at_bound.append("sigma_model")
    diffuse = float(np.sum(np.abs(model - spec)))
    pixels = {"chi2": chi2, "S": S, "neg_loglike": 0.5 * (chi2 + float(np.sum(np.log(var)))), "var": var,
              "specular_fraction": float(np.sum(np.abs(spec))) / diffuse if diffuse > 0 else math.inf}
    return optimum, figures, at_bound, pixels


def noise_shares(data: MaterialData, thetas: np.ndarray, u: float | None, s2: float, S: np.ndarray | None
                 ) -> dict[str, float]:
    """The reference noise's share of the fit's information on K_D, K_S (green) and n: with weights w_p = 1 /
    (var_p + sigma_model^2) and J_p the model's derivative in the parameter at pixel p, sum w_p^2 var_p J_p^2 /
    sum w_p J_p^2, the mean over the pixels of var_p / (var_p + sigma_model^2) weighted by how much each pixel tells
    of that parameter (w_p J_p^2). The pixel average (1 / the noise-only reduced chi-square) can be small while the
    pixels that fix K_S and n (a highlight Mitsuba samples noisily) are still noise-limited, and there the fit's
    answer still moves with spp; n's derivative is taken by a relative step of 1e-4 in S(n)."""
    var = quantize_variance(data.var)
    w = 1.0 / (var + s2)
    cols = {"k_d.g": np.where(np.arange(3) == 1, data.D, 0.0)}
    if u is not None and S is not None:
        n = 10.0 ** u
        cols["k_s.g"] = np.where(np.arange(3) == 1, S, 0.0)
        cols["n"] = thetas[:, 2] * (data.specular(n * (1 + 1e-4)) - S) / (1e-4 * n)
    out = {}
    for k, J in cols.items():
        info = float(np.sum(w * J ** 2))
        out[k] = float(np.sum(w ** 2 * var * J ** 2)) / info if info > 0 else 1.0
    return out


def _start_neg_loglike(data: MaterialData, terms: tuple[str, ...], var: np.ndarray) -> float | None:
    """-log L of the BSDF-derived starting values restricted to the model's terms, with the optimum's variances
    var (P, 3); None when the material carries no starting values or they lie outside the prior box."""
    if data.start is None:
        return None
    th = np.where([t in terms for t in TERMS], data.start, 0.0)
    n = data.n_start if "S" in terms else None
    if np.any(th < 0) or np.any(th > K_MAX) or (n is not None and not N_MIN <= n <= N_MAX):
        return None
    _, _, model = _model_image(data, th, n)
    return 0.5 * float(np.sum((data.y - model) ** 2 / var + np.log(var)))


def _gram_check(data: MaterialData, best: dict, S: np.ndarray | None) -> tuple[float, float, float]:
    """At the optimum: (the worst relative error of an n-dependent Gram entry of the statistics against its pixel
    sum, relative to the sum of its terms' magnitudes; the first-order change of chi-square those errors make at
    the optimum's K; sum w r^2, the size of the sums the chi-square is formed from). S (P, 3): S(n) at the
    optimum, None for a model without S."""
    st = best["problem"].stats
    u, s2 = best["u"] if S is not None else 0.0, 10.0 ** (2 * best["v"])
    spec = np.empty((st.var_b.shape[0], 3, N_KINDS))
    G, g, yy, lsc = np.empty((3, 3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
    _assemble(float(u), s2, *st.kernel_args(), S is not None, spec, G, g, yy, lsc)
    if S is None:
        return 0.0, 0.0, float(yy.sum())
    w = 1.0 / (quantize_variance(data.var) + s2)
    A = np.broadcast_to(data.A, data.y.shape)
    r0 = data.y - st.theta0[:, 0] * A - st.theta0[:, 1] * data.D
    Ss = S * np.exp(-lsc)  # the statistics' scaled S column
    worst, dchi2 = 0.0, 0.0
    d = best["thetas"] - st.theta0
    for c in range(3):
        ks = best["thetas"][c, 2] * math.exp(lsc[c])  # K_S on the scaled column
        errs = []
        for col, got in ((A[:, c], G[c, 0, 2]), (data.D[:, c], G[c, 1, 2]), (Ss[:, c], G[c, 2, 2]),
                         (r0[:, c], g[c, 2])):
            terms = w[:, c] * Ss[:, c] * col
            mag = float(np.sum(np.abs(terms)))
            errs.append(got - float(np.sum(terms)))
            if mag > 0:
                worst = max(worst, abs(errs[-1]) / mag)
        dchi2 += abs(2 * ks * (d[c, 0] * errs[0] + d[c, 1] * errs[1]) + ks * ks * errs[2] - 2 * ks * errs[3])
    return worst, dchi2, float(yy.sum())


def _invariants(data: MaterialData, models: dict, choice: str, pixels: dict) -> tuple[dict, dict]:
    """The fit's invariants (issue 12 item 2) and a flag {name: message} for each one broken (fit_material logs each
    as a warning): every n-dependent Gram entry equals its pixel sum (GRAM_TOL); the statistics' chi-square
    equals the pixel sum to CHI2_INVARIANT_TOL relative, beyond what the entries' own rounding makes of it (a
    chi-square far below the signal is a difference of large sums: 'chi2_precision' says how far it can be
    trusted, and a precision coarser than CHI2_PRECISION_FLAG is flagged); -log L at the optimum is no worse than
    at the starting values; every nlopt stage of every model ended well."""
    best = models[choice]
    flags: dict[str, str] = {}
    stat, pix = best["chi2_statistics"], pixels["chi2"]
    gram_err, dchi2, scale = _gram_check(data, best, pixels["S"])
    if not gram_err <= GRAM_TOL:
        flags["gram_vs_pixels"] = (f"an n-dependent Gram entry of the statistics differs from its pixel sum by "
                                   f"{gram_err:.3g} of its terms' size (tolerance {GRAM_TOL:g})")
    precision = 2 * dchi2 + 1e-14 * scale
    rel = abs(stat - pix) / max(abs(pix), 1e-300)
    if not abs(stat - pix) <= CHI2_INVARIANT_TOL * max(abs(pix), 1.0) + precision:
        flags["chi2_statistics_vs_pixels"] = (f"chi-square from the sufficient statistics {stat:.17g} differs from "
                                              f"the pixel sum {pix:.17g} by {rel:.3g} relative (tolerance "
                                              f"{CHI2_INVARIANT_TOL:g} + rounding {precision:.3g})")
    if precision > CHI2_PRECISION_FLAG:
        flags["statistics_precision"] = (f"the chi-square from the statistics is rounding-limited to +-{precision:.3g}"
                                         f" (a fit far below its signal: sum w r^2 = {scale:.3g}); -log L differences "
                                         f"below that, and the posterior's shape at that scale, are not resolved")
    start = _start_neg_loglike(data, best["terms"], pixels["var"])
    worse = start is not None and pixels["neg_loglike"] > start + NLL_START_TOL * abs(start)
    if worse:
        flags["worse_than_start"] = (f"-log L at the optimum {pixels['neg_loglike']:.10g} is worse than at the "
                                     f"BSDF-derived starting values {start:.10g}")
    failed = {m: models[m]["failures"] for m in models if models[m]["failures"]}
    if failed:
        flags["optimizer"] = "; ".join(f"{m}: {', '.join(f)}" for m, f in failed.items())
    invariants = {"chi2_statistics": stat, "chi2_pixels": pix, "chi2_relative_difference": rel,
                  "chi2_precision": precision, "gram_relative_error": gram_err,
                  "neg_loglike_optimum": pixels["neg_loglike"], "neg_loglike_start": start,
                  "nlopt": {m: models[m]["nlopt"] for m in models}}
    return invariants, flags


def model_weighted(data: MaterialData, config: FitConfig) -> tuple[MaterialData, dict]:
    """(data, record): data with var replaced by noise.model_variance of the optimum fitted with the measured
    variances, when those follow the pixels' own realisation (noise.own_realisation_correlation above
    OWN_REALISATION_CORR: weights 1 / var_p then bias K low; noise.py, tests/test_weights.py), else data itself."""
    stats = sufficient_stats(data)
    s_bounds = _sigma_bounds(data)
    available, left_out = _available_terms(data, stats, s_bounds)
    models = _fit_models(data, stats, available, s_bounds, config)
    best = models[_choose_model(models, available, left_out)[0]]
    _, _, model = _model_image(data, best["thetas"], 10.0 ** best["u"] if "S" in best["terms"] else None)
    # the regression sees the measured noise; the footprint of shadow edges inside a pixel is added back per pixel
    foot = data.footprint if data.footprint is not None else np.zeros_like(data.var)
    pred = model_variance(model, data.var - foot)
    r = own_realisation_correlation(data.y, model, data.var - foot, pred)
    use = r > OWN_REALISATION_CORR
    return (replace(data, var=pred + foot) if use else data), {"variance": "model" if use else "measured",
                                                        "own_realisation_correlation": r}


def fit_material(data: MaterialData, config: FitConfig = FitConfig(), progress=None) -> FitResult:
    """Optimum, model choice and posterior of the Phong parameters of one material (config.weights "model": with
    the variances `model_weighted` predicts)."""
    t0 = time.perf_counter()
    weights = {"variance": "measured"}
    if config.weights == "model":
        data, weights = model_weighted(data, config)
    stats = sufficient_stats(data)
    t_stats = time.perf_counter() - t0
    s_bounds = _sigma_bounds(data)
    available, left_out = _available_terms(data, stats, s_bounds)
    t1 = time.perf_counter()
    models = _fit_models(data, stats, available, s_bounds, config)
    choice, reason, left_out = _choose_model(models, available, left_out)
    best = models[choice]
    t_opt = time.perf_counter() - t1
    optimum, figures, at_bound, pixels = _optimum_summary(data, best, best["problem"].v_hi)
    best["chi2"] = figures["chi2"]
    t2 = time.perf_counter()
    invariants, flags = _invariants(data, models, choice, pixels)
    t_inv = time.perf_counter() - t2
    posterior, correlations, diagnostics = {}, {}, {"posterior": "not run"}
    t3 = time.perf_counter()
    if config.posterior:
        posterior, correlations, diagnostics = _sample_posterior(best["problem"], best["thetas"], best["u"],
                                                                 best["v"], config, progress)
        flags.update(diagnostics.pop("flags"))
    t_post = time.perf_counter() - t3
    diagnostics.update(_fit_notes(data, best, at_bound, pixels))
    diagnostics["invariants"] = invariants
    diagnostics["weights"] = weights
    diagnostics["flags"] = flags
    for name, msg in flags.items():  # loudly: every broken invariant is a warning as well as a flag
        log.warning("material %r: %s: %s", data.material, name, msg)
    return FitResult(
        material=data.material, model=choice, reason=reason, left_out=left_out,
        models={m: {k: models[m][k] for k in ("k", "bic", "aic", "neg_loglike", "chi2", "evals")} for m in models},
        optimum=optimum, posterior=posterior, correlations=correlations, chi2=figures, diagnostics=diagnostics,
        n_pixels=data.n_pixels, ambient_kind=data.ambient_kind, profile=best["problem"],
        point=(best["thetas"], best["u"], best["v"]),
        timings={"statistics_s": t_stats, "optimum_s": t_opt, "invariants_s": t_inv, "posterior_s": t_post,
                 "evaluations": sum(models[m]["evals"] for m in models)})


def with_posterior(result: FitResult, config: FitConfig, progress=None) -> FitResult:
    """`result` (a fit made with config.posterior False) with the posterior its own fit_material would have added:
    emcee from the same optimum on the same profile likelihood, so that a fit already made (--spp auto's last
    doubling) needs no second statistics and optimum. The flags of both are kept."""
    if result.profile is None or result.point is None:
        raise PhongvalError(f"material {result.material!r}: the fit holds no profile likelihood (made elsewhere)")
    if not config.posterior:
        return result
    t = time.perf_counter()
    thetas, u, v = result.point
    posterior, correlations, diagnostics = _sample_posterior(result.profile, thetas, u, v, config, progress)
    flags = {**result.diagnostics.get("flags", {}), **diagnostics.pop("flags")}
    for name, msg in flags.items():
        if name not in result.diagnostics.get("flags", {}):
            log.warning("material %r: %s: %s", result.material, name, msg)
    rest = {k: val for k, val in result.diagnostics.items() if k not in ("posterior", "flags")}
    timings = {**result.timings, "posterior_s": time.perf_counter() - t}
    return replace(result, posterior=posterior, correlations=correlations,
                   diagnostics={**diagnostics, **rest, "flags": flags}, timings=timings)


def _fit_notes(data: MaterialData, best: dict, at_bound: list[str], pixels: dict) -> dict:
    """The diagnoses that qualify the numbers: parameters at a prior bound, an unresolved lobe, a specular term
    that only absorbs a bias."""
    notes: dict = {"at_bound": at_bound}
    unresolved = unresolved_lobe(data)
    if unresolved:
        notes["not_identifiable"] = unresolved
    if at_bound:
        notes["at_bound_reason"] = (f"{', '.join(at_bound)} at the edge of its prior range: the data push it "
                                    f"there, so its value and interval are not a measurement")
    if "S" in best["terms"]:
        frac = pixels["specular_fraction"]
        notes["specular_fraction"] = _finite(frac)
        if frac < TINY_SPECULAR:
            notes["specular_absorbs_bias"] = (
                f"the specular term is {frac:.2g} of the diffuse signal (below {TINY_SPECULAR:g}): BIC kept it to "
                f"absorb a small systematic (such as Mitsuba's float32 bias), not a highlight")
    return notes


def unresolved_lobe(data: MaterialData) -> str:
    """'' when the caster's samples resolve the highlight the material's BSDF implies, else why not.

    Within a pixel, h = 1 - V.R ranges over [h_lo, h_hi] across its samples; with s samples a stratum spans about
    (h_hi - h_lo) / sqrt(s), and (V.R)^n = exp(-n h) changes by a factor exp(n dh) across it. Where the lobe of the
    BSDF's n (n_bsdf) is present (h_lo < 1 / n) and that factor exceeds e, the samples alias the highlight: the
    fitted K_S and n then describe the sampling, not the material."""
    n = data.n_bsdf
    if n is None or len(data.spix) == 0:
        return ""
    worst = 0.0
    for li in range(data.h.shape[1]):
        col = data.h[:, li]  # inf where the light does not contribute
        ok = np.isfinite(col)
        if not ok.any():
            continue
        pix, v = data.spix[ok], col[ok]
        lo = np.full(data.n_pixels, np.inf)
        hi = np.full(data.n_pixels, -np.inf)
        np.minimum.at(lo, pix, v)
        np.maximum.at(hi, pix, v)
        seen = np.isfinite(lo)
        dh = np.where(seen, (hi - lo) / np.sqrt(data.samples), 0.0)
        # the lobe may lie in the pixel if h dips below 1/n there: the samples' lowest h less one stratum's spread
        lit = seen & (lo - dh < 1.0 / n)
        if lit.any():
            worst = max(worst, float(np.max(n * dh[lit])))
    if worst <= 1.0:
        return ""
    k = float(np.sqrt(np.median(data.samples)))
    return (f"the highlight of this material's BSDF (n ~ {n:.3g}) is narrower than the caster's samples "
            f"(n dh = {worst:.3g} per stratum at ~{k:.0f}x{k:.0f} samples per pixel, must be <= 1): K_S and n are not "
            f"identifiable at this sampling; use --supersample auto or a larger k")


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


def _finite(x) -> float | None:
    """x as a float, None when it is NaN or infinite (fit.json holds no NaN)."""
    return float(x) if np.isfinite(x) else None


def _parameter_names(prob: ProfileLikelihood) -> list[str]:
    names = [f"{PARAM_NAMES[t]}.{c}" for t in prob.terms for c in "rgb"]
    return names + (["log10_n"] if prob.has_S else []) + ["log10_sigma_model"]


def _walker_start(lp: LogPosterior, x0: np.ndarray, prob: ProfileLikelihood, nw: int,
                  rng: np.random.Generator) -> np.ndarray:
    """(nw, ndim) starting walkers: the Laplace ball around the optimum x0, unless some direction is nearly flat (a
    huge variance): then a diagonal ball with each spread capped at half the parameter's size, so no walker starts
    far out where proposals could overflow; reflected into the prior box."""
    ndim = len(x0)
    cov = _laplace_covariance(lp, x0, prob)
    cap = 0.5 * (np.abs(x0) + 1e-6)
    sd = np.sqrt(np.diag(cov)) if cov is not None else np.full(ndim, np.inf)
    if cov is not None and np.all(np.isfinite(sd)) and np.all(sd <= cap):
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


def _run_chain(sampler, start: np.ndarray, config: FitConfig, progress) -> tuple[int, bool, np.ndarray]:
    """Run emcee in chunks of CHUNK steps until the chain is converged -- 50 autocorrelation times long (emcee's
    criterion) and every R-hat below RHAT_MAX (ArviZ), checked from min(min_steps, max_steps) on -- or exactly
    max_steps is reached: (steps, converged, tau (ndim,))."""
    import emcee  # emcee stays inside the fitting functions (README: heavy dependencies where used)

    first_check = min(config.min_steps, config.max_steps)
    state, steps = start, 0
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
        try:
            tau = sampler.get_autocorr_time(tol=50)
        except emcee.autocorr.AutocorrError:
            tau = sampler.get_autocorr_time(tol=0)
            continue
        if _max_rhat(sampler, tau, steps) < RHAT_MAX:
            converged = True
            break
    if progress:
        progress(config.max_steps, config.max_steps)
    return steps, converged, tau


def _arviz_diagnostics(chain: np.ndarray, names: list[str], thin: int, ess: bool = True) -> dict:
    """Rank-normalised split R-hat (max of bulk and folded) and bulk and tail ESS from ArviZ, per parameter, of the
    chain (draws, walkers, ndim) thinned by `thin` (a fraction of tau: ArviZ's cost is per draw; the ESS of a
    chain thinned below tau is that of the whole chain). The walkers are ArviZ's chains."""
    import arviz as az  # ArviZ pulls in xarray and pandas (seconds to import): only the posterior needs it

    x = np.ascontiguousarray(np.transpose(chain[::thin], (1, 0, 2)))  # (chain, draw, ndim)
    out = {}
    with np.errstate(invalid="ignore", divide="ignore"):
        for i, name in enumerate(names):
            xi = x[:, :, i]
            out[name] = {"rhat": float(az.rhat(xi, method="rank"))}
            if ess:
                out[name].update(ess_bulk=float(az.ess(xi, method="bulk")), ess_tail=float(az.ess(xi, method="tail")))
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
                   "tau": {n_: _finite(t) for n_, t in zip(names, tau)}, "tau_max": _finite(tmax),
                   "acceptance_fraction": float(np.mean(sampler.acceptance_fraction)),
                   "ess": _finite(min(ess)) if ess else None, "ess_tail": _finite(min(tails)) if tails else None,
                   "rhat_max": _finite(rhat), "rhat_below_1.01": bool(rhat < RHAT_MAX),
                   "per_parameter": {n_: {k: _finite(v) for k, v in p.items()} for n_, p in per.items()},
                   "estimators": "tau: emcee get_autocorr_time; R-hat (rank, split, bulk and folded) and ESS (bulk, "
                                 "tail; minimum over the parameters): ArviZ " + _arviz_version(),
                   "criterion": f"chain longer than 50 autocorrelation times (emcee get_autocorr_time(tol=50)) and "
                                f"every R-hat below {RHAT_MAX} (ArviZ)",
                   "reason": "" if converged else (f"cap of {config.max_steps} steps reached before 50 tau "
                                                   f"({50 * tmax:.0f} steps) with R-hat below {RHAT_MAX} (max "
                                                   f"{rhat:.4f})")}
    return chain, diagnostics, flags


def _arviz_version() -> str:
    import arviz as az  # see _arviz_diagnostics

    return az.__version__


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


THINNED_KEEP = 2000  # posterior samples kept in fit.json for the corner plot


def _correlations(flat: np.ndarray, names: list[str], tmax: float | None) -> tuple[dict, dict]:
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
    matrix = [[_finite(c) for c in row] for row in corr]
    step = max(1, int(tmax // 2)) if tmax else 1
    # kept for the corner plot only: THINNED_KEEP samples at 6 significant digits (far below the chain's own Monte
    # Carlo error) keep fit.json small; the 17-digit 4000-sample list was ~0.9 MB per material
    kept = flat[::step][:THINNED_KEEP]
    return {"names": names, "matrix": matrix,
            "samples_thinned": [[float(f"{v:.6g}") for v in row] for row in kept]}, flags


def _sample_posterior(prob: ProfileLikelihood, thetas: np.ndarray, u: float, v: float, config: FitConfig, progress):
    """(posterior summary, correlations, diagnostics with their 'flags') from emcee started around the optimum."""
    import emcee  # see _run_chain

    lp = LogPosterior(prob)
    names = _parameter_names(prob)
    x0 = np.concatenate([thetas[:, t] for t in prob.free] + ([np.array([u])] if prob.has_S else [])
                        + [np.array([v])])
    ndim = len(x0)
    nw = max(config.walkers, 2 * ndim + 2)
    start = _walker_start(lp, x0, prob, nw, np.random.default_rng(config.seed))
    # differential-evolution moves: on an 8-parameter rough-plastic posterior they cut the autocorrelation time from
    # 161 to 50 steps against emcee's default stretch move; adding the snooker variant at 20% gave no smaller tau
    # and 1.27x the median time on 3 materials x 2 seeds (benchmarks/bench_moves.py), so DE alone is the default
    moves = {"de": [(emcee.moves.DEMove(), 1.0)],
             "de+snooker": [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]}[config.moves]
    sampler = emcee.EnsembleSampler(nw, ndim, lp, vectorize=True, moves=moves)
    sampler.random_state = np.random.RandomState(config.seed).get_state()  # emcee's own generator, seeded
    steps, converged, tau = _run_chain(sampler, start, config, progress)
    chain, diagnostics, flags = _chain_diagnostics(sampler, steps, converged, tau, names, config, nw)
    flat = chain.reshape(-1, ndim)
    correlations, cflags = _correlations(flat, names, diagnostics["tau_max"])
    flags.update(cflags)
    diagnostics["flags"] = flags
    return _posterior_summary(flat, names), correlations, diagnostics


def laplace_widths(result: FitResult) -> dict:
    """The Laplace approximation at the optimum of a fit's chosen model, on the posterior's parameters (K per free
    term and channel, log10 n, log10 sigma_model): {"names", "optimum", "sd", "cov"}, each parameter's standard
    deviation sqrt(diag of the inverse Hessian of -log p); sd and cov None (with "reason") when that Hessian is not
    positive definite (a parameter at a bound of its prior)."""
    prob = result.profile
    if prob is None:
        raise PhongvalError(f"material {result.material!r}: the fit holds no profile likelihood (made elsewhere)")
    o = result.optimum
    x0 = np.concatenate([np.asarray(o[PARAM_NAMES[t]], float) for t in prob.terms]
                        + ([np.array([math.log10(o["n"])])] if prob.has_S else [])
                        + [np.array([math.log10(o["sigma_model"])])])
    cov = _laplace_covariance(LogPosterior(prob), x0, prob)
    out = {"names": _parameter_names(prob), "optimum": x0.tolist()}
    if cov is None:
        return {**out, "sd": None, "cov": None, "reason": "the Hessian of -log p at the optimum is not positive "
                                                           "definite (a parameter at a bound of its prior?)"}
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
