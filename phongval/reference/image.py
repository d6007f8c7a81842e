"""A reference: the mean radiance of B independent batches (different seeds) and the per-pixel variance of that mean."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from ..errors import PhongvalError

INTEGRATORS = ("path", "direct")


DEFAULT_MAX_DEPTH = 8


def default_integrator(scene_integrator: str | None) -> str:
    """The integrator a reference uses unless told: the scene's own when it is path or direct, else path."""
    return scene_integrator if scene_integrator in INTEGRATORS else "path"


@dataclass(frozen=True)
class Reference:
    """A Mitsuba reference: mean (H, W, 3) and variance of the mean (H, W, 3), float64, and its metadata.
    nonfinite (H, W) bool marks pixels whose mean or variance is NaN or Inf: such a reference is never fitted."""
    mean: np.ndarray
    variance: np.ndarray
    meta: dict = field(default_factory=dict)

    @property
    def nonfinite(self) -> np.ndarray:
        return ~(np.all(np.isfinite(self.mean), axis=-1) & np.all(np.isfinite(self.variance), axis=-1))

    def check_finite(self, where: str) -> None:
        bad = self.nonfinite
        if bad.any():
            ys, xs = np.nonzero(bad)
            raise PhongvalError(f"{where}: {int(bad.sum())} pixels are NaN or Inf (first at x={xs[0]}, y={ys[0]}); "
                                f"a reference with non-finite pixels is not used")


def combine_references(parts: list[Reference]) -> Reference:
    """Independent references of one scene (other seeds, any spp each) as one: the spp-weighted mean, and the
    variance of that mean, sum of (spp_i / N)^2 times each part's variance of its own mean (the parts share no
    samples). Metadata: the first part's, with the total spp and batches, a key over the parts' keys, the summed
    render time, and `parts` listing each part's key, spp, batches and seed."""
    if not parts:
        raise ValueError("combine_references: no references")
    spp = np.array([float(r.meta["spp"]) for r in parts])
    total = float(spp.sum())
    mean = sum((n / total) * r.mean for n, r in zip(spp, parts))
    var = sum((n / total) ** 2 * r.variance for n, r in zip(spp, parts))
    first = parts[0].meta
    meta = {**first, "spp": int(total), "batches": int(sum(r.meta["batches"] for r in parts)),
            "key": request_key({"combined": [r.meta["key"] for r in parts]}),
            "render_seconds": float(sum(r.meta.get("render_seconds", 0.0) for r in parts
                                        if r.meta.get("cache") != "hit")),
            "parts": [{k: r.meta.get(k) for k in ("key", "spp", "batches", "seed", "cache")} for r in parts]}
    return Reference(mean=mean, variance=var, meta=meta)


def request_key(request: dict) -> str:
    """The cache key of a reference request (every setting it depends on): 32 hex digits of SHA-256."""
    return hashlib.sha256(json.dumps(request, sort_keys=True).encode()).hexdigest()[:32]
