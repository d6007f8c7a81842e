"""The material itself, in BSDF space: the physical BSDF (Mitsuba's own ``bsdf.eval``) beside Phong lobes.

Units. Every lobe here is what phongval's caster computes per unit irradiance I_L = 1 from one light: the radiance
leaving towards the viewer V when the light is in direction L, both unit vectors in the surface's local frame
(z = the shading normal). For a physical BSDF that is f(V, L) cos theta_L, exactly what Mitsuba's ``bsdf.eval``
returns with ``si.wi = V`` and ``wo = L`` (a Lambertian of albedo rho gives rho/pi cos theta_L); for the seed's
Phong it is K_D (N.L) + K_S (V.R)^n. Nothing is rendered.

In these units Ngan et al. 2005's cosine-weighted BRDF residual (rho_model - rho_data) cos theta_i is simply the
difference of the two lobes, and their sin theta_i sin theta_o measure on a (theta, phi) grid is the solid-angle
measure, so their weighted L2 error is the integral over both hemispheres

    E^2 = int int |lobe_model(V, L) - lobe_data(V, L)|^2 dw_V dw_L        (summed over R, G, B),

which `intrinsic_fit` minimises by quadrature (`fit_quadrature`).

The model family (`MODELS`), all in radiance per unit irradiance, zero where N.L <= 0 or N.V <= 0:

- ``phong``: the seed's  K_D (N.L) + K_S (V.R)^n,  R = 2 (N.L) N - L;
- ``normalized``: Lafortune & Willems 1994's modified Phong BRDF K_D + K_S (n+2)/(2 pi) (V.R)^n, so the lobe is
  K_D (N.L) + K_S (n+2)/(2 pi) (V.R)^n (N.L): the normalisation and the N.L factor of a physical BRDF;
- ``blinn``: K_D (N.L) + K_S (N.H)^n,  H = (V + L)/|V + L| (the seed's form with the half vector);
- ``phong_schlick``: the seed's lobe with Schlick's Fresnel on K_S, K_S F(theta_d)/F0 with
  F = F0 + (1 - F0)(1 - cos theta_d)^5 and cos theta_d = V.H, written linearly as
  K_D (N.L) + [K_S + K_F (1 - V.H)^5] (V.R)^n with K_F = K_S (1 - F0)/F0 >= 0, so F0 = K_S / (K_S + K_F).

Every K is linear for a fixed n, so the fit is a variable projection: nlopt searches log10 n, exact non-negative
least squares (every active set of the 2 or 3 columns, per channel) gives the K's.

Isotropy is assumed throughout (phi_V = 0 and the lobe symmetric in phi_L - phi_V -> -(phi_L - phi_V)); an
anisotropic BSDF is seen in its tangent-x plane only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..scene.model import PhongParams

MODELS = ("phong", "normalized", "blinn", "phong_schlick")


GRAZING_DEG = 70.0  # "grazing": theta_V or theta_L beyond this many degrees


SEED_INCIDENCES_DEG = (60.0, 25.0, 0.0)  # the incidences of the seed lecture's lobe table


LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 weights: the channel the figures plot


# A lobe: (V (N, 3), L (N, 3)) float64 unit vectors in the local frame -> (N, 3) float64 radiance per unit I_L.
LobeFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ----------------------------------------------------------------------------------------------- geometry helpers
def unit_dirs(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """(N, 3) float64 unit vectors at polar angle theta and azimuth phi (radians)."""
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


@dataclass(frozen=True)
class LobeGeometry:
    """Per-pair quantities every model needs, computed stably from the vectors. All arrays shape (N,), float64."""
    cos_l: np.ndarray  # N.L
    valid: np.ndarray  # bool: N.L > 0 and N.V > 0
    h_mirror: np.ndarray  # 1 - V.R = |V - R|^2 / 2
    h_half: np.ndarray  # 1 - N.H
    fresnel5: np.ndarray  # (1 - V.H)^5

    @classmethod
    def of(cls, v: np.ndarray, l: np.ndarray) -> "LobeGeometry":
        v = np.asarray(v, dtype=np.float64)
        l = np.asarray(l, dtype=np.float64)
        # R = (-l_x, -l_y, l_z), so V - R = (v_x + l_x, v_y + l_y, v_z - l_z)
        sx, sy = v[:, 0] + l[:, 0], v[:, 1] + l[:, 1]
        sz = v[:, 2] + l[:, 2]
        h_mirror = 0.5 * (sx * sx + sy * sy + (v[:, 2] - l[:, 2]) ** 2)
        norm = np.sqrt(sx * sx + sy * sy + sz * sz)
        with np.errstate(invalid="ignore", divide="ignore"):
            # 1 - N.H = (|V+L| - s_z)/|V+L| = (s_x^2 + s_y^2) / (|V+L| (|V+L| + s_z))
            h_half = np.where(norm > 0, (sx * sx + sy * sy) / (norm * (norm + sz)), 1.0)
        cos_d = np.sqrt(np.clip(0.5 * (1.0 + np.sum(v * l, axis=1)), 0.0, 1.0))  # V.H = cos(angle(V, L) / 2)
        valid = (l[:, 2] > 0) & (v[:, 2] > 0)
        return cls(cos_l=np.where(valid, l[:, 2], 0.0), valid=valid, h_mirror=h_mirror, h_half=h_half,
                   fresnel5=(1.0 - cos_d) ** 5)


def spec_log(model: str, geo: LobeGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(mask (N,) bool, log of the lobe's base cosine (M,)) where the specular lobe is non-zero."""
    h = geo.h_half if model == "blinn" else geo.h_mirror
    mask = geo.valid & (h < 1.0)
    return mask, np.log1p(-h[mask])


def lobe_columns(model: str, n: float, geo: LobeGeometry, spec_mask: np.ndarray, spec_log: np.ndarray) -> np.ndarray:
    """The model's linear columns, shape (N, k) float64: [N.L, lobe] or [N.L, lobe, (1 - V.H)^5 lobe]."""
    k = 3 if model == "phong_schlick" else 2
    cols = np.zeros((geo.cos_l.shape[0], k))
    cols[:, 0] = geo.cos_l
    p = np.exp(n * spec_log)
    if model == "normalized":
        p = p * ((n + 2.0) / (2.0 * math.pi)) * geo.cos_l[spec_mask]
    cols[spec_mask, 1] = p
    if k == 3:
        cols[spec_mask, 2] = p * geo.fresnel5[spec_mask]
    return cols


def check_model(model: str) -> None:
    if model not in MODELS:
        raise InputError(f"lobe model: expected one of {', '.join(MODELS)}, got {model!r}")


# ------------------------------------------------------------------------------------------------- Phong lobes
def _rgb(x) -> np.ndarray:
    a = np.array(x, dtype=np.float64).reshape(-1)
    return np.repeat(a, 3) if a.size == 1 else a


@dataclass(frozen=True)
class PhongLobe:
    """One member of the model family with its parameters; callable as a `LobeFunction` (without the ambient).

    k_a, k_d, k_s, k_f : (3,) float64 RGB; shininess : n. k_f is the Fresnel coefficient of ``phong_schlick``
    (0 for the other models); k_a is drawn as the ambient lobe K_A I_AL by `lobe_slices` and plays no part in a
    BSDF, which has no ambient light."""
    model: str = "phong"
    k_d: np.ndarray = field(default_factory=lambda: np.zeros(3))
    k_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    shininess: float = 1.0
    k_a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    k_f: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        check_model(self.model)
        for name in ("k_a", "k_d", "k_s", "k_f"):
            object.__setattr__(self, name, _rgb(getattr(self, name)))
        object.__setattr__(self, "shininess", float(self.shininess))

    @property
    def f0(self) -> np.ndarray:
        """(3,) Schlick's normal-incidence reflectance K_S / (K_S + K_F) (1 where both are 0)."""
        tot = self.k_s + self.k_f
        return np.where(tot > 0, self.k_s / np.where(tot > 0, tot, 1.0), 1.0)

    def components(self, v: np.ndarray, l: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(diffuse, specular), each shape (N, 3) float64, for V, L of shape (N, 3)."""
        geo = LobeGeometry.of(v, l)
        mask, logc = spec_log(self.model, geo)
        cols = lobe_columns(self.model, self.shininess, geo, mask, logc)
        diffuse = cols[:, :1] * self.k_d
        spec = cols[:, 1:2] * self.k_s
        if cols.shape[1] == 3:
            spec = spec + cols[:, 2:3] * self.k_f
        return diffuse, spec

    def __call__(self, v: np.ndarray, l: np.ndarray) -> np.ndarray:
        d, s = self.components(v, l)
        return d + s


def phong_lobe_from_params(params: PhongParams, model: str = "phong") -> PhongLobe:
    """A `PhongLobe` from phongval's PhongParams (a scene fit's optimum or a material's starting values)."""
    return PhongLobe(model=model, k_a=params.k_a, k_d=params.k_d, k_s=params.k_s, shininess=params.shininess)


def luminance(x: np.ndarray) -> np.ndarray:
    return x @ LUMINANCE
