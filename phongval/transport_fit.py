"""The transport-aware fit: each material's Phong parameters fitted with Mitsuba's path tracer in the loop.

The caster's fit (phongval.fitting) explains the reference with the caster's transport: one bounce, and K_A for
all interreflection. Whatever that transport gets wrong is absorbed by the fitted K_A, K_D, K_S and n and shows up
as material error. Here the same reference is explained by Mitsuba rendering the scene with each fitted material
replaced by the ``phongval_phong`` plugin (no K_A: the path tracer does the interreflection), so the parameters
found are the material's own best Phong in this scene, under the reference's own light transport.

Method: Levenberg-Marquardt on fixed-seed renders, with finite-difference Jacobians.
- Parameters per material: K_D (r, g, b), K_S (grey) and log10 n, changed in place through ``mi.traverse`` (the
  scene is loaded once). K_D, K_S >= 0; log10 n within LOG10_N_BOUNDS.
- Common random numbers: every render of the fit uses the same seed, the plugin's importance sampling is frozen at
  the starting values (its ``sampling_n`` and ``sampling_weight``) and Russian roulette is off, so every render
  traces the same paths and the image is a smooth function of the parameters (a polynomial in K_D and K_S through
  the bounces, smooth in n). Finite differences of it are then exact derivatives of one smooth objective.
- Objective of material m: sum over its pixels (the caster fit's pixels) and channels of
  (reference - render)^2 / (sigma_ref^2 + sigma_render^2 + sigma_model^2), one weight per channel. sigma_ref^2 is
  the reference's noise (phongval.noise) averaged over the material's pixels (weights estimated pixel by pixel from
  a few batches follow the reference's own noise and bias the fit low); sigma_render^2 = sigma_ref^2 spp_ref / spp (the fit's renders have spp samples where the
  reference has spp_ref; the same scene has about the same variance per sample); sigma_model^2 is the
  method-of-moments misfit left at the current parameters, the residual's mean square beyond the noise, as the
  caster's fit has a sigma_model. It is updated once per sweep.
- Materials one at a time (Gauss-Seidel sweeps): for material m, forward differences give the 5 Jacobian columns
  over m's pixels (5 renders), an LM step with an active set for the bounds (K_S at 0 makes n irrelevant) is tried
  (1 render) and accepted when it lowers m's objective, else the damping grows and it is tried again. The sweeps
  stop when no parameter of any material moved by more than its standard error.
- Standard errors: the sandwich (J^T W J)^-1 J^T W diag(r^2) W J (J^T W J)^-1 of the last Jacobian and residual
  (per material; the coupling between materials through interreflection is left out of the errors, not out of the
  fit), so the reference's noise, the fixed-seed render's and the misfit all count as they are. The render noise
  is also measured: one more render at the optimum with a second, independent seed gives each material's
  Gauss-Newton optimum under that seed; the seed-to-seed shift in standard errors is recorded as a check of them.

Only the ``path`` integrator is supported (with ``direct`` the caster's transport is Mitsuba's, up to area-light
quadrature), and textured K_D is left out (its parameter is a texture, not three numbers).
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError, PhongvalError
from .fitting import FitResult
from .mitsuba_phong import PLUGIN_NAME, export_fitted_xml, lobe_weights, register
from .noise import noise_variance
from .reference import DEFAULT_MAX_DEPTH, Reference, mitsuba_scene_and_sensor
from .scene import PhongParams, load_scene

__all__ = ["TransportFitOptions", "MaterialTransportFit", "TransportFit", "FixedSeedRenderer", "transport_fit",
           "PARAMS", "caster_comparison", "distance_sentence"]

PARAMS = ("k_d.r", "k_d.g", "k_d.b", "k_s", "log10_n")
LOG10_N_BOUNDS = (-1.0, 4.0)  # n from 0.1 to 1e4: the range the plugin's sampling passes the chi-square test
FD_RELATIVE = 0.05  # forward-difference step of K_D and K_S, relative to the value ...
FD_FLOOR = 0.005  # ... and at least this
FD_LOG10_N = 0.02  # step of log10 n
SAMPLING_WEIGHT_BOUNDS = (0.1, 0.9)  # the frozen lobe probability: both strategies keep some samples
LM_START, LM_GROW, LM_SHRINK, LM_TRIES = 1e-3, 10.0, 0.3, 6


@dataclass(frozen=True)
class TransportFitOptions:
    """spp : samples per pixel of every render of the fit; seed, check_seed : the fixed seed of the fit and the
    independent one of the noise check; max_sweeps : Gauss-Seidel sweeps over the materials at most."""
    spp: int = 16
    seed: int = 1_000_003
    check_seed: int = 2_000_003
    max_sweeps: int = 8
    variant: str = "llvm_ad_rgb"

    def __post_init__(self):
        for name in ("spp", "max_sweeps"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise InputError(f"TransportFitOptions.{name}: expected a positive integer, got {v!r}")
        if self.seed == self.check_seed:
            raise InputError("TransportFitOptions.check_seed: expected a seed other than seed (the noise check "
                             "needs an independent render)")


@dataclass(frozen=True)
class MaterialTransportFit:
    """One material's transport-aware optimum: values {param: value} (PARAMS, and "n"), stderr {param: standard
    error or None where not identified}, at_bound (params held at a bound), sigma_model, the objective's chi^2 per
    pixel-channel, the start (the caster's fit), seed_shift {param: (optimum under check_seed - optimum) /
    stderr}, sweeps and steps taken."""
    material: str
    values: dict
    stderr: dict
    at_bound: tuple
    start: dict
    sigma_model: float
    reduced_chi2: float
    seed_shift: dict
    steps: int

    def to_dict(self) -> dict:
        return {"optimum": {"k_d": [self.values[p] for p in PARAMS[:3]], "k_s": self.values["k_s"],
                            "n": self.values["n"]},
                "values": self.values, "stderr": self.stderr, "at_bound": list(self.at_bound), "start": self.start,
                "sigma_model": self.sigma_model, "reduced_chi2": self.reduced_chi2, "seed_shift": self.seed_shift,
                "steps": self.steps}


@dataclass(frozen=True)
class TransportFit:
    """The transport-aware fit of a scene: materials {name: MaterialTransportFit}, skipped {name: why}, renders
    and seconds used, sweeps, whether the sweeps converged, and the settings."""
    materials: dict
    skipped: dict
    renders: int
    seconds: float
    sweeps: int
    converged: bool
    settings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"method": "Levenberg-Marquardt on fixed-seed path-traced renders (common random numbers, frozen "
                          "importance sampling, no Russian roulette), forward-difference Jacobians, materials one "
                          "at a time in sweeps",
                "materials": {n: m.to_dict() for n, m in self.materials.items()}, "not_fitted": self.skipped,
                "renders": self.renders, "seconds": self.seconds, "sweeps": self.sweeps,
                "converged": self.converged, "settings": self.settings}


# ------------------------------------------------------------------------------------------------------ renderer
class FixedSeedRenderer:
    """The scene in Mitsuba with the given materials as the classic ``phongval_phong`` plugin, rendered by the path
    tracer (Russian roulette off) at a fixed spp; materials' parameters changed in place (mi.traverse). The
    plugin's importance sampling is frozen at the starting values, so a fixed seed traces the same paths whatever
    the parameters. Counts its renders and their seconds."""

    def __init__(self, scene_path: str, start: dict, resolution: tuple[int, int], spp: int, max_depth: int,
                 variant: str, hide_emitters: bool = False):
        from ._mitsuba import mitsuba

        self.variant = variant
        self.spp = int(spp)
        with tempfile.TemporaryDirectory(prefix="phongval-transport-") as d:
            xml = export_fitted_xml(scene_path, start, os.path.join(d, "transport.xml"))
            scene = load_scene(xml, resolution=resolution)  # phongval's reader sets its own variant: set ours after
            self.mi = mi = mitsuba(variant)
            register(variant)
            self.ms, self.sensor = mitsuba_scene_and_sensor(mi, scene, spp)
        self.integrator = mi.load_dict({"type": "path", "max_depth": int(max_depth), "rr_depth": int(max_depth) + 1,
                                        "hide_emitters": bool(hide_emitters)})
        self.params = mi.traverse(self.ms)
        self.prefix = {name: self._prefix(name) for name in start}
        for name, p in start.items():
            kd, ks = float(np.mean(p.k_d)), float(np.mean(p.k_s))
            w_d, w_s = lobe_weights(kd, ks, p.shininess, "classic")
            w = w_s / (w_d + w_s) if w_d + w_s > 0 else 0.5
            n_s = np.clip(p.shininess, 10 ** LOG10_N_BOUNDS[0], 10 ** LOG10_N_BOUNDS[1])
            self.params[self.prefix[name] + "sampling_n"] = mi.Float(float(n_s))
            self.params[self.prefix[name] + "sampling_weight"] = mi.Float(float(np.clip(w, *SAMPLING_WEIGHT_BOUNDS)))
        self.params.update()
        self.renders, self.seconds = 0, 0.0

    def _mi(self):
        """Mitsuba with this renderer's variant set (other stages may have set theirs in between)."""
        from ._mitsuba import mitsuba

        return mitsuba(self.variant)

    def _prefix(self, name: str) -> str:
        for base in (f"{name}.", f"{name}.brdf_0.", f"{name}.bsdf.", f"{name}.bsdf.brdf_0."):
            if base + "k_d.value" in self.params and base + "sampling_n" in self.params:
                return base
        raise PhongvalError(f"transport fit: material {name!r}: no {PLUGIN_NAME} parameters in the Mitsuba scene "
                            f"(expected a key such as {name}.k_d.value)")

    def set(self, name: str, theta: np.ndarray) -> None:
        """Material `name`'s parameters from theta = (K_D r, g, b, K_S, log10 n)."""
        mi, pre = self._mi(), self.prefix[name]
        self.params[pre + "k_d.value"] = mi.Color3f(*(float(x) for x in theta[:3]))
        self.params[pre + "k_s.value"] = mi.Color3f(float(theta[3]))
        self.params[pre + "n"] = mi.Float(float(10.0 ** theta[4]))
        self.params.update()

    def render(self, seed: int) -> np.ndarray:
        """(H * W, 3) float64 image at `seed`."""
        t = time.perf_counter()
        img = self._mi().render(self.ms, sensor=self.sensor, integrator=self.integrator, spp=self.spp, seed=int(seed))
        out = np.array(img, dtype=np.float64)[..., :3].reshape(-1, 3)
        self.renders += 1
        self.seconds += time.perf_counter() - t
        return out


# ------------------------------------------------------------------------------------------------------ the fit
@dataclass
class _State:
    """One material's part of the fit while it runs."""
    name: str
    pix: np.ndarray  # flat pixel indices
    y: np.ndarray  # (P * 3,) reference
    noise: np.ndarray  # (P * 3,) reference noise + render noise variance
    theta: np.ndarray  # (5,)
    start: np.ndarray
    sigma2: float = 0.0
    lam: float = LM_START
    jac: np.ndarray | None = None
    active: list = field(default_factory=list)
    se: np.ndarray | None = None
    steps: int = 0

    def weights(self) -> np.ndarray:
        return 1.0 / (self.noise + self.sigma2)

    def residual(self, img: np.ndarray) -> np.ndarray:
        return self.y - img[self.pix].ravel()

    def update_sigma(self, img: np.ndarray) -> None:
        r = self.residual(img)
        self.sigma2 = max(0.0, float(np.mean(r * r - self.noise)))


def _theta0(f: FitResult) -> np.ndarray:
    o = f.optimum
    has_s = o.get("n") is not None
    ks = float(np.mean(o["k_s"])) if has_s else 0.0
    n = float(o["n"]) if has_s else 1.0
    return np.array([*(float(x) for x in o["k_d"]), ks, float(np.clip(math.log10(max(n, 1e-12)), *LOG10_N_BOUNDS))])


def _params(theta: np.ndarray) -> PhongParams:
    return PhongParams(k_d=theta[:3], k_s=float(theta[3]), shininess=float(10.0 ** theta[4]))


def _clip(theta: np.ndarray) -> np.ndarray:
    out = theta.copy()
    out[:4] = np.maximum(out[:4], 0.0)
    out[4] = np.clip(out[4], *LOG10_N_BOUNDS)
    return out


def _jacobian(R: FixedSeedRenderer, st: _State, img: np.ndarray, seed: int) -> np.ndarray:
    """Forward differences of the material's pixels in each parameter (one render each; n skipped while K_S = 0,
    where it does nothing)."""
    J = np.zeros((st.y.size, 5))
    for j in range(5):
        if j == 4 and st.theta[3] <= 0:
            continue
        h = FD_LOG10_N if j == 4 else max(FD_RELATIVE * st.theta[j], FD_FLOOR)
        if j == 4 and st.theta[4] + h > LOG10_N_BOUNDS[1]:
            h = -h
        t = st.theta.copy()
        t[j] += h
        R.set(st.name, t)
        J[:, j] = (R.render(seed)[st.pix].ravel() - img[st.pix].ravel()) / h
    R.set(st.name, st.theta)
    return J


def _solve(J: np.ndarray, r: np.ndarray, w: np.ndarray, theta: np.ndarray, lam: float) -> tuple[np.ndarray, list]:
    """The bounded LM step from theta: (new theta, active parameters). A parameter the step pushes through its
    bound is held there and the step solved again without it; K_S held at 0 holds n too."""
    fixed = {j for j in range(5) if not np.any(J[:, j])}
    for _ in range(6):
        act = [j for j in range(5) if j not in fixed]
        Jw = J[:, act] * w[:, None]
        A = Jw.T @ J[:, act]
        d = np.linalg.solve(A + lam * np.diag(np.diag(A)) + 1e-12 * np.eye(len(act)), Jw.T @ r)
        new = theta.copy()
        new[act] += d
        hit = {j for j in act if (j < 4 and new[j] < 0) or (j == 4 and not LOG10_N_BOUNDS[0] <= new[4] <=
                                                             LOG10_N_BOUNDS[1])}
        if not hit:
            return new, act
        fixed |= hit | ({4} if 3 in hit else set())
        for j in hit:
            theta = theta.copy()
            theta[j] = np.clip(theta[j], 0.0, None) if j < 4 else np.clip(theta[j], *LOG10_N_BOUNDS)
    return _clip(new), act


def _stderr(J: np.ndarray, w: np.ndarray, r: np.ndarray, act: list) -> np.ndarray:
    """Standard errors of the active parameters (NaN for the others) by the sandwich A^-1 (J^T W diag(r^2) W J)
    A^-1, A = J^T W J, r the residual at the optimum: whatever the residual holds (the reference's noise, the
    fixed-seed render's, the model's misfit) is counted as it is, not as the weights assume it."""
    se = np.full(5, np.nan)
    if act:
        Jw = J[:, act] * w[:, None]
        Ai = np.linalg.pinv(Jw.T @ J[:, act])
        Jr = Jw * r[:, None]
        se[act] = np.sqrt(np.clip(np.diag(Ai @ (Jr.T @ Jr) @ Ai), 0.0, None))
    return se


def _lm_step(R: FixedSeedRenderer, st: _State, img: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One accepted LM step of one material (its Jacobian, then trial renders until the objective falls or the
    damping gives up): (the new image, the parameter change)."""
    st.jac = _jacobian(R, st, img, seed)
    w = st.weights()
    r = st.residual(img)
    cost = float(np.sum(w * r * r))
    for _ in range(LM_TRIES):
        new, act = _solve(st.jac, r, w, st.theta, st.lam)
        R.set(st.name, new)
        trial = R.render(seed)
        rt = st.residual(trial)
        if float(np.sum(w * rt * rt)) < cost:
            st.lam = max(st.lam * LM_SHRINK, 1e-9)
            change, st.theta, st.active = new - st.theta, new, act
            st.steps += 1
            st.se = _stderr(st.jac, w, rt, act)
            return trial, change
        st.lam *= LM_GROW
    R.set(st.name, st.theta)  # no step lowers the objective: the material stays where it is
    st.active = [j for j in range(5) if np.any(st.jac[:, j])]
    st.se = _stderr(st.jac, w, r, st.active)
    return img, np.zeros(5)


def _gauss_newton_optimum(st: _State, img: np.ndarray) -> np.ndarray:
    """The Gauss-Newton optimum from st.theta for image `img` (st.jac held fixed), active parameters only."""
    w, act = st.weights(), st.active
    out = st.theta.copy()
    if act:
        Jw = st.jac[:, act] * w[:, None]
        out[act] += np.linalg.lstsq(Jw.T @ st.jac[:, act], Jw.T @ st.residual(img), rcond=None)[0]
    return out


def _result(st: _State, img: np.ndarray, img2: np.ndarray) -> MaterialTransportFit:
    t = st.theta
    se = st.se if st.se is not None else np.full(5, np.nan)
    shift = _gauss_newton_optimum(st, img2) - _gauss_newton_optimum(st, img)
    names = PARAMS
    values = {p: float(v) for p, v in zip(names, t)}
    values["n"] = float(10.0 ** t[4])
    stderr = {p: (float(e) if np.isfinite(e) else None) for p, e in zip(names, se)}
    stderr["n"] = None if stderr["log10_n"] is None else float(values["n"] * math.log(10) * stderr["log10_n"])
    r = st.residual(img)
    chi = float(np.mean(r * r * st.weights()))
    return MaterialTransportFit(
        material=st.name, values=values, stderr=stderr,
        at_bound=tuple(p for j, p in enumerate(names) if j not in st.active),
        start={p: float(v) for p, v in zip(names, st.start)}, sigma_model=math.sqrt(st.sigma2), reduced_chi2=chi,
        seed_shift={p: (float(shift[j] / se[j]) if np.isfinite(se[j]) and se[j] > 0 else None)
                    for j, p in enumerate(names)}, steps=st.steps)


def transport_fit(scene_path: str, ref: Reference, fits: dict, integrator: str,
                  resolution: tuple[int, int], options: TransportFitOptions = TransportFitOptions(),
                  max_depth: int | None = None, hide_emitters: bool = False, progress=None) -> TransportFit:
    """Fit K_D, K_S and n of every material in `fits` ({name: FitResult}, the caster's fits, which give the
    start and the pixels) to reference `ref` with Mitsuba's path tracer in the loop (see the module's notes).
    resolution : the (width, height) the reference was rendered at; max_depth : the reference's."""
    t0 = time.perf_counter()
    skipped = {}
    if integrator != "path":
        return TransportFit({}, {n: f"the reference's integrator is {integrator}, not path: no interreflection "
                                    f"to put in the loop" for n in fits}, 0, 0.0, 0, True)
    use = {}
    for name, f in fits.items():
        if "k_d_texture" in f.extra:
            skipped[name] = "textured K_D: its parameter is a texture, not three numbers"
        else:
            use[name] = f
    if not use:
        return TransportFit({}, skipped, 0, 0.0, 0, True)
    spp_ref = float(ref.meta.get("spp") or options.spp)
    depth = max_depth if max_depth is not None else int(ref.meta.get("max_depth") or DEFAULT_MAX_DEPTH)
    noise = noise_variance(ref.mean, ref.variance).reshape(-1, 3)
    states = {}
    for name, f in use.items():
        pix = np.asarray(f.extra["pixel_index"])
        th = _theta0(f)
        # one noise level per channel (the mean over the material's pixels): weights estimated pixel by pixel from
        # a few batches are correlated with the reference's own noise and bias the fit low (path-tracing noise is
        # skewed: a low batch mean comes with a low batch variance)
        level = np.broadcast_to(noise[pix].mean(axis=0) * (1.0 + spp_ref / options.spp), (len(pix), 3))
        states[name] = _State(name=name, pix=pix, y=ref.mean.reshape(-1, 3)[pix].ravel(), noise=level.ravel().copy(),
                              theta=th, start=th.copy())
    R = FixedSeedRenderer(scene_path, {n: _params(st.theta) for n, st in states.items()}, resolution, options.spp,
                          depth, options.variant, hide_emitters)
    img = R.render(options.seed)
    converged, sweeps = False, 0
    for sweeps in range(1, options.max_sweeps + 1):
        moved = False
        for st in states.values():
            st.update_sigma(img)
            img, change = _lm_step(R, st, img, options.seed)
            moved |= bool(np.any(np.abs(change) > np.nan_to_num(st.se, nan=0.0)))
        if progress:
            progress(sweeps, options.max_sweeps)
        if not moved:
            converged = True
            break
    img2 = R.render(options.check_seed)
    out = {n: _result(st, img, img2) for n, st in states.items()}
    settings = {"spp": options.spp, "seed": options.seed, "check_seed": options.check_seed, "max_depth": depth,
                "rr_depth": depth + 1, "resolution": list(resolution), "variant": options.variant,
                "max_sweeps": options.max_sweeps}
    return TransportFit(out, skipped, R.renders, time.perf_counter() - t0, sweeps, converged, settings)
