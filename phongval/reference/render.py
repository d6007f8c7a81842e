"""Rendering a reference in Mitsuba 3, in batches, made to correspond with the ray caster pixel for pixel.

The integrator is `path` (max_depth configurable) or phongval's own `direct` (phongval.reference.direct); the
sampler is `independent` at the requested spp, one seed per batch (`batch_seed`: a hash of the reference's seed and
the batch, so that references of different seeds share no batch). Each finished batch is cached, so an interrupted
render resumes where it stopped."""

from __future__ import annotations

import math
import time
import zlib

import numpy as np

from .._mitsuba import choose_variant, mitsuba
from ..errors import InputError
from ..scene.files import file_digest
from ..scene.model import Scene
from .cache import ReferenceCache
from .direct import register_direct
from .image import DEFAULT_MAX_DEPTH, INTEGRATORS, Reference, request_key
from .mitsuba_scene import load_mitsuba_scene, scene_overrides, sensor_dict

REFERENCE_FORMAT = 2  # bump when the stored layout or the rendering recipe changes (2: batch_seed)


def batch_seed(seed: int, batch: int) -> int:
    """Mitsuba's seed for batch `batch` of a reference rendered with `seed`: CRC-32 of both, a 32-bit value. With
    seed + batch (format 1) the batches of --seed 1 were those of --seed 0 shifted by one, and --spp auto's parts
    (seeds 8 apart) those of other seeds: references meant to be independent shared most of their samples."""
    return zlib.crc32(f"{int(seed)}:{int(batch)}".encode())


def _versions() -> dict:
    import drjit
    import mitsuba

    return {"mitsuba": mitsuba.__version__, "drjit": drjit.__version__}


def reference_request(scene: Scene, integrator: str, spp: int, batches: int, seed: int, max_depth: int, variant: str,
             hide_emitters: bool = False) -> dict:
    cam = scene.camera
    return {"format": REFERENCE_FORMAT, "scene_digest": file_digest(scene.source_files), "integrator": integrator,
            "max_depth": max_depth if integrator == "path" else None, "spp": spp, "batches": batches, "seed": seed,
            "parameters": [list(kv) for kv in scene.parameters], "hide_emitters": hide_emitters,
            "resolution": [cam.width, cam.height], "film": [cam.full_width, cam.full_height],
            "crop_offset": list(cam.crop_offset), "variant": variant, **_versions()}


def batch_key(key: str, batch: int) -> str:
    """The cache key of batch `batch` (0-based) of the reference whose request has key `key`."""
    return request_key({"reference": key, "batch": int(batch)})


def _render_batches(mi, ms, sensor, integ, per_batch: int, batches: int, seed: int, key: str, batch_keys: list,
                    cache, progress) -> tuple[np.ndarray, np.ndarray, int]:
    """(sum, sum of squares, batches taken from the cache) of the batch images, (H, W, 3) float64 each.

    Each finished batch is cached on its own (atomically, keyed by the request and the batch index), so an
    interrupted render resumes from the batches it had finished. Mitsuba's float32 image is stored exactly, so a
    resumed reference equals an uninterrupted one bit for bit. The batches are dropped once combined."""
    total = sq = None
    cached = 0
    for b in range(batches):
        img = cache.get_batch(batch_keys[b]) if cache is not None else None
        if img is None:
            img = np.array(mi.render(ms, sensor=sensor, integrator=integ, spp=per_batch, seed=batch_seed(seed, b)),
                           dtype=np.float64)[..., :3]
            if cache is not None:
                cache.put_batch(batch_keys[b], img, {"key": batch_keys[b], "reference": key, "batch": b,
                                                     "seed": batch_seed(seed, b), "spp": per_batch})
        else:
            cached += 1
        total = img if total is None else total + img
        sq = img * img if sq is None else sq + img * img
        if progress:
            progress(b + 1, batches)
    return total, sq, cached


def render_reference(scene: Scene, integrator: str = "direct", spp: int = 64, batches: int = 8, seed: int = 0,
                     max_depth: int | None = None, variant: str | None = None, cache: "ReferenceCache | None" = None,
                     progress=None) -> Reference:
    """Render (or take from `cache`) the Mitsuba reference of `scene`: `batches` independent renders of
    ceil(spp / batches) samples per pixel each, seeded by `batch_seed`; mean and variance of the mean.
    Each finished batch is cached until the combined reference is stored, so an interrupted render resumes."""
    if integrator not in INTEGRATORS:
        raise InputError(f"--integrator: expected one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    if spp < 1:
        raise InputError(f"--spp: expected a positive number of samples per pixel, got {spp}")
    if batches < 2:
        raise InputError(f"--batches: expected at least 2 batches (the noise estimate needs them), got {batches}")
    if max_depth is None:
        own_path = "path" in (scene.integrator, scene.integrator_params.get("nested"))
        max_depth = int(scene.integrator_params.get("max_depth", DEFAULT_MAX_DEPTH)) if own_path else DEFAULT_MAX_DEPTH
    if max_depth < -1:
        raise InputError(f"--max-depth: expected -1 (unbounded, Mitsuba's default) or a depth >= 0, got {max_depth}")
    hide = bool(scene.integrator_params.get("hide_emitters", False))
    variant = choose_variant(variant)
    per_batch = math.ceil(spp / batches)
    request = reference_request(scene, integrator, per_batch * batches, batches, seed, max_depth, variant, hide)
    key = request_key(request)
    batch_keys = [batch_key(key, b) for b in range(batches)]
    if cache is not None:
        hit = cache.get(key)
        if hit is not None:
            cache.drop_batches(batch_keys)  # left by a run stopped after the put
            return hit
    mi = mitsuba(variant)
    ms = load_mitsuba_scene(mi, scene)
    overrides = scene_overrides(ms, integrator, per_batch * batches)
    if integrator == "direct":
        register_direct(mi)
        integ = mi.load_dict({"type": "phongval_direct", "hide_emitters": hide})
    else:
        integ = mi.load_dict({"type": "path", "max_depth": int(max_depth), "hide_emitters": hide})
    sensor = mi.load_dict(sensor_dict(mi, scene, {"type": "independent", "sample_count": per_batch}))
    t0 = time.perf_counter()
    total, sq, cached = _render_batches(mi, ms, sensor, integ, per_batch, batches, seed, key, batch_keys, cache,
                                        progress)
    elapsed = time.perf_counter() - t0
    mean = total / batches
    # unbiased sample variance of the batch means, divided by B: the variance of the overall mean
    var = np.maximum(sq - batches * mean * mean, 0.0) / (batches - 1) / batches
    meta = {**request, "key": key, "render_seconds": elapsed, "overrides": overrides,
            "spp_per_batch": per_batch, "batches_cached": cached, "scene": scene.path}
    ref = Reference(mean=mean, variance=var, meta=meta)
    if cache is not None:
        cache.put(key, ref)
        cache.drop_batches(batch_keys)
    return ref
