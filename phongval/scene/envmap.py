"""Environment emitters (Mitsuba's `envmap`): the map as Mitsuba holds it, its lookup for rays that miss, a
deterministic quadrature of N directional lights for the seed's sum over lights (the measured lighting error of
that quadrature is phongval.analysis.lighting).

Mitsuba 3.9.1's envmap (src/emitters/envmap.cpp, checked against `emitter.eval` to float32 rounding in
tests/test_envmap.py) keeps the lat-long RGB bitmap in `mi.traverse(emitter)['data']`, shape (H, W + 2, 3): the W
real columns are stored at 1..W and columns 0 and W + 1 are a periodic halo. A world direction d is taken to the
map's frame by the inverse of `to_world`, v = to_world^-1 d, and

    u = atan2(v_x, -v_z) / (2 pi)  (wrapped into [0, 1)),   t = acos(v_y) / pi  (clipped to [0, 1]),

so row 0 is the +Y pole and the direction of (u, t) is (sin phi sin theta, cos theta, -cos phi sin theta) with
phi = 2 pi u, theta = pi t. The radiance is `scale` times the bilinear interpolation of the texels at
x = u W - 1/2 (texel-centred, periodic in phi) and y = t (H - 1) (the first and last rows lie on the poles).

So the map Mitsuba renders with is a continuous function, bilinear on (H - 1) x W cells whose corners are texel
centres. Its integrals over a cell are taken in closed form (the solid angle weight is sin theta dtheta dphi), which
makes the quadrature's total power equal to the map's integral to float64 rounding.

Quadrature: median cut (Debevec 2005) over those cells, with the luminance of each cell's power as the energy: the
region holding the most energy is split along its longer angular side (the phi side measured at its widest
latitude) at the cell boundary nearest half its energy, until there are N regions. Each region becomes one
directional light in the direction of its radiance-weighted centroid, normalize(int L_lum w dw). Two weightings of
its irradiance (QUADRATURE_WEIGHTINGS):
- ``power``: int L dw over the region (Debevec's; the lights' total equals the map's integral exactly);
- ``moment``: d . int L w dw per channel, the projection of the region's first moment: the irradiance of a diffuse
  surface that sees the whole region above its horizon is then exact, where ``power`` overestimates it by the
  factor int L dw / |int L w dw| (1 + about (angular size)^2 / 24).
benchmarks/bench_envmap.py measured both against Mitsuba on a sun-and-sky map: at N >= 64 they agree within the
reference's noise (lighting error 0.9% at N = 64, 0.5% at 128), ``moment`` is far better at N <= 8 and ``power``
at N = 16 to 32. ``moment`` is the default because it is exact where the analytic cases say it must be, and N = 64
(DEFAULT_ENV_LIGHTS) is the knee of that curve.

The caster does not shade with the centroids, though: one fixed direction per region biases every pixel alike
where a region straddles the point's horizon or is partly hidden (K_D of a diffuse sphere under that sky read
3.7-6.7% high at N = 64). Each region carries ENV_SAMPLES directions drawn by the map's own luminance
(`region_samples`: a cell by its power, a point in it by the bilinear luminance times sin theta, each with the
estimate L / pdf), and each caster sample takes one of them, a pixel's k x k samples a run of consecutive ones
(phongval.caster.lights.table_index), shadow ray included: an unbiased quadrature whose error falls as the
samples grow and averages out over pixels (the same sphere: K_D within 0.35% of rho/pi; tests/test_envmap.py).
The centroids and irradiances remain each light's direction and strength for whatever reads the light as one.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..errors import InputError, SceneError

__all__ = [
    "EnvironmentMap", "EnvQuadrature", "read_envmap", "median_cut", "cell_power", "env_lookup",
    "miss_radiance", "QUADRATURE_WEIGHTINGS", "DEFAULT_ENV_LIGHTS", "DEFAULT_WEIGHTING", "LUMINANCE",
    "region_samples", "ENV_SAMPLES",
]

DEFAULT_ENV_LIGHTS = 64  # the knee of the measured error-against-N curve (benchmarks/bench_envmap.py (a))
QUADRATURE_WEIGHTINGS = ("moment", "power")
DEFAULT_WEIGHTING = "moment"
LUMINANCE = np.array([0.212671, 0.715160, 0.072169])  # Mitsuba's luminance() of linear sRGB
_ROTATION_TOLERANCE = 1e-5  # to_world is float32 in Mitsuba: an orthonormal 3x3 to ~1e-7
_GAUSS_NODES = 8  # Gauss-Legendre nodes per cell side for the first moments: error ~ (cell angle)^16


# -------------------------------------------------------------------------------------------------- the map
@dataclass(frozen=True)
class EnvironmentMap:
    """An `envmap` emitter as Mitsuba evaluates it.

    data : ndarray, shape (H, W, 3), float64: the lat-long texels (linear RGB) without Mitsuba's halo columns,
    before `scale`; row 0 is the +Y pole of the map's frame. scale : Mitsuba's `scale`. to_world : ndarray,
    shape (4, 4), float64 (a rotation, checked when read)."""
    name: str
    data: np.ndarray
    scale: float
    to_world: np.ndarray

    @property
    def from_world(self) -> np.ndarray:
        """(3, 3) float64: world directions to the map's frame (Mitsuba applies to_world's inverse)."""
        return np.ascontiguousarray(np.linalg.inv(self.to_world)[:3, :3])

    @property
    def scaled(self) -> np.ndarray:
        """(H, W, 3) float64 C-contiguous: scale x data, what the lookup kernels read."""
        return np.ascontiguousarray(self.data * self.scale)

    def radiance(self, directions: np.ndarray) -> np.ndarray:
        """Mitsuba's `eval` for rays travelling along `directions` (N, 3) float64 (world, unit): (N, 3) float64."""
        d = np.ascontiguousarray(np.asarray(directions, np.float64).reshape(-1, 3))
        out = np.empty((len(d), 3))
        _lookup_many(self.scaled, self.from_world, d, out)
        return out


@nb.njit(cache=True, inline="always")
def env_lookup(data, inv, dx, dy, dz):
    """Radiance (r, g, b) seen along the world direction (dx, dy, dz): data (H, W, 3) scaled texels, inv (3, 3)
    world -> map. Mitsuba's lat-long mapping and bilinear filter (see the module docstring)."""
    vx = inv[0, 0] * dx + inv[0, 1] * dy + inv[0, 2] * dz
    vy = inv[1, 0] * dx + inv[1, 1] * dy + inv[1, 2] * dz
    vz = inv[2, 0] * dx + inv[2, 1] * dy + inv[2, 2] * dz
    H = data.shape[0]
    W = data.shape[1]
    u = math.atan2(vx, -vz) * (0.5 / math.pi)
    u -= math.floor(u)
    t = math.acos(min(max(vy, -1.0), 1.0)) / math.pi
    x = u * W - 0.5
    y = min(max(t, 0.0), 1.0) * (H - 1)
    xf = math.floor(x)
    yf = math.floor(y)
    fx = x - xf
    fy = y - yf
    x0 = np.int64(xf) % W
    x1 = (x0 + 1) % W
    y0 = min(np.int64(yf), H - 1)
    y1 = min(y0 + 1, H - 1)
    w00 = (1.0 - fx) * (1.0 - fy)
    w10 = fx * (1.0 - fy)
    w01 = (1.0 - fx) * fy
    w11 = fx * fy
    r = w00 * data[y0, x0, 0] + w10 * data[y0, x1, 0] + w01 * data[y1, x0, 0] + w11 * data[y1, x1, 0]
    g = w00 * data[y0, x0, 1] + w10 * data[y0, x1, 1] + w01 * data[y1, x0, 1] + w11 * data[y1, x1, 1]
    b = w00 * data[y0, x0, 2] + w10 * data[y0, x1, 2] + w01 * data[y1, x0, 2] + w11 * data[y1, x1, 2]
    return r, g, b


@nb.njit(parallel=True, cache=True)
def _lookup_many(data, inv, d, out):
    for ii in nb.prange(d.shape[0]):
        i = np.int64(ii)
        out[i, 0], out[i, 1], out[i, 2] = env_lookup(data, inv, d[i, 0], d[i, 1], d[i, 2])


def miss_radiance(ambient: np.ndarray, environment: "EnvironmentMap | None", directions: np.ndarray) -> np.ndarray:
    """The radiance a camera ray that hits nothing shows, (N, 3) float64, for rays along `directions` (N, 3):
    the constant emitter's L = I_AL / pi plus the environment map's value (as Mitsuba's direct and path
    integrators add `scene.environment().eval`)."""
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    out = np.empty((len(d), 3))
    out[:] = np.asarray(ambient, np.float64) / math.pi
    if environment is not None and len(d):
        out += environment.radiance(d)
    return out


def read_envmap(params, name: str, where: str) -> EnvironmentMap:
    """The EnvironmentMap of a Mitsuba envmap emitter from its `mi.traverse` parameters (an rgb variant).
    where : the scene file, for error messages."""
    data = np.array(params["data"], dtype=np.float64)
    if data.ndim != 3 or data.shape[2] != 3 or data.shape[1] < 3 or data.shape[0] < 2:
        raise SceneError(f"{where}: emitter {name!r} (envmap): data has shape {data.shape}; expected (H >= 2, "
                         f"W + 2, 3) RGB texels")
    t = params["to_world"]
    to_world = np.array(t.matrix if hasattr(t, "matrix") else t, dtype=np.float64).reshape(4, 4)
    rot = to_world[:3, :3]
    if np.abs(rot.T @ rot - np.eye(3)).max() > _ROTATION_TOLERANCE:
        raise SceneError(f"{where}: emitter {name!r} (envmap): to_world has a scale or shear; expected a rotation")
    scale = float(params["scale"])
    if not math.isfinite(scale) or scale < 0 or not np.all(np.isfinite(data)) or np.any(data < 0):
        raise SceneError(f"{where}: emitter {name!r} (envmap): expected finite non-negative texels and scale")
    data = np.ascontiguousarray(data[:, 1:-1])  # drop the periodic halo (columns 0 and W + 1)
    data.setflags(write=False)
    to_world.setflags(write=False)
    return EnvironmentMap(name=name, data=data, scale=scale, to_world=to_world)


# ---------------------------------------------------------------------------------------------- cell integrals
def _cell_geometry(H: int, W: int):
    """Cell edges: theta0 (H-1,), dtheta, phi0 (W,), dphi. Cell (j, i) spans rows j..j+1 and texel centres
    i..i+1 (mod W), i.e. phi in [2 pi (i + 1/2) / W, 2 pi (i + 3/2) / W]."""
    dth = math.pi / (H - 1)
    dph = 2 * math.pi / W
    return np.arange(H - 1) * dth, dth, (np.arange(W) + 0.5) * dph, dph


def _theta_weights(H: int) -> tuple[np.ndarray, np.ndarray]:
    """int_0^1 w_b(t) sin(theta0 + dtheta t) dtheta dt for w_0 = 1 - t, w_1 = t, in closed form: (2, H-1)."""
    th0, dth, _, _ = _cell_geometry(H, 2)
    th1 = th0 + dth
    i0 = np.cos(th0) - np.cos(th1)                     # int sin
    i1 = -np.cos(th1) + (np.sin(th1) - np.sin(th0)) / dth  # int t sin
    return i0 - i1, i1


def _corners(L: np.ndarray):
    """The four corner texels of every cell, each (H-1, W, ...): L00 = (j, i), L10 = (j, i+1), L01 = (j+1, i),
    L11 = (j+1, i+1), columns periodic."""
    nxt = np.roll(L, -1, axis=1)
    return L[:-1], nxt[:-1], L[1:], nxt[1:]


def cell_power(env: EnvironmentMap) -> np.ndarray:
    """int L dw over every cell, shape (H-1, W, 3) float64, in closed form (bilinear L times sin theta)."""
    H, W, _ = env.data.shape
    _, _, _, dph = _cell_geometry(H, W)
    t0, t1 = _theta_weights(H)
    L00, L10, L01, L11 = _corners(env.data)
    # int over phi of (1 - s) and s is dphi / 2 each
    return env.scale * 0.5 * dph * ((L00 + L10) * t0[:, None, None] + (L01 + L11) * t1[:, None, None])


def _moment_tables(H: int, W: int):
    """1-D Gauss-Legendre integrals of the linear weights against the direction's factors:
    phi: (sin, cos, 1) x (w_0, w_1) per column, each (2, W); theta: (sin^2, sin cos) x (w_0, w_1), each (2, H-1)."""
    x, wq = np.polynomial.legendre.leggauss(_GAUSS_NODES)
    s = 0.5 * (x + 1)
    wq = 0.5 * wq
    th0, dth, ph0, dph = _cell_geometry(H, W)
    th = th0[:, None] + dth * s[None, :]
    ph = ph0[:, None] + dph * s[None, :]
    lin = np.stack([1 - s, s])  # (2, nodes)
    f = lambda vals, d: np.einsum("an,kn,n->ak", lin, vals, wq) * d  # noqa: E731
    return (f(np.sin(ph), dph), f(np.cos(ph), dph), f(np.ones_like(ph), dph),
            f(np.sin(th) ** 2, dth), f(np.sin(th) * np.cos(th), dth))


def _region_moment(L: np.ndarray, tables, region) -> np.ndarray:
    """int L_c w dw over the cells rows r0..r1, cols c0..c1 (map frame): (3 channels, 3 components)."""
    r0, r1, c0, c1 = region
    S, C, U, T2, TC = tables
    corners = _corners(L)
    out = np.zeros((3, 3))
    for (a, b), Lab in zip(((0, 0), (1, 0), (0, 1), (1, 1)), corners):
        blk = Lab[r0:r1, c0:c1]
        out[:, 0] += np.einsum("jic,i,j->c", blk, S[a, c0:c1], T2[b, r0:r1])
        out[:, 1] += np.einsum("jic,i,j->c", blk, U[a, c0:c1], TC[b, r0:r1])
        out[:, 2] -= np.einsum("jic,i,j->c", blk, C[a, c0:c1], T2[b, r0:r1])
    return out


# ------------------------------------------------------------------------------------------------ median cut
@dataclass(frozen=True)
class EnvQuadrature:
    """N directional lights standing for an environment map.

    directions : (N, 3) float64 world unit vectors towards each light (L; a DirectionalLight's `direction` is -L);
    irradiance : (N, 3) float64 (W/m^2 at normal incidence); power : (N, 3) float64 int L dw of each region;
    solid_angle : (N,) float64; regions : (N, 4) int64 cell ranges (row0, row1, col0, col1), half-open;
    weighting : one of QUADRATURE_WEIGHTINGS."""
    directions: np.ndarray
    irradiance: np.ndarray
    power: np.ndarray
    solid_angle: np.ndarray
    regions: np.ndarray
    weighting: str


def _split(energy_sat: np.ndarray, sin_max_row: np.ndarray, region, dth: float, dph: float):
    """Split a region at the cell boundary nearest half its energy, along its longer angular side.
    Returns the two regions, or None for a single cell."""
    r0, r1, c0, c1 = region
    rows, cols = r1 - r0, c1 - c0
    if rows * cols <= 1:
        return None
    width = cols * dph * float(sin_max_row[r0:r1].max())
    height = rows * dth
    S = energy_sat
    if (width >= height and cols > 1) or rows == 1:
        cum = (S[r1, c0 + 1:c1 + 1] - S[r0, c0 + 1:c1 + 1]) - (S[r1, c0] - S[r0, c0])  # energy of cols c0..c
        k = int(np.argmin(np.abs(cum[:-1] - 0.5 * cum[-1]))) + 1 if cum[-1] > 0 else cols // 2
        return (r0, r1, c0, c0 + k), (r0, r1, c0 + k, c1)
    cum = (S[r0 + 1:r1 + 1, c1] - S[r0 + 1:r1 + 1, c0]) - (S[r0, c1] - S[r0, c0])
    k = int(np.argmin(np.abs(cum[:-1] - 0.5 * cum[-1]))) + 1 if cum[-1] > 0 else rows // 2
    return (r0, r0 + k, c0, c1), (r0 + k, r1, c0, c1)


def median_cut(env: EnvironmentMap, n: int, weighting: str = DEFAULT_WEIGHTING) -> EnvQuadrature:
    """A deterministic quadrature of `n` directional lights for `env` (see the module docstring)."""
    if weighting not in QUADRATURE_WEIGHTINGS:
        raise InputError(f"environment weighting: expected one of {', '.join(QUADRATURE_WEIGHTINGS)}, "
                         f"got {weighting!r}")
    H, W, _ = env.data.shape
    cells = (H - 1) * W
    if not isinstance(n, (int, np.integer)) or n < 1 or n > cells:
        raise InputError(f"--env-lights: expected an integer from 1 to {cells} (the cells of the {W}x{H} map "
                         f"{env.name!r}), got {n!r}")
    _, dth, _, dph = _cell_geometry(H, W)
    power = cell_power(env)
    energy = power @ LUMINANCE
    sat = np.zeros((H, W + 1))
    sat[1:, 1:] = np.cumsum(np.cumsum(energy, axis=0), axis=1)
    edges = np.arange(H) * dth
    sin_max_row = np.maximum(np.sin(edges[:-1]), np.sin(edges[1:]))
    sin_max_row = np.where((edges[:-1] <= math.pi / 2) & (edges[1:] >= math.pi / 2), 1.0, sin_max_row)

    def region_energy(r):
        r0, r1, c0, c1 = r
        return float(sat[r1, c1] - sat[r0, c1] - sat[r1, c0] + sat[r0, c0])

    # max-heap on (energy, cells); the counter keeps the order deterministic on ties
    heap = [(-region_energy((0, H - 1, 0, W)), -cells, 0, (0, H - 1, 0, W))]
    final: list = []
    counter = 1
    while heap and len(heap) + len(final) < n:
        _, _, _, reg = heapq.heappop(heap)
        parts = _split(sat, sin_max_row, reg, dth, dph)
        if parts is None:
            final.append(reg)
            continue
        for p in parts:
            heapq.heappush(heap, (-region_energy(p), -(p[1] - p[0]) * (p[3] - p[2]), counter, p))
            counter += 1
    regions = sorted(final + [h[3] for h in heap])

    tables = _moment_tables(H, W)
    rot = env.to_world[:3, :3]
    th0, _, ph0, _ = _cell_geometry(H, W)
    dirs = np.empty((len(regions), 3))
    irr = np.empty((len(regions), 3))
    pw = np.empty((len(regions), 3))
    omega = np.empty(len(regions))
    for k, (r0, r1, c0, c1) in enumerate(regions):
        pw[k] = power[r0:r1, c0:c1].sum(axis=(0, 1))
        m = env.scale * _region_moment(env.data, tables, (r0, r1, c0, c1))  # (channel, xyz), map frame
        omega[k] = (c1 - c0) * dph * (math.cos(th0[r0]) - math.cos(th0[r0] + (r1 - r0) * dth))
        lum = LUMINANCE @ m
        norm = float(np.linalg.norm(lum))
        if norm > 0:
            d = lum / norm
        else:  # a black region (or a closed one whose moment vanishes): its geometric centre
            th = th0[r0] + 0.5 * (r1 - r0) * dth
            ph = ph0[c0] + 0.5 * (c1 - c0) * dph
            d = np.array([math.sin(ph) * math.sin(th), math.cos(th), -math.cos(ph) * math.sin(th)])
        irr[k] = pw[k] if weighting == "power" else np.maximum(m @ d, 0.0)
        w = rot @ d
        dirs[k] = w / np.linalg.norm(w)
    for a in (dirs, irr, pw, omega):
        a.setflags(write=False)
    return EnvQuadrature(directions=dirs, irradiance=irr, power=pw, solid_angle=omega,
                         regions=np.array(regions, np.int64).reshape(-1, 4), weighting=weighting)


# ------------------------------------------------------------------------------------------ region samples
ENV_SAMPLES = 256  # directions per median-cut region; each caster sample takes one, a pixel's k x k a run of them
THETA_BINS = 32  # sub-rows of a cell on which its theta marginal is tabulated (region_samples)


def _van_der_corput(k: int) -> np.ndarray:
    """A permutation of range(k) in the order of the base-2 radical inverse of 0, 1, 2, ...: any run of
    consecutive entries of the reordered list is spread over [0, k)."""
    bits = max(1, (k - 1).bit_length())
    rev = np.array([int(f"{i:0{bits}b}"[::-1], 2) for i in range(1 << bits)])
    return rev[rev < k]


def _linear_inverse(A: np.ndarray, B: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x in [0, 1] with int_0^x (A (1 - y) + B y) dy = u (A + B) / 2: inverse CDF of the linear density from A to
    B (both >= 0, not both 0)."""
    diff = A - B
    root = np.sqrt(np.maximum(A * A * (1 - u) + B * B * u, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.where(np.abs(diff) > 1e-9 * (A + B), (A - root) / np.where(diff == 0, 1.0, diff), u)
    return np.clip(x, 0.0, 1.0)


def region_samples(env: EnvironmentMap, quad: EnvQuadrature, k: int = ENV_SAMPLES, seed: int = 0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(directions, irradiance), each (N, k, 3): per median-cut region of `quad`, k world directions towards the
    map drawn by the map's own luminance: a cell with probability proportional to the luminance of its power
    (`cell_power`), stratified over the region (the j-th at [(j + U) / k] of its CDF), then a point of the cell
    with density close to the bilinear luminance Mitsuba interpolates there times sin theta (theta from its
    marginal tabulated on THETA_BINS sub-rows, phi by the inverse CDF of the linear density along that row); put
    in van der Corput order. Each carries the estimate L(w) / p(w), p the solid-angle
    density it was drawn with, so that for any integrand g over the region the mean over the k of estimate x g(w)
    is an unbiased estimate of int L g dw; its luminance varies only with sin theta across a cell. It is the
    caster's per-sample quadrature of the map, whose error falls as the samples grow and, being unbiased,
    averages out over pixels, where one fixed direction per region (the centroid, EnvQuadrature.directions)
    biases every pixel alike (a sky region straddling a point's horizon: K_D 4-7% high under
    benchmarks/bench_envmap.py's sky with 64 fixed directions)."""
    H, W, _ = env.data.shape
    th0, dth, ph0, dph = _cell_geometry(H, W)
    energy = cell_power(env) @ LUMINANCE
    lum = env.scale * (env.data @ LUMINANCE)  # (H, W): each texel's luminance, as Mitsuba scales it
    rot = env.to_world[:3, :3]
    rng = np.random.default_rng(seed)
    order = _van_der_corput(k)
    n = len(quad.regions)
    dirs = np.repeat(quad.directions[:, None, :], k, axis=1)  # a black region keeps its centroid, with nothing
    irr = np.zeros((n, k, 3))
    for r, (r0, r1, c0, c1) in enumerate(quad.regions):
        e = energy[r0:r1, c0:c1].reshape(-1)
        total = float(e.sum())
        if not total > 0:
            continue
        cdf = np.cumsum(e) / total
        u = (np.arange(k) + rng.random(k)) / k
        cell = np.minimum(np.searchsorted(cdf, u, side="right"), len(e) - 1)
        jj, ii = np.divmod(cell, c1 - c0)
        row, col = jj + r0, ii + c0
        a, b = lum[row, col], lum[row, (col + 1) % W]  # the corners as _corners takes them
        c, d = lum[row + 1, col], lum[row + 1, (col + 1) % W]
        # theta by the cell's marginal (A (1 - t) + B t) sin(theta0 + t dtheta), A and B the rows' luminance (over
        # phi), tabulated on THETA_BINS sub-rows and drawn piecewise constant: the estimate's ratio of the true
        # marginal to the drawn one stays near 1, at the poles too; then phi by the bilinear luminance along that
        # row, exactly: q(s, t) = q_t(t) f(s, t) / ((left + right) / 2)
        mid = (np.arange(THETA_BINS) + 0.5) / THETA_BINS
        m = (((a + b)[:, None] * (1 - mid) + (c + d)[:, None] * mid)
             * np.sin(th0[row][:, None] + dth * mid[None, :]))  # (k, THETA_BINS)
        cum = np.cumsum(m, axis=1)
        ub = rng.random(k) * cum[:, -1]
        sub = np.minimum((cum < ub[:, None]).sum(axis=1), THETA_BINS - 1)
        t = (sub + rng.random(k)) / THETA_BINS
        q_t = m[np.arange(k), sub] * THETA_BINS / cum[:, -1]
        left, right = a * (1 - t) + c * t, b * (1 - t) + d * t
        sx = _linear_inverse(left, right, rng.random(k))
        f = left * (1 - sx) + right * sx  # the bilinear luminance at the point
        theta, phi = th0[row] + t * dth, ph0[col] + sx * dph
        st = np.sin(theta)
        w = np.stack([np.sin(phi) * st, np.cos(theta), -np.cos(phi) * st], 1) @ rot.T
        w /= np.linalg.norm(w, axis=1, keepdims=True)
        # p(w) = (P_cell / P_region) q(s, t) / (sin theta dtheta dphi), q = q_t f / ((left + right) / 2)
        p_cell = e[cell] / total
        with np.errstate(invalid="ignore", divide="ignore"):
            q = q_t * f / (0.5 * (left + right))
            est = env.radiance(w) * np.where(q > 0, st * dth * dph / (q * p_cell), 0.0)[:, None]
        dirs[r], irr[r] = w[order], est[order]
    return dirs, irr


# ------------------------------------------------------------------------------------------- lighting error
