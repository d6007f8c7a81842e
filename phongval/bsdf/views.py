"""What the BSDF-space figures show, as data: the seed's lobe table, the directional albedo, the (theta_h, theta_d)
residual, and the range of angles a scene observes. The figures themselves are phongval.plots'."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..scene.model import PhongParams
from .lobes import SEED_INCIDENCES_DEG, PhongLobe, luminance, phong_lobe_from_params, unit_dirs
from .quadrature import FINEST_PANEL, light_grid


# ------------------------------------------------------------------------------------ the seed's lobe table
@dataclass(frozen=True)
class LobeSlices:
    """Polar slices in the plane of incidence: light at incidence theta_i from the -x side, viewer at signed
    theta_o (positive on the mirror side). incidence : (K,) float64 rad; theta_o : (M,) float64 rad in
    [-pi/2, pi/2]; ambient, diffuse, specular, total (the Phong lobes), physical : (K, M, 3) float64 radiance per
    unit irradiance (ambient = K_A I_AL / I_L, constant)."""
    incidence: np.ndarray
    theta_o: np.ndarray
    ambient: np.ndarray
    diffuse: np.ndarray
    specular: np.ndarray
    total: np.ndarray
    physical: np.ndarray
    model: str = "phong"


def lobe_slices(physical, phong: PhongLobe, incidence_deg=SEED_INCIDENCES_DEG, ambient: float = 1.0,
                samples: int = 361) -> LobeSlices:
    """The seed lecture's table filled in: Phong's ambient, diffuse, specular and total lobes and the physical
    lobe at each incidence (degrees) for `samples` view angles from -90 to 90 degrees.

    physical : a `LobeFunction` (a PhysicalBsdf); phong : the fitted PhongLobe (or PhongParams, the classic model);
    ambient : the seed's I_AL in units of the light's I_L (the ambient lobe is K_A * ambient in every direction;
    1 draws K_A as fitted, 0 leaves the ambient out of the total)."""
    if isinstance(phong, PhongParams):
        phong = phong_lobe_from_params(phong)
    if samples < 3:
        raise InputError(f"lobe slices: samples: expected an integer >= 3, got {samples}")
    inc = np.radians(np.asarray(incidence_deg, dtype=np.float64).reshape(-1))
    if np.any(inc < 0) or np.any(inc >= 0.5 * math.pi):
        raise InputError(f"lobe slices: incidence_deg: expected angles in [0, 90), got {list(incidence_deg)}")
    t = np.linspace(-0.5 * math.pi, 0.5 * math.pi, samples)
    K, M = len(inc), len(t)
    v = np.tile(np.stack([np.sin(t), np.zeros(M), np.cos(t)], axis=1), (K, 1))
    l = np.repeat(np.stack([-np.sin(inc), np.zeros(K), np.cos(inc)], axis=1), M, axis=0)
    d, s = phong.components(v, l)
    phys = np.asarray(physical(v, l), dtype=np.float64).reshape(K * M, 3)
    amb = np.broadcast_to(phong.k_a * float(ambient), (K, M, 3)).copy()
    d, s, phys = (x.reshape(K, M, 3) for x in (d, s, phys))
    return LobeSlices(incidence=inc, theta_o=t, ambient=amb, diffuse=d, specular=s, total=amb + d + s,
                      physical=phys, model=phong.model)


def observed_ranges(v: np.ndarray, l: np.ndarray, incidence_deg=SEED_INCIDENCES_DEG, half_width_deg: float = 5.0,
                    plane_deg: float = 10.0) -> list[tuple[float, float] | None]:
    """The signed theta_o range (degrees, positive on the mirror side) a scene observes near each incidence.

    v, l : (P, 3) float64 local unit view and light directions of the scene's pixels (one pair per pixel and
    light). A pair counts for the slice at theta_i when |theta_L - theta_i| <= half_width_deg and V lies within
    plane_deg of L's plane of incidence (any plane at normal incidence). None where no pair counts."""
    v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    l = np.asarray(l, dtype=np.float64).reshape(-1, 3)
    if v.shape != l.shape:
        raise InputError(f"observed ranges: v and l: expected the same shape, got {v.shape} and {l.shape}")
    theta_l = np.degrees(np.arccos(np.clip(l[:, 2], -1, 1)))
    theta_v = np.degrees(np.arccos(np.clip(v[:, 2], -1, 1)))
    lx = np.hypot(l[:, 0], l[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        ax, ay = -l[:, 0] / lx, -l[:, 1] / lx  # unit azimuth of the mirror direction
    normal_inc = lx < 1e-9
    along = v[:, 0] * ax + v[:, 1] * ay  # V's component along the mirror side of the plane
    across = v[:, 0] * (-ay) + v[:, 1] * ax  # V's component normal to the plane
    in_plane = normal_inc | (np.abs(across) <= math.sin(math.radians(plane_deg)))
    signed = np.where(normal_inc | (along >= 0), theta_v, -theta_v)
    out: list[tuple[float, float] | None] = []
    for ti in np.asarray(incidence_deg, dtype=np.float64).reshape(-1):
        sel = in_plane & (np.abs(theta_l - ti) <= half_width_deg) & (v[:, 2] > 0)
        if not np.any(sel):
            out.append(None)
            continue
        s = signed[sel]
        if np.all(normal_inc[sel]):  # the slice is symmetric: mark both sides
            out.append((-float(s.max()), float(s.max())))
        else:
            out.append((float(s.min()), float(s.max())))
    return out


# -------------------------------------------------------------------------------------- directional albedo
@dataclass(frozen=True)
class AlbedoCurve:
    """Directional albedo a(theta) = int lobe(V(theta), L) dw_L: the radiance a white furnace of unit radiance
    returns towards V, equal (by reciprocity, for reciprocal lobes) to the fraction of light from theta that is
    reflected. theta : (K,) float64 rad; albedo : (K, 3) float64."""
    theta: np.ndarray
    albedo: np.ndarray
    name: str = ""


def directional_albedo(lobe, theta_deg=None, order: int = 5, finest: float = FINEST_PANEL,
                       name: str = "") -> AlbedoCurve:
    """The white-furnace albedo of a `LobeFunction` at each theta (degrees; default 0, 1, ..., 89) by composite
    Gauss-Legendre quadrature over the light hemisphere, graded towards the mirror direction (`light_grid`)."""
    th = np.radians(np.arange(0.0, 90.0) if theta_deg is None else np.asarray(theta_deg, dtype=np.float64))
    th = th.reshape(-1)
    if np.any(th < 0) or np.any(th >= 0.5 * math.pi):
        raise InputError("directional albedo: theta_deg: expected angles in [0, 90)")
    grids = [light_grid(float(t), order, finest) for t in th]
    l = np.concatenate([g[0] for g in grids])
    v = np.concatenate([np.broadcast_to(unit_dirs(np.array([t]), np.array([0.0])), g[0].shape)
                        for t, g in zip(th, grids)])
    vals = np.asarray(lobe(np.ascontiguousarray(v), l), dtype=np.float64).reshape(-1, 3)
    out, start = np.empty((len(th), 3)), 0
    for k, (_, w) in enumerate(grids):
        out[k] = np.einsum("i,ic->c", w, vals[start:start + len(w)])  # not @: a threaded BLAS gemv
        start += len(w)
    return AlbedoCurve(theta=th, albedo=out, name=name or getattr(lobe, "name", ""))


# ------------------------------------------------------------------------- Rusinkiewicz (theta_h, theta_d)
def halfdiff_angles(v: np.ndarray, l: np.ndarray) -> np.ndarray:
    """(P, 2) float64 (theta_h, theta_d) in radians of local unit direction pairs v, l (P, 3) (Rusinkiewicz 1998:
    theta_h = angle(N, H), theta_d = angle(H, L))."""
    v = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    l = np.asarray(l, dtype=np.float64).reshape(-1, 3)
    s = v + l
    norm = np.linalg.norm(s, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        hz = np.where(norm > 0, s[:, 2] / norm, 1.0)
    # angle(H, L) is half the angle between V and L, from the chord |V - L| (stable near 0)
    theta_d = np.arcsin(np.clip(0.5 * np.linalg.norm(v - l, axis=1), 0.0, 1.0))
    return np.stack([np.arccos(np.clip(hz, -1.0, 1.0)), theta_d], axis=1)


@dataclass(frozen=True)
class HalfDiffResidual:
    """Phong minus physical over Rusinkiewicz's (theta_h, theta_d), RMS over phi_d of the pairs above both horizons.

    theta_h_edges (H+1,), theta_d_edges (D+1,) : float64 rad; rms : (H, D, 3) float64, NaN where no phi_d gives a
    valid pair; relative : (H, D) float64, luminance RMS residual / luminance RMS physical lobe; counts : (H, D)
    int64, the observed pairs per cell (None when none were given)."""
    theta_h_edges: np.ndarray
    theta_d_edges: np.ndarray
    rms: np.ndarray
    relative: np.ndarray
    counts: np.ndarray | None = None

    @property
    def observed(self) -> np.ndarray | None:
        """(H, D) bool: the cells the scene observes."""
        return None if self.counts is None else self.counts > 0


def halfdiff_residual(physical, phong, observed=None, bins: tuple[int, int] = (45, 45),
                      phi_samples: int = 32) -> HalfDiffResidual:
    """The residual of `phong` (a LobeFunction, e.g. a PhongLobe) against `physical` over (theta_h, theta_d).

    Each cell's centre is evaluated at phi_samples azimuths phi_d (phi_h = 0, isotropy). observed : None, an
    (P, 2) array of (theta_h, theta_d) in radians, or an (P, 2, 3) array of (v, l) local direction pairs: counted
    per cell, so a report can mask the map to the angles its scene sees."""
    nh, nd = (int(b) for b in bins)
    if nh < 1 or nd < 1 or phi_samples < 1:
        raise InputError(f"halfdiff residual: bins and phi_samples: expected positive integers, got {bins}, "
                         f"{phi_samples}")
    he = np.linspace(0.0, 0.5 * math.pi, nh + 1)
    de = np.linspace(0.0, 0.5 * math.pi, nd + 1)
    th, td = 0.5 * (he[1:] + he[:-1]), 0.5 * (de[1:] + de[:-1])
    pd = (np.arange(phi_samples) + 0.5) * (2.0 * math.pi / phi_samples)
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    d = unit_dirs(TD.ravel(), PD.ravel())  # L in the half-vector frame
    dv = d * np.array([-1.0, -1.0, 1.0])  # V: L mirrored about H
    c, s = np.cos(TH.ravel()), np.sin(TH.ravel())

    def rot(x):  # rotate the half-vector frame by theta_h about y: H = (sin theta_h, 0, cos theta_h)
        return np.stack([c * x[:, 0] + s * x[:, 2], x[:, 1], -s * x[:, 0] + c * x[:, 2]], axis=1)

    l, v = rot(d), rot(dv)
    ok = (l[:, 2] > 0) & (v[:, 2] > 0)
    res = np.zeros((len(ok), 3))
    phys = np.zeros((len(ok), 3))
    if np.any(ok):
        phys[ok] = np.asarray(physical(v[ok], l[ok]), dtype=np.float64).reshape(-1, 3)
        res[ok] = np.asarray(phong(v[ok], l[ok]), dtype=np.float64).reshape(-1, 3) - phys[ok]
    shape = (nh, nd, phi_samples)
    okc = ok.reshape(shape)
    cnt = okc.sum(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.sum(res.reshape(*shape, 3) ** 2 * okc[..., None], axis=2) / cnt[..., None])
        lr = np.sqrt(np.sum(luminance(res).reshape(shape) ** 2 * okc, axis=2) / cnt)
        lp = np.sqrt(np.sum(luminance(phys).reshape(shape) ** 2 * okc, axis=2) / cnt)
        rel = np.where(lp > 0, lr / lp, np.nan)
    rms[cnt == 0] = np.nan
    rel[cnt == 0] = np.nan
    counts = None
    if observed is not None:
        obs = np.asarray(observed, dtype=np.float64)
        if obs.ndim == 3 and obs.shape[1:] == (2, 3):
            obs = halfdiff_angles(obs[:, 0], obs[:, 1])
        if obs.ndim != 2 or obs.shape[1] != 2:
            raise InputError(f"halfdiff residual: observed: expected (P, 2) angles or (P, 2, 3) direction pairs, "
                             f"got shape {obs.shape}")
        counts, _, _ = np.histogram2d(obs[:, 0], obs[:, 1], bins=(he, de))
        counts = counts.astype(np.int64)
    return HalfDiffResidual(theta_h_edges=he, theta_d_edges=de, rms=rms, relative=rel, counts=counts)
