"""The transport-aware fit: each material's Phong parameters fitted with Mitsuba's path tracer in the loop.

The caster's fit (phongval.fitting) explains the reference with the caster's transport: one bounce, and K_A for
all interreflection. Whatever that transport gets wrong is absorbed by the fitted K_A, K_D, K_S and n and shows up
as material error. Here the same reference is explained by Mitsuba rendering the scene with each fitted material
replaced by the ``phongval_phong`` plugin (no K_A: the path tracer does the interreflection), so the parameters
found are the material's own best Phong in this scene, under the reference's own light transport.

Method: Levenberg-Marquardt on fixed-seed renders, with finite-difference Jacobians.
- Parameters per material: K_D (r, g, b), K_S (grey) and log10 n, changed in place through ``mi.traverse`` (the
  scene is loaded once). K_D, K_S >= 0; log10 n within LOG10_N_BOUNDS.
- Common random numbers: every render uses one of two fixed seeds, the plugin's importance sampling is frozen at
  the starting values (its ``sampling_n`` and ``sampling_weight``) and Russian roulette is off, so every render at
  a seed traces the same paths and its image is a smooth function of the parameters (a polynomial in K_D and K_S
  through the bounces, smooth in n). Finite differences of it are exact derivatives of one smooth function.
- Two independent seeds A and B. The Jacobian comes from A, the residual from B. A single seed would not do: the
  render's noise grows with the parameters (more light, more variance), so a same-seed least-squares fit lowers
  the parameters to make the render less noisy (measured: the room of tests/test_transport_fit.py's walls come out
  17 standard errors dark). With J from A and r from B, J^T W r = 0 is an unbiased estimating equation, and steps
  are accepted on the cross cost sum w (y - R_A)(y - R_B), whose mean has no render variance in it.
- Objective: over every fitted material's pixels (the caster fit's pixels) and channels, with weights
  1 / (sigma_ref^2 + sigma_render^2 + sigma_model^2), one per material and channel. sigma_ref^2 is the reference's
  noise (phongval.reference.noise) averaged over the material's pixels (weights estimated pixel by pixel from a few batches
  follow the reference's own noise and bias the fit low); sigma_render^2 = sigma_ref^2 spp_ref / spp (the same
  scene has about the same variance per sample); sigma_model^2 is the method-of-moments misfit beyond the noise,
  as the caster's fit has a sigma_model, updated before every step.
- All materials at once: a render with one parameter changed shows its effect on every pixel, interreflection
  included, so one Jacobian column costs one render whether the materials are fitted one at a time or together;
  together, the coupling between materials is in the steps and in the errors. An iteration is 5 renders per
  material (4 while a K_S is 0, where n does nothing) and 2 per trial step. An LM step holds a parameter its step
  pushes through a bound at the bound (active set). The iterations stop when no parameter moved by more than
  tolerance_se of its standard error.
- Standard errors: the sandwich (J^T W J)^-1 J^T W diag(r^2) W J (J^T W J)^-1 of the last Jacobian and the
  residual at B, so the reference's noise, the render's and the misfit all count as they are. seed_shift records,
  in standard errors, how far the same-seed fit (J and r from A) would be from the two-seed one.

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

from ..errors import InputError, PhongvalError
from ..reference.image import DEFAULT_MAX_DEPTH, Reference
from ..reference.mitsuba_scene import mitsuba_scene_and_sensor
from ..reference.noise import noise_variance
from ..reference.phong_bsdf import PLUGIN_NAME, export_fitted_xml, lobe_weights, register
from ..scene.model import PhongParams
from ..scene.reader import load_scene
from .fit import FitResult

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
    independent second seed (see the notes above); max_iterations : LM iterations at most."""
    spp: int = 16
    seed: int = 1_000_003
    check_seed: int = 2_000_003
    max_iterations: int = 20
    tolerance_se: float = 1.0  # converged when no parameter moved by more than this many standard errors in a step
    variant: str | None = None  # None: as phongval's references choose (llvm_ad_rgb where it runs)

    def __post_init__(self):
        for name in ("spp", "max_iterations"):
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
    stderr}, and the LM steps taken."""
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
    and seconds used, iterations, whether they converged, and the settings."""
    materials: dict
    skipped: dict
    renders: int
    seconds: float
    iterations: int
    converged: bool
    settings: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"method": "Levenberg-Marquardt on fixed-seed path-traced renders (common random numbers, frozen "
                          "importance sampling, no Russian roulette), forward-difference Jacobians at one seed and "
                          "residuals at an independent one, every material at once",
                "materials": {n: m.to_dict() for n, m in self.materials.items()}, "not_fitted": self.skipped,
                "renders": self.renders, "seconds": self.seconds, "iterations": self.iterations,
                "converged": self.converged, "settings": self.settings}


# ------------------------------------------------------------------------------------------------------ renderer
class FixedSeedRenderer:
    """The scene in Mitsuba with the given materials as the classic ``phongval_phong`` plugin, rendered by the path
    tracer (Russian roulette off) at a fixed spp; materials' parameters changed in place (mi.traverse). The
    plugin's importance sampling is frozen at the starting values, so a fixed seed traces the same paths whatever
    the parameters. Counts its renders and their seconds."""

    def __init__(self, scene_path: str, start: dict, resolution: tuple[int, int], spp: int, max_depth: int,
                 variant: str, hide_emitters: bool = False):
        from .._mitsuba import mitsuba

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
        from .._mitsuba import mitsuba

        return mitsuba(self.variant)

    def _prefix(self, name: str) -> str:
        for base in (f"{name}.", f"{name}.brdf_0.", f"{name}.bsdf.", f"{name}.bsdf.brdf_0."):
            if base + "k_d.value" in self.params and base + "sampling_n" in self.params:
                return base
        raise PhongvalError(f"transport fit: material {name!r}: no {PLUGIN_NAME} parameters in the Mitsuba scene "
                            f"(expected a key such as {name}.k_d.value)")

    def set(self, name: str, theta: np.ndarray, update: bool = True) -> None:
        """Material `name`'s parameters from theta = (K_D r, g, b, K_S, log10 n); update False defers Mitsuba's
        update to `update()` (several materials at once)."""
        mi, pre = self._mi(), self.prefix[name]
        self.params[pre + "k_d.value"] = mi.Color3f(*(float(x) for x in theta[:3]))
        self.params[pre + "k_s.value"] = mi.Color3f(float(theta[3]))
        self.params[pre + "n"] = mi.Float(float(10.0 ** theta[4]))
        if update:
            self.params.update()

    def update(self) -> None:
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
class _Material:
    """One material's data: its pixels, the reference there and the noise levels of its objective."""
    name: str
    pix: np.ndarray  # flat pixel indices
    y: np.ndarray  # (P * 3,) reference
    noise: np.ndarray  # (P * 3,) reference noise + render noise variance (one level per channel)
    noise_ref: np.ndarray  # (P * 3,) the reference's part of it
    start: np.ndarray  # (5,)
    sigma2: float = 0.0

    def residual(self, img: np.ndarray) -> np.ndarray:
        return self.y - img[self.pix].ravel()

    def update_sigma(self, img: np.ndarray, img2: np.ndarray) -> None:
        """sigma_model^2 by the method of moments: the mean cross product of the two seeds' residuals beyond the
        reference's noise (the renders' noises are independent and drop out)."""
        self.sigma2 = max(0.0, float(np.mean(self.residual(img) * self.residual(img2) - self.noise_ref)))


class _Problem:
    """Every material's parameters as one vector theta (5 per material, in PARAMS order) and the stacked
    residual over every material's pixels, with its weights."""

    def __init__(self, mats: list[_Material]):
        self.mats = mats
        self.theta = np.concatenate([m.start for m in mats])
        self.lam = LM_START
        self.jac = None
        self.active: list = []
        self.se = np.full(self.theta.size, np.nan)
        self.steps = 0

    def weights(self) -> np.ndarray:
        return np.concatenate([1.0 / (m.noise + m.sigma2) for m in self.mats])

    def residual(self, img: np.ndarray) -> np.ndarray:
        return np.concatenate([m.residual(img) for m in self.mats])

    def cross_cost(self, img: np.ndarray, img2: np.ndarray) -> float:
        """sum w (y - R_A)(y - R_B): the two renders' noises are independent, so its mean is the weighted squared
        misfit plus the reference's noise, without the renders' own variance (which shrinks with the parameters:
        a same-seed sum of squares prefers parameters that make the render less noisy, i.e. darker)."""
        return float(np.sum(self.weights() * self.residual(img) * self.residual(img2)))

    def set_all(self, R: "FixedSeedRenderer", theta: np.ndarray) -> None:
        for i, m in enumerate(self.mats):
            R.set(m.name, theta[5 * i:5 * i + 5], update=False)
        R.update()


def _theta0(f: FitResult) -> np.ndarray:
    p = f.params
    ks = float(np.mean(p.k_s)) if p.has_specular else 0.0
    n = p.n if p.has_specular else 1.0
    return np.array([*(float(x) for x in p.k_d), ks, float(np.clip(math.log10(max(n, 1e-12)), *LOG10_N_BOUNDS))])


def _params(theta: np.ndarray) -> PhongParams:
    return PhongParams(k_d=theta[:3], k_s=float(theta[3]), shininess=float(10.0 ** theta[4]))


def _out_of_bounds(j: int, v: float) -> bool:
    return v < 0 if j % 5 < 4 else not LOG10_N_BOUNDS[0] <= v <= LOG10_N_BOUNDS[1]


def _jacobian(R: "FixedSeedRenderer", pb: _Problem, img: np.ndarray, seed: int) -> np.ndarray:
    """Forward differences of every material's pixels in each parameter of every material (one render each: a
    render shows a parameter's effect on all pixels, interreflection included; n skipped while its K_S = 0)."""
    base = pb.residual(img)
    J = np.zeros((base.size, pb.theta.size))
    for j in range(pb.theta.size):
        if j % 5 == 4 and pb.theta[j - 1] <= 0:
            continue
        h = FD_LOG10_N if j % 5 == 4 else max(FD_RELATIVE * pb.theta[j], FD_FLOOR)
        if j % 5 == 4 and pb.theta[j] + h > LOG10_N_BOUNDS[1]:
            h = -h
        t = pb.theta.copy()
        t[j] += h
        pb.set_all(R, t)
        J[:, j] = (base - pb.residual(R.render(seed))) / h
    pb.set_all(R, pb.theta)
    return J


def _solve(J: np.ndarray, r: np.ndarray, w: np.ndarray, theta: np.ndarray, lam: float) -> tuple[np.ndarray, list]:
    """The bounded LM step from theta: (new theta, active parameters). A parameter the step pushes through its
    bound is held at the bound and the step solved again without it; a K_S held at 0 holds its n too."""
    fixed = {j for j in range(theta.size) if not np.any(J[:, j])}
    theta = theta.copy()
    new = theta
    for _ in range(theta.size + 1):
        act = [j for j in range(theta.size) if j not in fixed]
        if not act:
            return theta, act
        Jw = J[:, act] * w[:, None]
        A = Jw.T @ J[:, act]
        d = np.linalg.solve(A + lam * np.diag(np.diag(A)) + 1e-12 * np.eye(len(act)), Jw.T @ r)
        new = theta.copy()
        new[act] += d
        hit = {j for j in act if _out_of_bounds(j, new[j])}
        if not hit:
            return new, act
        for j in hit:
            theta[j] = max(theta[j], 0.0) if j % 5 < 4 else float(np.clip(theta[j], *LOG10_N_BOUNDS))
            if j % 5 < 4 and new[j] < 0:
                theta[j] = 0.0
        fixed |= hit | {j + 1 for j in hit if j % 5 == 3}
    return theta, [j for j in range(theta.size) if j not in fixed]


def _stderr(J: np.ndarray, w: np.ndarray, r: np.ndarray, act: list) -> np.ndarray:
    """Standard errors of the active parameters (NaN for the others) by the sandwich A^-1 (J^T W diag(r^2) W J)
    A^-1, A = J^T W J, r the residual at the optimum: whatever the residual holds (the reference's noise, the
    render's, the model's misfit) is counted as it is, not as the weights assume it."""
    se = np.full(J.shape[1], np.nan)
    if act:
        Jw = J[:, act] * w[:, None]
        Ai = np.linalg.pinv(Jw.T @ J[:, act])
        Jr = Jw * r[:, None]
        se[act] = np.sqrt(np.clip(np.diag(Ai @ (Jr.T @ Jr) @ Ai), 0.0, None))
    return se


def _lm_step(R: "FixedSeedRenderer", pb: _Problem, img: np.ndarray, img2: np.ndarray, seeds: tuple[int, int]
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One accepted LM step of all materials at once: the Jacobian by forward differences at the first seed, the
    residual from the second (independent of the Jacobian's noise, so J^T W r = 0 is an unbiased estimating
    equation), and trial renders at both seeds until the cross cost falls or the damping gives up. Returns (the
    new images at the two seeds, the parameter change)."""
    pb.jac = _jacobian(R, pb, img, seeds[0])
    w = pb.weights()
    r = pb.residual(img2)
    cost = pb.cross_cost(img, img2)
    for _ in range(LM_TRIES):
        new, act = _solve(pb.jac, r, w, pb.theta, pb.lam)
        pb.set_all(R, new)
        trial, trial2 = R.render(seeds[0]), R.render(seeds[1])
        if pb.cross_cost(trial, trial2) < cost:
            pb.lam = max(pb.lam * LM_SHRINK, 1e-9)
            change, pb.theta, pb.active = new - pb.theta, new, act
            pb.steps += 1
            pb.se = _stderr(pb.jac, w, pb.residual(trial2), act)
            return trial, trial2, change
        pb.lam *= LM_GROW
    pb.set_all(R, pb.theta)  # no step lowers the objective: the parameters stay where they are
    pb.active = [j for j in range(pb.theta.size) if np.any(pb.jac[:, j])]
    pb.se = _stderr(pb.jac, w, r, pb.active)
    return img, img2, np.zeros(pb.theta.size)


def _gauss_newton_optimum(pb: _Problem, img: np.ndarray) -> np.ndarray:
    """The Gauss-Newton optimum from pb.theta for image `img` (pb.jac held fixed), active parameters only."""
    w, act = pb.weights(), pb.active
    out = pb.theta.copy()
    if act:
        Jw = pb.jac[:, act] * w[:, None]
        out[act] += np.linalg.lstsq(Jw.T @ pb.jac[:, act], Jw.T @ pb.residual(img), rcond=None)[0]
    return out


def _results(pb: _Problem, img: np.ndarray, img2: np.ndarray) -> dict:
    shift = _gauss_newton_optimum(pb, img) - _gauss_newton_optimum(pb, img2)  # same-seed fit minus cross-seed
    out = {}
    for i, m in enumerate(pb.mats):
        sl = slice(5 * i, 5 * i + 5)
        t, se, sh = pb.theta[sl], pb.se[sl], shift[sl]
        values = {p: float(v) for p, v in zip(PARAMS, t)}
        values["n"] = float(10.0 ** t[4])
        stderr = {p: (float(e) if np.isfinite(e) else None) for p, e in zip(PARAMS, se)}
        stderr["n"] = None if stderr["log10_n"] is None else float(values["n"] * math.log(10) * stderr["log10_n"])
        w = 1.0 / (m.noise + m.sigma2)
        out[m.name] = MaterialTransportFit(
            material=m.name, values=values, stderr=stderr,
            at_bound=tuple(p for j, p in enumerate(PARAMS) if 5 * i + j not in pb.active),
            start={p: float(v) for p, v in zip(PARAMS, m.start)}, sigma_model=math.sqrt(m.sigma2),
            reduced_chi2=float(np.mean(w * m.residual(img) * m.residual(img2))),
            seed_shift={p: (float(sh[j] / se[j]) if np.isfinite(se[j]) and se[j] > 0 else None)
                        for j, p in enumerate(PARAMS)}, steps=pb.steps)
    return out


def _materials(ref: Reference, fits: dict, spp: int) -> list[_Material]:
    spp_ref = float(ref.meta.get("spp") or spp)
    noise = noise_variance(ref.mean, ref.variance).reshape(-1, 3)
    out = []
    for name, f in fits.items():
        pix = np.asarray(f.extra["pixel_index"])
        # one noise level per channel (the mean over the material's pixels): weights estimated pixel by pixel from
        # a few batches are correlated with the reference's own noise and bias the fit low (path-tracing noise is
        # skewed: a low batch mean comes with a low batch variance)
        level = np.broadcast_to(noise[pix].mean(axis=0), (len(pix), 3)).ravel()
        out.append(_Material(name=name, pix=pix, y=ref.mean.reshape(-1, 3)[pix].ravel(),
                             noise=level * (1.0 + spp_ref / spp), noise_ref=level.copy(), start=_theta0(f)))
    return out


def transport_fit(scene_path: str, ref: Reference, fits: dict, integrator: str,
                  resolution: tuple[int, int], options: TransportFitOptions = TransportFitOptions(),
                  max_depth: int | None = None, hide_emitters: bool = False, progress=None) -> TransportFit:
    """Fit K_D, K_S and n of every material in `fits` ({name: FitResult}, the caster's fits, which give the
    start and the pixels) to reference `ref` with Mitsuba's path tracer in the loop (see the module's notes).
    resolution : the (width, height) the reference was rendered at; max_depth : the reference's."""
    from .._mitsuba import choose_variant

    t0 = time.perf_counter()
    if integrator != "path":
        return TransportFit({}, {n: f"the reference's integrator is {integrator}, not path: no interreflection "
                                    f"to put in the loop" for n in fits}, 0, 0.0, 0, True)
    skipped = {n: "textured K_D: its parameter is a texture, not three numbers" for n, f in fits.items()
               if "k_d_texture" in f.extra}
    use = {n: f for n, f in fits.items() if n not in skipped}
    if not use:
        return TransportFit({}, skipped, 0, 0.0, 0, True)
    depth = max_depth if max_depth is not None else int(ref.meta.get("max_depth") or DEFAULT_MAX_DEPTH)
    pb = _Problem(_materials(ref, use, options.spp))
    variant = choose_variant(options.variant)
    R = FixedSeedRenderer(scene_path, {m.name: _params(m.start) for m in pb.mats}, resolution, options.spp,
                          depth, variant, hide_emitters)
    seeds = (options.seed, options.check_seed)
    img, img2 = R.render(seeds[0]), R.render(seeds[1])
    converged, iterations = False, 0
    for iterations in range(1, options.max_iterations + 1):
        for m in pb.mats:
            m.update_sigma(img, img2)
        img, img2, change = _lm_step(R, pb, img, img2, seeds)
        if progress:
            progress(iterations, options.max_iterations)
        if not np.any(np.abs(change) > options.tolerance_se * np.nan_to_num(pb.se, nan=0.0)):
            converged = True
            break
    settings = {"spp": options.spp, "seed": options.seed, "check_seed": options.check_seed, "max_depth": depth,
                "rr_depth": depth + 1, "resolution": list(resolution), "variant": variant,
                "max_iterations": options.max_iterations, "tolerance_se": options.tolerance_se}
    return TransportFit(_results(pb, img, img2), skipped, R.renders, time.perf_counter() - t0, iterations, converged,
                        settings)


# ------------------------------------------------------------------------------------------ beside the caster's fit
_CASTER_KEYS = {"k_d.r": ("k_d", 0, "k_d.r"), "k_d.g": ("k_d", 1, "k_d.g"), "k_d.b": ("k_d", 2, "k_d.b"),
                "k_s": ("k_s", 1, "k_s.g"), "log10_n": ("n", None, "log10_n")}


def caster_comparison(f: FitResult, m: MaterialTransportFit) -> dict:
    """The transport-aware optimum beside the caster's, per parameter: {param: {caster, caster_width68 (the
    caster posterior's 68% interval width, None without a posterior), transport, transport_stderr,
    distance_widths ((transport - caster) / caster_width68)}}, and "max_distance_widths" with the parameter it is
    for. The caster's K_S is its green channel (the transport fit's K_S is grey); n is compared as log10 n."""
    out = {}
    post = f.posterior or {}
    for p, (key, ch, pkey) in _CASTER_KEYS.items():
        if key == "n":
            v = f.params.n
            caster = math.log10(v) if v is not None and v > 0 else None
        else:
            caster = float(getattr(f.params, key)[ch])
        ci = post.get(pkey, {}).get("ci68") if isinstance(post.get(pkey), dict) else None
        width = float(ci[1] - ci[0]) if ci is not None and ci[1] > ci[0] else None
        t = m.values[p]
        dist = (t - caster) / width if caster is not None and width else None
        out[p] = {"caster": caster, "caster_width68": width, "transport": t, "transport_stderr": m.stderr[p],
                  "distance_widths": dist}
    known = [(abs(d["distance_widths"]), p) for p, d in out.items() if d["distance_widths"] is not None]
    worst = max(known) if known else (None, None)
    return {"parameters": out, "max_distance_widths": worst[0], "max_distance_param": worst[1]}


def distance_sentence(name: str, comparison: dict) -> str:
    """How far the transport-aware fit is from the caster's, in words."""
    par = comparison["parameters"]
    kd = ", ".join(f"{par[p]['transport']:.3g}" for p in PARAMS[:3])
    kd_c = ", ".join(f"{par[p]['caster']:.3g}" for p in PARAMS[:3])
    ks = par["k_s"]["transport"]
    lobe = (f"K_S = {ks:.3g}, n = {10 ** par['log10_n']['transport']:.3g}" if ks > 0 else "K_S = 0 (no lobe)")
    head = (f"With Mitsuba's transport in the loop, {name}'s own best Phong is K_D = ({kd}), {lobe}, where the "
            f"caster's fit has K_D = ({kd_c})")
    d, p = comparison["max_distance_widths"], comparison["max_distance_param"]
    if d is None:
        return head + "; the caster's fit has no posterior here, so the distance in its 68% widths is not known."
    if d <= 1:
        return head + f": the two are at most {d:.3g} of the caster's 68% widths apart, within its own uncertainty."
    return (head + f": the two are up to {d:.3g} of the caster's 68% widths apart (largest in {p}); that difference "
            f"is light transport the caster's parameters absorbed, seen as material error.")
