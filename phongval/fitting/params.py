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
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError
from ..scene.model import PhongParams
from .model import MODELS

__all__ = ["FittedPhong", "Interval", "CHANNELS"]

CHANNELS = "rgb"
OPTIMUM_KEYS = ("k_a", "k_d", "k_s", "n")  # what every fit.json optimum holds (n is null when left out)


def _rgb(v, where: str) -> np.ndarray:
    try:
        a = np.array(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{where}: expected [r, g, b], got {v!r}") from None
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3 or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise InputError(f"{where}: expected a finite non-negative number or [r, g, b], got {v!r}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Interval:
    """One parameter's posterior: median, 68% and 95% credible intervals (low, high)."""
    median: float
    ci68: tuple[float, float]
    ci95: tuple[float, float]


def _intervals(posterior: dict | None) -> dict[str, Interval]:
    """{parameter name: Interval} of a posterior summary (fit.json's "posterior")."""
    out = {}
    for name, p in (posterior or {}).items():
        if isinstance(p, dict) and {"median", "ci68", "ci95"} <= set(p):
            out[name] = Interval(float(p["median"]), (float(p["ci68"][0]), float(p["ci68"][1])),
                                 (float(p["ci95"][0]), float(p["ci95"][1])))
    return out


@dataclass(frozen=True, eq=False)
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
            a = np.array(getattr(self, name), dtype=np.float64).reshape(-1)
            a = np.repeat(a, 3) if a.size == 1 else a
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.n is not None:
            object.__setattr__(self, "n", float(self.n))
        object.__setattr__(self, "sigma_model", float(self.sigma_model))

    def __eq__(self, other) -> bool:
        """Equal model and values (to_dict); the intervals are a summary of the posterior, not the fit's values."""
        return isinstance(other, FittedPhong) and self.model == other.model and self.to_dict() == other.to_dict()

    __hash__ = None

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

    @classmethod
    def of_fit(cls, model: str, optimum: dict, posterior: dict | None = None) -> "FittedPhong":
        """The fit's own result (phongval.fitting.fit): the optimum's values as they are (a model outside the prior
        box, never chosen, may hold any number), with the posterior's intervals."""
        return cls(model=model, k_a=optimum["k_a"], k_d=optimum["k_d"], k_s=optimum["k_s"], n=optimum["n"],
                   sigma_model=optimum["sigma_model"], intervals=_intervals(posterior))

    def with_intervals(self, posterior: dict | None) -> "FittedPhong":
        """The same parameters with the intervals of `posterior` (a fit's posterior summary)."""
        return replace(self, intervals=_intervals(posterior))

    def to_dict(self) -> dict:
        """fit.json's "optimum": {k_a, k_d, k_s: [r, g, b], n: number or null, sigma_model}."""
        return {"k_a": self.k_a.tolist(), "k_d": self.k_d.tolist(), "k_s": self.k_s.tolist(), "n": self.n,
                "sigma_model": self.sigma_model}

    @classmethod
    def from_dict(cls, optimum: dict, model: str | None = None, posterior: dict | None = None,
                  where: str = "optimum") -> "FittedPhong":
        """Read fit.json's "optimum" (and the material's "posterior", for the intervals) back; a one-line
        InputError naming `where` and the key when one is missing or malformed. model None: the terms the optimum
        holds (K_A, K_D non-zero; S where n is not null)."""
        if not isinstance(optimum, dict):
            raise InputError(f"{where}: expected an object with keys {', '.join(OPTIMUM_KEYS)}")
        lacking = [k for k in OPTIMUM_KEYS if k not in optimum]
        if lacking:
            raise InputError(f"{where}: missing key {lacking[0]!r}; expected {', '.join(OPTIMUM_KEYS)}")
        n = optimum["n"]
        if n is not None and (isinstance(n, bool) or not isinstance(n, (int, float)) or not math.isfinite(n)
                              or n < 0):
            raise InputError(f"{where}.n: expected a finite number >= 0 or null, got {n!r}")
        s = optimum.get("sigma_model", 0.0)
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s):
            raise InputError(f"{where}.sigma_model: expected a finite number, got {s!r}")
        k = {key: _rgb(optimum[key], f"{where}.{key}") for key in ("k_a", "k_d", "k_s")}
        if model is None:
            model = "+".join(t for t, on in (("A", np.any(k["k_a"] > 0)), ("D", np.any(k["k_d"] > 0)),
                                             ("S", n is not None)) if on) or "D"
        if model not in MODELS:
            raise InputError(f"{where}: model {model!r}; expected one of {', '.join(MODELS)}")
        intervals = _intervals(posterior)
        return cls(model=model, **k, n=n, sigma_model=s, intervals=intervals)
