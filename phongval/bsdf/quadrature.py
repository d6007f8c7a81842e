"""Quadrature over (viewer, light) pairs of the two upper hemispheres, graded towards the mirror direction."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .lobes import GRAZING_DEG, unit_dirs

FINEST_PANEL = 1e-3  # rad: the smallest quadrature panel next to the mirror direction; resolves (V.R)^n to n ~ 1e6


# ------------------------------------------------------------------------------------------------- quadrature
def _graded_breaks(lo: float, hi: float, centre: float, finest: float, extra=()) -> np.ndarray:
    """Panel edges on [lo, hi], doubling in width away from `centre` (the lobe's peak), plus `extra` edges."""
    centre = min(max(centre, lo), hi)
    pts = [lo, hi, centre, *[e for e in extra if lo < e < hi]]
    d = finest
    while d < hi - lo:
        pts += [centre - d, centre + d]
        d *= 2.0
    b = np.unique(np.clip(pts, lo, hi))
    return b[np.concatenate([[True], np.diff(b) > 1e-12])]


def _gauss_panels(breaks: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes and weights (both (P*order,) float64) on the panels between `breaks`."""
    x, w = np.polynomial.legendre.leggauss(order)
    a, b = breaks[:-1, None], breaks[1:, None]
    return ((a + b) / 2 + (b - a) / 2 * x).ravel(), ((b - a) / 2 * w).ravel()


def light_grid(theta_v: float, order: int, finest: float,
                max_theta: float = 0.5 * math.pi) -> tuple[np.ndarray, np.ndarray]:
    """Light directions L (M, 3) and solid-angle weights (M,) over the cap theta_L <= max_theta for a viewer at polar
    angle theta_v and azimuth 0: graded towards the mirror direction (theta_v, pi); phi in [0, pi] doubled by
    symmetry (isotropy)."""
    t, wt = _gauss_panels(_graded_breaks(0.0, max_theta, theta_v, finest, extra=(math.radians(GRAZING_DEG),)), order)
    p, wp = _gauss_panels(_graded_breaks(0.0, math.pi, math.pi, finest), order)
    T, P = np.meshgrid(t, p, indexing="ij")
    W = np.outer(wt * np.sin(t), 2.0 * wp)
    return unit_dirs(T.ravel(), P.ravel()), W.ravel()


@dataclass(frozen=True)
class Quadrature:
    """A quadrature over (viewer, light) pairs of the two upper hemispheres.

    v, l : (N, 3) float64 unit vectors (local frame, viewer at azimuth 0); w : (N,) float64 weights with
    sum(w g) ~ int int g dw_V dw_L (so sum(w) = (2 pi)^2); theta_v, theta_l : (N,) float64 polar angles."""
    v: np.ndarray
    l: np.ndarray
    w: np.ndarray
    theta_v: np.ndarray
    theta_l: np.ndarray

    @property
    def grazing(self) -> np.ndarray:
        """(N,) bool: theta_V or theta_L beyond GRAZING_DEG."""
        g = math.radians(GRAZING_DEG)
        return (self.theta_v > g) | (self.theta_l > g)


@functools.lru_cache(maxsize=8)
def fit_quadrature(order: int = 4, finest: float = FINEST_PANEL, max_theta_deg: float = 90.0) -> Quadrature:
    """The quadrature `intrinsic_fit` uses: composite Gauss-Legendre in theta_V (panels at 0, 20, 40, 55, 70, 80,
    85, 90 degrees; phi_V integrated by isotropy, weight 2 pi) times, per theta_V, the graded light grid of
    `light_grid` (panels from `finest` rad at the mirror direction doubling outwards, an edge at 70 degrees).

    max_theta_deg < 90 leaves out both directions beyond it, as measured BRDF sets do (cached: the arrays are
    read-only)."""
    if not 0 < max_theta_deg <= 90:
        raise InputError(f"fit quadrature: max_theta_deg: expected a value in (0, 90], got {max_theta_deg}")
    top = math.radians(max_theta_deg)
    edges = np.radians([0.0, 20, 40, 55, 70, 80, 85, 90])
    edges = np.unique(np.append(edges[edges < top], top))
    tv, wv = _gauss_panels(edges, order)
    vs, ls, ws, tvs = [], [], [], []
    for t, w in zip(tv, wv):
        L, wl = light_grid(float(t), order, finest, top)
        ls.append(L)
        ws.append(wl * (2.0 * math.pi * math.sin(t) * w))
        vs.append(np.broadcast_to(unit_dirs(np.array([t]), np.array([0.0])), L.shape))
        tvs.append(np.full(len(wl), t))
    l = np.concatenate(ls)
    arrays = dict(v=np.ascontiguousarray(np.concatenate(vs)), l=l, w=np.concatenate(ws),
                  theta_v=np.concatenate(tvs), theta_l=np.arccos(np.clip(l[:, 2], -1.0, 1.0)))
    for a in arrays.values():
        a.flags.writeable = False
    return Quadrature(**arrays)


@dataclass(frozen=True)
class BsdfTable:
    """A lobe tabulated on a `Quadrature`: values (N, 3) float64, radiance per unit irradiance at each pair."""
    quadrature: Quadrature
    values: np.ndarray
    name: str = ""


def tabulate(lobe, quadrature: Quadrature | None = None, name: str = "") -> BsdfTable:
    """Evaluate a `LobeFunction` (a PhysicalBsdf, a PhongLobe, any callable) once on a quadrature."""
    q = quadrature if quadrature is not None else fit_quadrature()
    vals = np.asarray(lobe(q.v, q.l), dtype=np.float64).reshape(len(q.w), 3)
    return BsdfTable(quadrature=q, values=vals, name=name or getattr(lobe, "name", ""))
