"""The fitted Phong parameters of one material, as one typed, frozen value.

A fit returns `FittedPhong`: per channel K_A, K_D and K_S, the shininess n (None when the chosen model has no
specular term), the model discrepancy sigma_model, the chosen model, and the posterior's intervals of each
parameter. It converts to the caster's `PhongParams` in one way (`to_phong_params`) and to the Mitsuba plugin's in
one way (`to_plugin_params`); fit.json's "optimum" is written from it and read back into it (`to_dict`,
`from_dict`). Nowhere else does a parameter travel under a string key.

Units are the seed's (README, "Conventions and units"): K_D of a Lambertian BRDF of albedo rho is rho/pi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..scene.model import PhongParams
from .model import MODELS

__all__ = ["FittedPhong", "Interval", "CHANNELS"]

CHANNELS = "rgb"
OPTIMUM_KEYS = ("k_a", "k_d", "k_s", "n", "sigma_model")  # fit.json's materials.<name>.optimum


def _rgb(v, where: str) -> np.ndarray:
    try:
        a = np.array(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected [r, g, b], got {v!r}") from None
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise InputError(f"{where}: expected three finite numbers [r, g, b], got {v!r}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Interval:
    """One parameter's posterior: median, 68% and 95% credible intervals (low, high)."""
    median: float
    ci68: tuple[float, float]
    ci95: tuple[float, float]


@dataclass(frozen=True)
class FittedPhong:
    """The fitted Phong parameters of one material.

    model : the chosen terms ("A", "D", "A+D", "D+S", "A+D+S"); k_a, k_d, k_s : (3,) float64 RGB, 0 for a term the
    model does not have; n : the shininess, None without a specular term; sigma_model : the fitted model
    discrepancy (radiance); intervals : {parameter name ("k_d.g", "n", "sigma_model", ...): Interval}, the
    posterior's (empty without a posterior)."""
    model: str
    k_a: np.ndarray
    k_d: np.ndarray
    k_s: np.ndarray
    n: float | None
    sigma_model: float
    intervals: dict[str, Interval] = field(default_factory=dict, compare=False)

    def __post_init__(self):
        for name in ("k_a", "k_d", "k_s"):
            object.__setattr__(self, name, _rgb(getattr(self, name), name))
        if self.n is not None:
            object.__setattr__(self, "n", float(self.n))
        object.__setattr__(self, "sigma_model", float(self.sigma_model))

    @property
    def has_specular(self) -> bool:
        return self.n is not None

    def value(self, name: str) -> float | None:
        """A scalar parameter by its posterior name: "k_d.g" (a K and a channel), "n" or "sigma_model"; None for n
        without a specular term."""
        if name in ("n", "sigma_model"):
            return getattr(self, name)
        term, _, channel = name.partition(".")
        if term not in ("k_a", "k_d", "k_s") or channel not in CHANNELS or not channel:
            raise KeyError(name)
        return float(getattr(self, term)[CHANNELS.index(channel)])

    def to_phong_params(self, k_e=0.0) -> PhongParams:
        """The caster's parameters of this fit (emission k_e from the scene; shininess 1 and K_S as fitted, 0, when
        the model has no specular term)."""
        return PhongParams(k_e=k_e, k_a=self.k_a, k_d=self.k_d, k_s=self.k_s,
                           shininess=self.n if self.n is not None else 1.0)

    def to_plugin_params(self) -> PhongParams:
        """The parameters of Mitsuba's phongval_phong plugin: K_D, K_S and n; no K_A (a path tracer does the
        interreflection K_A stands for). A material of model A (lit by the ambient alone: a constant sky, which
        Mitsuba lights the scene with as a light source) gets K_D = K_A, the Lambertian K_A I_AL is under that sky."""
        return PhongParams(k_d=self.k_a if self.model == "A" else self.k_d,
                           k_s=self.k_s if self.n is not None else 0.0,
                           shininess=self.n if self.n is not None else 1.0)

    def to_dict(self) -> dict:
        """fit.json's "optimum": {k_a, k_d, k_s: [r, g, b], n: number or null, sigma_model}."""
        return {"k_a": self.k_a.tolist(), "k_d": self.k_d.tolist(), "k_s": self.k_s.tolist(), "n": self.n,
                "sigma_model": self.sigma_model}

    @classmethod
    def from_dict(cls, optimum: dict, model: str, posterior: dict | None = None,
                  where: str = "optimum") -> "FittedPhong":
        """Read fit.json's "optimum" (and the material's "posterior", for the intervals) back; a one-line
        InputError naming `where` and the key when one is missing or malformed."""
        if not isinstance(optimum, dict):
            raise InputError(f"{where}: expected an object with keys {', '.join(OPTIMUM_KEYS)}")
        lacking = [k for k in OPTIMUM_KEYS if k not in optimum]
        if lacking:
            raise InputError(f"{where}: missing key {lacking[0]!r}; expected {', '.join(OPTIMUM_KEYS)}")
        if model not in MODELS:
            raise InputError(f"{where}: model {model!r}; expected one of {', '.join(MODELS)}")
        n = optimum["n"]
        if n is not None and not (isinstance(n, (int, float)) and math.isfinite(n) and n >= 0):
            raise InputError(f"{where}.n: expected a finite number >= 0 or null, got {n!r}")
        s = optimum["sigma_model"]
        if not (isinstance(s, (int, float)) and math.isfinite(s)):
            raise InputError(f"{where}.sigma_model: expected a finite number, got {s!r}")
        intervals = {}
        for name, p in (posterior or {}).items():
            if isinstance(p, dict) and {"median", "ci68", "ci95"} <= set(p):
                intervals[name] = Interval(float(p["median"]), tuple(map(float, p["ci68"])),
                                           tuple(map(float, p["ci95"])))
        return cls(model=model, k_a=_rgb(optimum["k_a"], f"{where}.k_a"), k_d=_rgb(optimum["k_d"], f"{where}.k_d"),
                   k_s=_rgb(optimum["k_s"], f"{where}.k_s"), n=n, sigma_model=s, intervals=intervals)
