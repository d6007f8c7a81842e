"""The material's intrinsic best Phong: each model of the family fitted in BSDF space over the whole hemisphere.

Ngan et al. 2005's cosine-weighted BRDF residual is, in phongval's lobe units, the difference of the two lobes, and
their sin theta_i sin theta_o measure is the solid-angle one, so their weighted L2 error is
E^2 = int int |lobe_model - lobe_data|^2 dw_V dw_L (summed over R, G, B), computed by quadrature. Every K is
linear for a fixed n, so the fit is a variable projection, as the scene fits are (phongval.fitting.optimum):
`LobeProfile` gives the loss profiled over the K's, whose non-negative least squares is the package's one NNLS
(phongval.fitting.nnls); nlopt searches log10 n."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..fitting.nnls import nnls3
from .lobes import MODELS, LobeGeometry, PhongLobe, check_model, lobe_columns, spec_log
from .quadrature import BsdfTable, Quadrature, tabulate

LOG10_N_RANGE = (-1.0, 6.0)  # the shininess searched, as phongval's scene fits do (Ngan's fits reach 1.2e5)


LOG10_N_SCAN_STEP = 0.25  # the coarse scan of log10 n before nlopt polishes the best point


SPECULAR_FLOOR = 1e-6  # a specular part below this fraction of the data is float32 rounding of Mitsuba's values


# ------------------------------------------------------------------------------------------- the intrinsic fit
@dataclass(frozen=True)
class IntrinsicFit:
    """The best member of one model in BSDF space over the whole hemisphere (Ngan et al. 2005's weighted L2).

    lobe : the fitted PhongLobe (k_a = 0); loss : E^2 summed over channels (sr^-2 times the squared lobe units);
    relative_rms : sqrt(E^2 / int int |data|^2), the residual as a fraction of the material's own lobe;
    grazing_relative_rms : the same over the pairs with theta_V or theta_L > GRAZING_DEG, against the data there;
    nongrazing_relative_rms : the same over the other pairs (both directions within GRAZING_DEG of the normal);
    specular_fraction : the fitted specular lobe's RMS over the data's (below SPECULAR_FLOOR: no lobe, n undefined);
    profile_log10_n, profile_loss : (S,) float64, the scan of the profiled loss over log10 n; evaluations : how
    many values of n were tried."""
    model: str
    lobe: PhongLobe
    loss: float
    relative_rms: float
    grazing_relative_rms: float
    nongrazing_relative_rms: float
    specular_fraction: float
    profile_log10_n: np.ndarray
    profile_loss: np.ndarray
    evaluations: int

    @property
    def shininess(self) -> float:
        return self.lobe.shininess

    @property
    def has_specular(self) -> bool:
        """False when the fitted specular lobe is below SPECULAR_FLOOR of the data: n is then not determined."""
        return self.specular_fraction > SPECULAR_FLOOR

    def to_dict(self) -> dict:
        """Plain values for JSON: the fitted parameters (n, RGB lists) and the residuals."""
        lobe = self.lobe
        out = {"model": self.model, "k_d": lobe.k_d.tolist(), "k_s": lobe.k_s.tolist(),
               "n": lobe.shininess if self.has_specular else None,
               "loss": self.loss, "relative_rms": self.relative_rms,
               "grazing_relative_rms": self.grazing_relative_rms,
               "nongrazing_relative_rms": self.nongrazing_relative_rms, "evaluations": self.evaluations}
        if self.model == "phong_schlick":
            out.update(k_f=lobe.k_f.tolist(), f0=lobe.f0.tolist())
        return out


def _nnls_small(G: np.ndarray, g: np.ndarray) -> np.ndarray:
    """argmin_{c >= 0} c'Gc - 2 c'g for a k x k Gram G (k <= 3) and g of shape (k,): the package's one NNLS
    (phongval.fitting.nnls.nnls3, every active set tried) on the k free terms."""
    k = len(g)
    G3, g3 = np.zeros((3, 3)), np.zeros(3)
    G3[:k, :k], g3[:k] = G, g
    best = np.zeros(3)
    nnls3(G3, g3, np.zeros(3), (1 << k) - 1, best)
    return best[:k]


class LobeProfile:
    """The loss profiled over the K's for one model on one table: loss(log10 n) and the K's that attain it.

    Only the specular columns change with n, so everything else is summed once; the specular sums run over the
    pairs where the lobe is non-zero."""

    def __init__(self, model: str, table: BsdfTable):
        q = table.quadrature
        self.model, self.table = model, table
        self.geo = LobeGeometry.of(q.v, q.l)
        self.mask, self.logc = spec_log(model, self.geo)
        self.k = 3 if model == "phong_schlick" else 2
        y, w, cl = table.values, q.w, self.geo.cos_l
        self.yy = np.einsum("n,nc,nc->c", w, y, y)
        self.g0 = np.einsum("i,ij->j", w * cl, y)
        self.G00 = float(np.einsum("i,i->", w * cl, cl))
        # the specular pairs sorted by their base cosine, brightest first: at any n the lobe's non-negligible
        # values (above e^-700 of its peak) are a prefix, so the rest (underflow, subnormal and slow) is skipped
        m = np.nonzero(self.mask)[0]
        order = np.argsort(-self.logc, kind="stable")
        m, self.logc_sorted = m[order], self.logc[order]
        self.neg_logc = -self.logc_sorted  # ascending
        self.ws, self.cl = w[m], cl[m]
        self.f5 = self.geo.fresnel5[m]
        self.A = np.ascontiguousarray(np.column_stack([cl[m], y[m]]))  # (M, 4): N.L, then the data's RGB
        # einsum, not @: these products are BLAS gemv calls, and a threaded BLAS on a shared 2-core machine spends
        # ten times the CPU (measured: 1.0 s against 0.09 s of CPU per fit)
        self.evaluations = 0

    def solve(self, u: float) -> tuple[float, np.ndarray]:
        """(loss summed over channels, K's (k, 3)) at n = 10^u."""
        self.evaluations += 1
        n = 10.0 ** u
        j = int(np.searchsorted(self.neg_logc, 700.0 / n, side="right"))
        p = np.exp(n * self.logc_sorted[:j])
        if self.model == "normalized":
            p *= ((n + 2.0) / (2.0 * math.pi)) * self.cl[:j]
        cols = [p] if self.k == 2 else [p, p * self.f5[:j]]
        A = self.A[:j]
        G = np.empty((self.k, self.k))
        g = np.empty((self.k, 3))
        G[0, 0], g[0] = self.G00, self.g0
        for a, ca in enumerate(cols, start=1):
            wc = self.ws[:j] * ca
            t = np.einsum("i,ij->j", wc, A)
            G[0, a] = G[a, 0] = t[0]
            g[a] = t[1:]
            for b in range(a, self.k):
                G[a, b] = G[b, a] = np.einsum("i,i->", wc, cols[b - 1])
        # scale the columns to unit diagonal so the active-set solves are well conditioned at any n
        s = np.sqrt(np.where(np.diag(G) > 0, np.diag(G), 1.0))
        Gs, gs = G / np.outer(s, s), g / s[:, None]
        K = None
        if np.all(np.diag(G) > 0):
            try:
                K = np.linalg.solve(Gs, gs)  # the unconstrained optimum, all channels at once
            except np.linalg.LinAlgError:
                K = None
        if K is None or np.any(K < 0):
            K = np.stack([_nnls_small(Gs, gs[:, c]) for c in range(3)], axis=1)
        K = K / s[:, None]
        loss = float(np.sum(self.yy - 2 * np.einsum("kc,kc->c", K, g) + np.einsum("kc,kl,lc->c", K, G, K)))
        return max(loss, 0.0), K

    def residual(self, u: float, K: np.ndarray) -> tuple[np.ndarray, float]:
        """((N, 3) float64 model minus data, the specular part's RMS over the data's) at n = 10^u with K's."""
        cols = lobe_columns(self.model, 10.0 ** u, self.geo, self.mask, self.logc)
        spec = np.einsum("nk,kc->nc", cols[:, 1:], K[1:])
        w = self.table.quadrature.w
        den = float(np.sum(self.yy))
        frac = math.sqrt(float(np.einsum("n,nc,nc->", w, spec, spec)) / den) if den > 0 else 0.0
        return np.einsum("nk,kc->nc", cols, K) - self.table.values, frac


def _as_table(bsdf, quadrature: Quadrature | None) -> BsdfTable:
    if isinstance(bsdf, BsdfTable):
        return bsdf
    if not callable(bsdf):
        raise InputError(f"intrinsic fit: expected a lobe function or a BsdfTable, got {type(bsdf).__name__}")
    return tabulate(bsdf, quadrature)


def intrinsic_fit(bsdf_eval, model: str = "phong", quadrature: Quadrature | None = None) -> IntrinsicFit:
    """The material's intrinsic best `model` (one of MODELS): min over K >= 0 and n of Ngan's E^2.

    bsdf_eval : a `LobeFunction` (e.g. a PhysicalBsdf) or a `BsdfTable` already tabulated (to fit several models
    from one evaluation of the BSDF). n is searched over 10^LOG10_N_RANGE: a scan every LOG10_N_SCAN_STEP decades,
    then nlopt's LN_BOBYQA polishes the best scan point within its neighbours; the K's are exact NNLS per n."""
    import nlopt  # the optimiser; imported where used, as phongval.fitting does

    check_model(model)
    table = _as_table(bsdf_eval, quadrature)
    prof = LobeProfile(model, table)
    lo, hi = LOG10_N_RANGE
    us = np.arange(lo, hi + 0.5 * LOG10_N_SCAN_STEP, LOG10_N_SCAN_STEP)
    losses = np.array([prof.solve(float(u))[0] for u in us])
    i = int(np.argmin(losses))
    best_u, best_loss = float(us[i]), float(losses[i])
    a, b = float(us[max(i - 1, 0)]), float(us[min(i + 1, len(us) - 1)])
    if b > a:
        opt = nlopt.opt(nlopt.LN_BOBYQA, 1)
        opt.set_lower_bounds([a])
        opt.set_upper_bounds([b])
        opt.set_min_objective(lambda x, grad: prof.solve(float(x[0]))[0])
        opt.set_xtol_abs(1e-6)
        opt.set_maxeval(60)
        try:
            x = opt.optimize([best_u])
            if opt.last_optimum_value() < best_loss:
                best_u, best_loss = float(x[0]), float(opt.last_optimum_value())
        except (nlopt.RoundoffLimited, RuntimeError):
            pass  # keep the scan's best point: it is a valid optimum to the scan's resolution
    _, K = prof.solve(best_u)
    k_f = K[2] if K.shape[0] == 3 else np.zeros(3)
    lobe = PhongLobe(model=model, k_d=K[0], k_s=K[1], k_f=k_f, shininess=10.0 ** best_u)
    resid, spec_fraction = prof.residual(best_u, K)
    r = _residual_of(resid, table)
    return IntrinsicFit(model=model, lobe=lobe, loss=r.loss, relative_rms=r.relative_rms,
                        specular_fraction=spec_fraction,
                        grazing_relative_rms=r.grazing_relative_rms, nongrazing_relative_rms=r.nongrazing_relative_rms,
                        profile_log10_n=us, profile_loss=losses, evaluations=prof.evaluations)


@dataclass(frozen=True)
class LobeResidual:
    """How far a lobe is from a tabulated BSDF under Ngan's metric: loss (E^2, summed over channels) and the
    relative RMS over all pairs, the grazing ones (theta_V or theta_L > GRAZING_DEG) and the others."""
    loss: float
    relative_rms: float
    grazing_relative_rms: float
    nongrazing_relative_rms: float


def _residual_of(resid: np.ndarray, table: BsdfTable) -> LobeResidual:
    q = table.quadrature
    r2 = np.einsum("n,nc,nc->n", q.w, resid, resid)  # direct sums, free of the Gram form's cancellation
    y2 = np.einsum("n,nc,nc->n", q.w, table.values, table.values)
    g = q.grazing

    def rel(sel) -> float:
        den = float(y2[sel].sum())
        return math.sqrt(float(r2[sel].sum()) / den) if den > 0 else 0.0

    return LobeResidual(loss=float(r2.sum()), relative_rms=rel(slice(None)), grazing_relative_rms=rel(g),
                        nongrazing_relative_rms=rel(~g))


def lobe_residual(lobe, table: BsdfTable) -> LobeResidual:
    """The residual of any `LobeFunction` (a scene fit's PhongLobe, say) against a BSDF tabulated by `tabulate`,
    with the metric `intrinsic_fit` minimises: how far the scene's fit is from the material's own best."""
    q = table.quadrature
    return _residual_of(np.asarray(lobe(q.v, q.l), dtype=np.float64).reshape(-1, 3) - table.values, table)


def intrinsic_fits(bsdf_eval, models=MODELS, quadrature: Quadrature | None = None) -> dict[str, IntrinsicFit]:
    """`intrinsic_fit` for several models from one tabulation of the BSDF: {model: IntrinsicFit}."""
    table = _as_table(bsdf_eval, quadrature)
    return {m: intrinsic_fit(table, m) for m in models}
