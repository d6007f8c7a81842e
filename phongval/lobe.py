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

import contextlib
import functools
import importlib
import math
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ._mitsuba import choose_variant, clean_mitsuba_message
from .errors import InputError, SceneError
from .scene.model import PhongParams
from .scene.instances import group_shapes

log = logging.getLogger("phongval")

__all__ = [
    "MODELS", "GRAZING_DEG", "SEED_INCIDENCES_DEG", "LobeFunction",
    "PhysicalBsdf", "physical_bsdf", "physical_bsdfs", "mitsuba_bsdf",
    "PhongLobe", "phong_lobe_from_params",
    "Quadrature", "fit_quadrature", "BsdfTable", "tabulate",
    "IntrinsicFit", "intrinsic_fit", "intrinsic_fits", "LobeResidual", "lobe_residual",
    "LobeSlices", "lobe_slices", "observed_ranges", "plot_lobe_slices",
    "AlbedoCurve", "directional_albedo", "plot_albedo",
    "HalfDiffResidual", "halfdiff_residual", "plot_halfdiff_residual", "halfdiff_angles",
    "walter_blinn_exponent", "mirror_phong_exponent", "ConversionResult", "roughness_conversion",
]

MODELS = ("phong", "normalized", "blinn", "phong_schlick")
GRAZING_DEG = 70.0  # "grazing": theta_V or theta_L beyond this many degrees
SEED_INCIDENCES_DEG = (60.0, 25.0, 0.0)  # the incidences of the seed lecture's lobe table
LOG10_N_RANGE = (-1.0, 6.0)  # the shininess searched, as phongval's scene fits do (Ngan's fits reach 1.2e5)
LOG10_N_SCAN_STEP = 0.25  # the coarse scan of log10 n before nlopt polishes the best point
FINEST_PANEL = 1e-3  # rad: the smallest quadrature panel next to the mirror direction; resolves (V.R)^n to n ~ 1e6
SPECULAR_FLOOR = 1e-6  # a specular part below this fraction of the data is float32 rounding of Mitsuba's values
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 weights: the channel the figures plot

# A lobe: (V (N, 3), L (N, 3)) float64 unit vectors in the local frame -> (N, 3) float64 radiance per unit I_L.
LobeFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ----------------------------------------------------------------------------------------------- geometry helpers
def _unit_dirs(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """(N, 3) float64 unit vectors at polar angle theta and azimuth phi (radians)."""
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


@dataclass(frozen=True)
class _Geometry:
    """Per-pair quantities every model needs, computed stably from the vectors. All arrays shape (N,), float64."""
    cos_l: np.ndarray  # N.L
    valid: np.ndarray  # bool: N.L > 0 and N.V > 0
    h_mirror: np.ndarray  # 1 - V.R = |V - R|^2 / 2
    h_half: np.ndarray  # 1 - N.H
    fresnel5: np.ndarray  # (1 - V.H)^5

    @classmethod
    def of(cls, v: np.ndarray, l: np.ndarray) -> "_Geometry":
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


def _spec_log(model: str, geo: _Geometry) -> tuple[np.ndarray, np.ndarray]:
    """(mask (N,) bool, log of the lobe's base cosine (M,)) where the specular lobe is non-zero."""
    h = geo.h_half if model == "blinn" else geo.h_mirror
    mask = geo.valid & (h < 1.0)
    return mask, np.log1p(-h[mask])


def _columns(model: str, n: float, geo: _Geometry, spec_mask: np.ndarray, spec_log: np.ndarray) -> np.ndarray:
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


def _check_model(model: str) -> None:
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
        _check_model(self.model)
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
        geo = _Geometry.of(v, l)
        mask, logc = _spec_log(self.model, geo)
        cols = _columns(self.model, self.shininess, geo, mask, logc)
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


# ------------------------------------------------------------------------------------------ the physical BSDF
@dataclass(frozen=True)
class PhysicalBsdf:
    """A Mitsuba BSDF object, callable as a `LobeFunction`: f(V, L) cos theta_L from its own ``eval``.

    name : the material's name (as phongval's Material.name); plugin : Mitsuba's class name; variant : the Mitsuba
    variant the object lives in; uv : the texture coordinate at which textured parameters are looked up."""
    name: str
    plugin: str
    variant: str
    uv: tuple[float, float] = (0.5, 0.5)
    bsdf: object = field(default=None, repr=False, compare=False)

    def __call__(self, v: np.ndarray, l: np.ndarray) -> np.ndarray:
        import drjit as dr  # heavy; needed only to evaluate Mitsuba's BSDF
        import mitsuba

        # the variant's own module gives its types without mi.set_variant, which costs ~0.1 s each way and would
        # change the variant under the caller's feet; BSDFContext is variant-independent
        mv = importlib.import_module(f"mitsuba.{self.variant}")
        v = np.ascontiguousarray(v, dtype=np.float64)
        l = np.ascontiguousarray(l, dtype=np.float64)
        n = v.shape[0]
        if n == 0:
            return np.zeros((0, 3))
        ctx = mitsuba.BSDFContext()
        if self.variant.startswith("scalar"):
            out = np.empty((n, 3))
            for i in range(n):
                si = mv.SurfaceInteraction3f()
                si.wi = mv.Vector3f(*v[i])
                si.uv = mv.Point2f(*self.uv)
                si.sh_frame = mv.Frame3f(mv.Vector3f(0, 0, 1))
                out[i] = np.array(self.bsdf.eval(ctx, si, mv.Vector3f(*l[i])), dtype=np.float64)[:3]
        else:
            si = dr.zeros(mv.SurfaceInteraction3f, n)
            si.wi = mv.Vector3f(v[:, 0], v[:, 1], v[:, 2])
            si.uv = mv.Point2f(self.uv[0], self.uv[1])
            si.sh_frame = mv.Frame3f(mv.Vector3f(0, 0, 1))
            val = self.bsdf.eval(ctx, si, mv.Vector3f(l[:, 0], l[:, 1], l[:, 2]))
            out = np.array(val, dtype=np.float64).reshape(3, n).T.copy()
        if not np.all(np.isfinite(out)):
            bad = int(np.count_nonzero(~np.isfinite(out).all(axis=1)))
            raise SceneError(f"material {self.name}: Mitsuba's {self.plugin}.eval gave {bad} non-finite values; "
                             f"expected finite radiance")
        return out


@contextlib.contextmanager
def _using_variant(variant: str):
    """Mitsuba with `variant` set for the block, the caller's variant (if any) restored after it."""
    import mitsuba as mi  # heavy; needed only by the BSDF-space view

    old = mi.variant()
    if old != variant:
        mi.set_variant(variant)
    try:
        yield mi
    finally:
        if old is not None and old != variant:
            mi.set_variant(old)


def physical_bsdfs(scene_xml_path: str, variant: str | None = None, uv: tuple[float, float] = (0.5, 0.5),
                   shape_materials=None, parameters=()) -> dict[str, PhysicalBsdf]:
    """Every material of a Mitsuba scene as a `PhysicalBsdf`, keyed by phongval's material name.

    The objects are Mitsuba's own, loaded from the XML (exact: textures, anisotropy, `nonlinear`, a twosided
    wrapper's own front and back all stay as Mitsuba built them, which `Material.bsdf_params` summarises only).
    Names follow `phongval.scene.load_scene`: shape i has material `shape_materials[i]` (`Scene.shape_materials()`);
    without it, the BSDF's id, else the shape's id (or `shape<i>`). parameters : the load-time `$name` values. The
    shapes of shape groups (`phongval.scene.group_shapes`) give their named BSDFs."""
    if not os.path.isfile(scene_xml_path):
        raise SceneError(f"{scene_xml_path}: scene file not found")
    var = choose_variant(variant)
    with _using_variant(var) as mi:
        try:
            ms = mi.load_file(scene_xml_path, optimize=False, **dict(parameters))
        except Exception as exc:  # Mitsuba raises RuntimeError for every load failure
            msg = clean_mitsuba_message(exc)
            raise SceneError(msg if scene_xml_path in msg else f"{scene_xml_path}: {msg}") from None
        out: dict[str, PhysicalBsdf] = {}
        for si, shape in enumerate(ms.shapes()):
            if shape.class_name() == "Instance":  # its BSDF is not its group's shapes' (below)
                continue
            bsdf = shape.bsdf()
            if shape_materials is not None:
                name = shape_materials[si] if si < len(shape_materials) else None
                if name is None:
                    continue
            else:
                sname = shape.id() or f"shape{si}"
                name = sname if shape.emitter() is not None else (bsdf.id() or sname)
            if name not in out and "MeshAttribute[" in str(bsdf):
                # a mesh attribute is evaluated from the shape's mesh, which a bare (theta, phi, uv) query has
                # not: Mitsuba's scalar variants crash on it. The material has no BSDF-space view.
                log.warning("%s: material %r: its BSDF reads a mesh attribute; no BSDF-space view", scene_xml_path,
                            name)
                continue
            if name not in out:
                out[name] = PhysicalBsdf(name=name, plugin=bsdf.class_name(), variant=var, uv=tuple(uv), bsdf=bsdf)
        for shapes in group_shapes(mi, ms).values():  # a shape group's named BSDFs
            for bsdf in (s.bsdf() for s in shapes if s.emitter() is None and s.bsdf().id()):
                out.setdefault(bsdf.id(), PhysicalBsdf(name=bsdf.id(), plugin=bsdf.class_name(), variant=var,
                                                       uv=tuple(uv), bsdf=bsdf))
    return out


def physical_bsdf(scene_xml_path: str, material_name: str, variant: str | None = None,
                  uv: tuple[float, float] = (0.5, 0.5)) -> PhysicalBsdf:
    """The material `material_name` of a Mitsuba scene as a `PhysicalBsdf` (see `physical_bsdfs`)."""
    all_ = physical_bsdfs(scene_xml_path, variant, uv)
    if material_name not in all_:
        raise InputError(f"{scene_xml_path}: material {material_name!r} not in the scene; expected one of "
                         f"{', '.join(all_)}")
    return all_[material_name]


def mitsuba_bsdf(spec: dict, name: str = "", variant: str | None = None) -> PhysicalBsdf:
    """A `PhysicalBsdf` from a Mitsuba plugin dictionary, e.g. {"type": "roughconductor", "alpha": 0.1}."""
    var = choose_variant(variant)
    with _using_variant(var) as mi:
        try:
            obj = mi.load_dict(dict(spec))
        except Exception as exc:  # Mitsuba raises RuntimeError for every bad plugin dictionary
            raise InputError(f"bsdf {spec.get('type')!r}: {clean_mitsuba_message(exc)}") from None
    return PhysicalBsdf(name=name or str(spec.get("type")), plugin=obj.class_name(), variant=var, bsdf=obj)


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


def _light_grid(theta_v: float, order: int, finest: float,
                max_theta: float = 0.5 * math.pi) -> tuple[np.ndarray, np.ndarray]:
    """Light directions L (M, 3) and solid-angle weights (M,) over the cap theta_L <= max_theta for a viewer at polar
    angle theta_v and azimuth 0: graded towards the mirror direction (theta_v, pi); phi in [0, pi] doubled by
    symmetry (isotropy)."""
    t, wt = _gauss_panels(_graded_breaks(0.0, max_theta, theta_v, finest, extra=(math.radians(GRAZING_DEG),)), order)
    p, wp = _gauss_panels(_graded_breaks(0.0, math.pi, math.pi, finest), order)
    T, P = np.meshgrid(t, p, indexing="ij")
    W = np.outer(wt * np.sin(t), 2.0 * wp)
    return _unit_dirs(T.ravel(), P.ravel()), W.ravel()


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
    `_light_grid` (panels from `finest` rad at the mirror direction doubling outwards, an edge at 70 degrees).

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
        L, wl = _light_grid(float(t), order, finest, top)
        ls.append(L)
        ws.append(wl * (2.0 * math.pi * math.sin(t) * w))
        vs.append(np.broadcast_to(_unit_dirs(np.array([t]), np.array([0.0])), L.shape))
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
    """argmin_{c >= 0} c'Gc - 2 c'g for a k x k Gram G (k <= 3) and g of shape (k,), by trying every active set."""
    k = len(g)
    best, best_val = np.zeros(k), 0.0
    for mask in range(1, 1 << k):
        idx = [j for j in range(k) if mask >> j & 1]
        sub = G[np.ix_(idx, idx)]
        try:
            c = np.linalg.solve(sub, g[idx])
        except np.linalg.LinAlgError:
            continue
        if np.all(c >= 0):
            val = float(c @ sub @ c - 2 * c @ g[idx])
            if val < best_val:
                full = np.zeros(k)
                full[idx] = c
                best, best_val = full, val
    return best


class _Profile:
    """The loss profiled over the K's for one model on one table: loss(log10 n) and the K's that attain it.

    Only the specular columns change with n, so everything else is summed once; the specular sums run over the
    pairs where the lobe is non-zero."""

    def __init__(self, model: str, table: BsdfTable):
        q = table.quadrature
        self.model, self.table = model, table
        self.geo = _Geometry.of(q.v, q.l)
        self.mask, self.logc = _spec_log(model, self.geo)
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
        cols = _columns(self.model, 10.0 ** u, self.geo, self.mask, self.logc)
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

    _check_model(model)
    table = _as_table(bsdf_eval, quadrature)
    prof = _Profile(model, table)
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


def _lum(x: np.ndarray) -> np.ndarray:
    return x @ LUMINANCE


def plot_lobe_slices(slices: LobeSlices, path: str, observed=None, title: str = "", dpi: int = 100) -> str:
    """Write the seed's table as a PNG: one row per incidence, columns ambient, diffuse, specular, total; each
    panel a polar slice (radius = luminance of the lobe, normal up) with the physical lobe dashed beside it, the
    light's direction as an arrow and the observed theta_o range shaded. observed : None, one (lo, hi) pair in
    degrees for every row, or one pair (or None) per row, as `observed_ranges` returns. Returns path."""
    import matplotlib  # plotting only; imported where used as phongval.report does

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    K = len(slices.incidence)
    if observed is None or (len(observed) == 2 and all(isinstance(x, (int, float)) for x in observed)):
        observed = [observed] * K
    if len(observed) != K:
        raise InputError(f"lobe plot: observed: expected {K} ranges (one per incidence), got {len(observed)}")
    cols = ("ambient", "diffuse", "specular", "total")
    fig, axes = plt.subplots(K, 4, subplot_kw={"projection": "polar"}, figsize=(11, 1.75 * K + 0.9), squeeze=False)
    fig.subplots_adjust(left=0.07, right=0.9, top=1 - 0.75 / (1.75 * K + 0.9), bottom=0.02, wspace=0.08, hspace=0.12)
    phys = _lum(slices.physical)
    for r in range(K):
        parts = {c: _lum(getattr(slices, c)[r]) for c in cols}
        rmax = max(float(np.max(parts["total"])), float(np.max(phys[r])), 1e-12) * 1.08
        for c, name in enumerate(cols):
            ax = axes[r, c]
            ax.set_theta_zero_location("N")
            ax.set_theta_direction(-1)
            ax.set_thetamin(-90)
            ax.set_thetamax(90)
            ax.set_ylim(0, rmax)
            ax.set_yticklabels([])
            ax.set_xticks(np.radians([-60, -30, 0, 30, 60]))
            ax.tick_params(labelsize=6)
            rng = observed[r]
            if rng is not None:
                ax.fill_between(np.radians(np.linspace(rng[0], rng[1], 50)), 0, rmax, color="gold", alpha=0.25,
                                lw=0)
            ax.plot(slices.theta_o, phys[r], "--", color="0.35", lw=1.0, label="physical")
            ax.plot(slices.theta_o, parts[name], color="C0" if name != "total" else "C3", lw=1.4,
                    label=f"{slices.model} {name}")
            ti = float(slices.incidence[r])
            ax.annotate("", xy=(0, 0), xytext=(-ti, 0.95 * rmax),
                        arrowprops=dict(arrowstyle="->", color="orange", lw=1.2))
            if r == 0:
                ax.set_title(f"R_{name}", fontsize=9)
            if c == 0:
                ax.text(-0.13, 0.35, f"theta_i = {math.degrees(ti):.0f} deg", transform=ax.transAxes,
                        rotation=90, va="center", fontsize=8)
    axes[0, 3].legend(loc="upper left", fontsize=6, bbox_to_anchor=(0.92, 1.1))
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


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
    Gauss-Legendre quadrature over the light hemisphere, graded towards the mirror direction (`_light_grid`)."""
    th = np.radians(np.arange(0.0, 90.0) if theta_deg is None else np.asarray(theta_deg, dtype=np.float64))
    th = th.reshape(-1)
    if np.any(th < 0) or np.any(th >= 0.5 * math.pi):
        raise InputError("directional albedo: theta_deg: expected angles in [0, 90)")
    grids = [_light_grid(float(t), order, finest) for t in th]
    l = np.concatenate([g[0] for g in grids])
    v = np.concatenate([np.broadcast_to(_unit_dirs(np.array([t]), np.array([0.0])), g[0].shape)
                        for t, g in zip(th, grids)])
    vals = np.asarray(lobe(np.ascontiguousarray(v), l), dtype=np.float64).reshape(-1, 3)
    out, start = np.empty((len(th), 3)), 0
    for k, (_, w) in enumerate(grids):
        out[k] = np.einsum("i,ic->c", w, vals[start:start + len(w)])  # not @: a threaded BLAS gemv
        start += len(w)
    return AlbedoCurve(theta=th, albedo=out, name=name or getattr(lobe, "name", ""))


def _finish(fig, ax, path: str, title: str, dpi: int) -> str:
    """Title, layout, write the PNG, close: the end of every single-axes figure here."""
    import matplotlib.pyplot as plt  # plotting only; the caller already chose the Agg backend

    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_albedo(curves, path: str, title: str = "", dpi: int = 100) -> str:
    """Write albedo against theta (luminance, and the white-furnace bound 1) for a sequence of AlbedoCurves."""
    import matplotlib  # plotting only; imported where used as phongval.report does

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for i, c in enumerate(curves):
        ax.plot(np.degrees(c.theta), _lum(c.albedo), color=f"C{i}", label=c.name or f"curve {i}")
    ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("theta (deg)")
    ax.set_ylabel("directional albedo (luminance)")
    ax.set_xlim(0, 90)
    ax.legend(fontsize=7)
    return _finish(fig, ax, path, title, dpi)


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
    d = _unit_dirs(TD.ravel(), PD.ravel())  # L in the half-vector frame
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
        lr = np.sqrt(np.sum(_lum(res).reshape(shape) ** 2 * okc, axis=2) / cnt)
        lp = np.sqrt(np.sum(_lum(phys).reshape(shape) ** 2 * okc, axis=2) / cnt)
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


def plot_halfdiff_residual(res: HalfDiffResidual, path: str, title: str = "", dpi: int = 100) -> str:
    """Write the relative residual map over (theta_d, theta_h) as a PNG, unobserved cells hatched when counts are
    known."""
    import matplotlib  # plotting only; imported where used as phongval.report does

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.6, 3.8))
    rel = np.ma.masked_invalid(res.relative)
    m = ax.pcolormesh(np.degrees(res.theta_d_edges), np.degrees(res.theta_h_edges), rel, cmap="magma",
                      vmin=0.0, vmax=max(1.0, float(np.nanpercentile(res.relative, 95))) if rel.count() else 1.0)
    fig.colorbar(m, ax=ax, label="RMS residual / RMS physical (luminance)")
    if res.counts is not None:
        ax.contourf(np.degrees(0.5 * (res.theta_d_edges[1:] + res.theta_d_edges[:-1])),
                    np.degrees(0.5 * (res.theta_h_edges[1:] + res.theta_h_edges[:-1])),
                    (res.counts == 0).astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
    ax.set_xlabel("theta_d (deg)")
    ax.set_ylabel("theta_h (deg)")
    return _finish(fig, ax, path, title, dpi)


# ----------------------------------------------------------------------------------------------- conversions
def walter_blinn_exponent(alpha):
    """Walter et al. 2007 (eq. 33's Phong-Beckmann correspondence): the Blinn-Phong exponent n = 2/alpha^2 - 2 of a
    Beckmann lobe of roughness alpha."""
    a = np.asarray(alpha, dtype=np.float64)
    return 2.0 / a ** 2 - 2.0


def mirror_phong_exponent(alpha):
    """The classic (mirror-vector) Phong exponent matching Walter's Blinn-Phong one: n_blinn / 4.

    Where it comes from: in the plane of incidence the angle between V and R is exactly twice theta_h (the angle
    between N and H), and near the peak cos^n x ~ exp(-n x^2 / 2), so (N.H)^nb and (V.R)^np agree to second order
    when np = nb / 4 (the usual rule of thumb, e.g. the notes in /work/shared/notes/mitsuba-facts.md)."""
    return walter_blinn_exponent(alpha) / 4.0


@dataclass(frozen=True)
class ConversionResult:
    """Fitted shininess against a microfacet roughness sweep, and the measured error of the Walter conversion.

    alphas : (A,) float64; fitted_n, predicted_n, ratio (fitted / predicted), relative_rms,
    nongrazing_relative_rms (both directions within GRAZING_DEG) : {model: (A,) float64}
    for the models "blinn" (predicted by `walter_blinn_exponent`) and "phong" (by `mirror_phong_exponent`), and any
    other fitted model (predicted NaN); holds : {model: (lo, hi) alpha range, the longest run of consecutive sweep
    points with |ratio - 1| <= tolerance, or None}; best_model : (A,) the model of least relative RMS per alpha
    (Ngan's ranking says a half-vector model)."""
    material: str
    distribution: str
    alphas: np.ndarray
    fitted_n: dict
    predicted_n: dict
    ratio: dict
    relative_rms: dict
    nongrazing_relative_rms: dict
    tolerance: float
    holds: dict
    best_model: tuple

    def table(self) -> str:
        """The sweep as a Markdown table."""
        models = list(self.fitted_n)
        head = "| alpha | " + " | ".join(f"{m} n | {m} n/pred | {m} rel RMS" for m in models) + " | best |"
        lines = [head, "|" + "---|" * (2 + 3 * len(models))]
        for i, a in enumerate(self.alphas):
            cells = []
            for m in models:
                r = self.ratio[m][i]
                cells.append(f"{self.fitted_n[m][i]:.4g} | {'-' if not np.isfinite(r) else f'{r:.3f}'} | "
                             f"{self.relative_rms[m][i]:.3f}")
            lines.append(f"| {a:.3g} | " + " | ".join(cells) + f" | {self.best_model[i]} |")
        return "\n".join(lines)


def _longest_run(alphas: np.ndarray, ok: np.ndarray) -> tuple[float, float] | None:
    best, start, best_len = None, None, 0
    for i, good in enumerate(list(ok) + [False]):
        if good and start is None:
            start = i
        if not good and start is not None:
            if i - start > best_len:
                best_len, best = i - start, (float(alphas[start]), float(alphas[i - 1]))
            start = None
    return best


_PREDICTIONS = {"blinn": walter_blinn_exponent, "phong": mirror_phong_exponent}


def roughness_conversion(material: str = "roughconductor", distribution: str = "beckmann", alphas=None,
                         models=("blinn", "phong"), tolerance: float = 0.1, variant: str | None = None,
                         extra: dict | None = None, max_theta_deg: float = 90.0) -> ConversionResult:
    """Fit `models` to Mitsuba's `material` (roughconductor or roughplastic) with `distribution` (beckmann or
    ggx) at each alpha (default 0.02 ... 0.5) and compare the fitted n with Walter's conversion.

    extra : further plugin parameters (e.g. {"diffuse_reflectance": 0.5}); roughconductor defaults to Mitsuba's
    perfect mirror material (F = 1), so the fit sees D G alone. max_theta_deg : fit over both directions within
    this angle of the normal only (`fit_quadrature`); 90 is the whole hemisphere."""
    if material not in ("roughconductor", "roughplastic"):
        raise InputError(f"roughness conversion: material: expected roughconductor or roughplastic, got {material!r}")
    if distribution not in ("beckmann", "ggx"):
        raise InputError(f"roughness conversion: distribution: expected beckmann or ggx, got {distribution!r}")
    for m in models:
        _check_model(m)
    a = np.asarray([0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5] if alphas is None else alphas, dtype=np.float64)
    if np.any(a <= 0) or np.any(a > 1):
        raise InputError("roughness conversion: alphas: expected values in (0, 1]")
    quad = fit_quadrature(max_theta_deg=float(max_theta_deg))
    fitted = {m: np.empty(len(a)) for m in models}
    rel = {m: np.empty(len(a)) for m in models}
    inner = {m: np.empty(len(a)) for m in models}
    for i, alpha in enumerate(a):
        spec = {"type": material, "distribution": distribution, "alpha": float(alpha), **(extra or {})}
        fits = intrinsic_fits(mitsuba_bsdf(spec, variant=variant), models, quad)
        for m in models:
            fitted[m][i] = fits[m].shininess
            rel[m][i] = fits[m].relative_rms
            inner[m][i] = fits[m].nongrazing_relative_rms
    pred = {m: (_PREDICTIONS[m](a) if m in _PREDICTIONS else np.full(len(a), np.nan)) for m in models}
    ratio = {m: fitted[m] / pred[m] for m in models}
    holds = {m: (_longest_run(a, np.abs(ratio[m] - 1) <= tolerance) if m in _PREDICTIONS else None) for m in models}
    best = tuple(min(models, key=lambda m: rel[m][i]) for i in range(len(a)))
    return ConversionResult(material=material, distribution=distribution, alphas=a, fitted_n=fitted,
                            predicted_n=pred, ratio=ratio, relative_rms=rel, nongrazing_relative_rms=inner,
                            tolerance=float(tolerance),
                            holds=holds, best_model=best)
