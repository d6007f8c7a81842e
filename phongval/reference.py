"""Physical references from Mitsuba 3, made to correspond with the ray caster pixel for pixel.

A reference is the mean of B independent batches (different seeds) and the per-pixel variance of that mean. What
correspondence needs is forced, and every change to the scene's own settings is recorded as an override:
- the sensor is replaced by one built from phongval's Camera (same to_world, x_fov, clip planes, film size and crop)
  with a box reconstruction filter (pixels independent: a pixel is the box integral over its area) and the
  `independent` sampler at the requested spp and seed;
- the integrator is `path` (max_depth configurable) or phongval's own `direct`: one shadow ray to every point, spot
  and directional light per sample (no random choice of emitter, so delta lights add no noise), area and
  environment emitters sampled, emission of visible emitters added.
References are cached, content-addressed by the bytes of the scene and every file it references and by every
setting; entries are written atomically and checked when read.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ._mitsuba import choose_variant, clean_mitsuba_message, isolated_file_resolver, mitsuba
from .errors import InputError, PhongvalError
from .scene.model import Scene
from .scene.files import file_digest
from .scene.instances import group_shapes

__all__ = ["Reference", "ReferenceCache", "render_reference", "combine_references", "render_aov", "Correspondence",
           "check_correspondence",
           "INTEGRATORS", "default_integrator", "default_cache_dir", "load_reference", "save_reference", "REFERENCE_FORMAT",
           "batch_key", "mitsuba_scene_and_sensor"]

INTEGRATORS = ("path", "direct")
REFERENCE_FORMAT = 1  # bump when the stored layout or the rendering recipe changes
DEFAULT_MAX_DEPTH = 8


def default_integrator(scene_integrator: str | None) -> str:
    """The integrator a reference uses unless told: the scene's own when it is path or direct, else path."""
    return scene_integrator if scene_integrator in INTEGRATORS else "path"


def default_cache_dir() -> str:
    """$PHONGVAL_CACHE, else $XDG_CACHE_HOME/phongval, else ~/.cache/phongval."""
    if os.environ.get("PHONGVAL_CACHE"):
        return os.environ["PHONGVAL_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "phongval")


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


# --------------------------------------------------------------------------------------------- Mitsuba side
_REGISTERED: set[str] = set()


def _register_direct(mi):
    """Register phongval's deterministic direct-lighting integrator for the current variant."""
    if mi.variant() in _REGISTERED:
        return
    import drjit as dr

    class PhongvalDirect(mi.SamplingIntegrator):
        """Direct lighting with shadows: every emitter is sampled once per camera sample (delta lights exactly,
        area and environment emitters by one light sample each), plus emission seen by the camera."""

        def __init__(self, props=None):
            props = props if props is not None else mi.Properties()
            super().__init__(props)
            self.hide = bool(props.get("hide_emitters", False))  # as Mitsuba's own integrators: no visible emission

        def sample(self, scene, sampler, ray, medium=None, active=True):
            si = scene.ray_intersect(ray, active)
            valid = si.is_valid()
            result = mi.Spectrum(0.0)
            env = scene.environment()
            if env is not None and not self.hide:
                miss = valid == False  # noqa: E712 (`~` of scalar variants' Python bool is an int, -1 or -2)
                result += dr.select(miss, env.eval(si, miss), 0.0)
            hit_emitter = si.emitter(scene, valid) if not self.hide else None
            if hit_emitter is not None:  # scalar variants give None where the surface emits nothing
                result += dr.select(valid, hit_emitter.eval(si, valid), 0.0)
            if isinstance(valid, bool) and not valid:  # scalar variants: no BSDF to evaluate on a miss
                return result, valid, []
            bsdf = si.bsdf(ray)
            ctx = mi.BSDFContext()
            for em in scene.emitters():
                ds, weight = em.sample_direction(si, sampler.next_2d(valid), valid)
                ok = valid & (ds.pdf > 0)
                vis = ~scene.ray_test(si.spawn_ray_to(ds.p), ok)
                f = bsdf.eval(ctx, si, si.to_local(ds.d), ok)
                result += dr.select(ok & vis, f * weight, 0.0)
            return result, valid, []

    mi.register_integrator("phongval_direct", lambda props: PhongvalDirect(props))
    _REGISTERED.add(mi.variant())


def _sensor_dict(mi, scene: Scene, sampler: dict) -> dict:
    cam = scene.camera
    film = {"type": "hdrfilm", "width": cam.full_width, "height": cam.full_height, "rfilter": {"type": "box"},
            "pixel_format": "rgb", "component_format": "float32"}
    if (cam.width, cam.height) != (cam.full_width, cam.full_height):
        film.update(crop_offset_x=cam.crop_offset[0], crop_offset_y=cam.crop_offset[1], crop_width=cam.width,
                    crop_height=cam.height)
    return {"type": "perspective", "fov": float(cam.x_fov), "fov_axis": "x",
            "to_world": mi.ScalarTransform4f(np.asarray(cam.to_world, dtype=np.float64)),
            "near_clip": float(cam.near_clip), "far_clip": float(cam.far_clip), "film": film, "sampler": sampler}


def _load_mitsuba_scene(mi, scene: Scene):
    """The Mitsuba scene of `scene`, with the same load-time parameters, its `<path>`s kept out of the resolver."""
    try:
        with isolated_file_resolver(mi):
            return mi.load_file(scene.path, optimize=False, **dict(scene.parameters))
    except Exception as exc:  # noqa: BLE001 - Mitsuba raises RuntimeError for every load failure
        raise InputError(f"{scene.path}: {clean_mitsuba_message(exc)}") from None


def _overrides(ms, integrator: str, spp: int) -> list[str]:
    """What phongval changes relative to the scene's own sensor and integrator, as readable lines."""
    out = []
    sensor = ms.sensors()[0]
    rf = sensor.film().rfilter().class_name()
    if rf != "BoxFilter":
        out.append(f"reconstruction filter {rf} replaced by box (pixels must be independent)")
    sampler = sensor.sampler()
    if sampler.class_name() != "IndependentSampler":
        out.append(f"sampler {sampler.class_name()} replaced by independent")
    if sampler.sample_count() != spp:
        out.append(f"sample count {sampler.sample_count()} replaced by {spp}")
    integ = ms.integrator()
    own = integ.class_name() if integ is not None else "none"
    want = {"path": "PathIntegrator", "direct": "phongval_direct"}[integrator]
    if own != want:
        out.append(f"integrator {own} replaced by {integrator if integrator == 'path' else 'phongval direct'}")
    return out


def _versions() -> dict:
    import drjit
    import mitsuba

    return {"mitsuba": mitsuba.__version__, "drjit": drjit.__version__}


def _request(scene: Scene, integrator: str, spp: int, batches: int, seed: int, max_depth: int, variant: str,
             hide_emitters: bool = False) -> dict:
    cam = scene.camera
    return {"format": REFERENCE_FORMAT, "scene_digest": file_digest(scene.source_files), "integrator": integrator,
            "max_depth": max_depth if integrator == "path" else None, "spp": spp, "batches": batches, "seed": seed,
            "parameters": [list(kv) for kv in scene.parameters], "hide_emitters": hide_emitters,
            "resolution": [cam.width, cam.height], "film": [cam.full_width, cam.full_height],
            "crop_offset": list(cam.crop_offset), "variant": variant, **_versions()}


def request_key(request: dict) -> str:
    return hashlib.sha256(json.dumps(request, sort_keys=True).encode()).hexdigest()[:32]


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
            img = np.array(mi.render(ms, sensor=sensor, integrator=integ, spp=per_batch, seed=seed + b),
                           dtype=np.float64)[..., :3]
            if cache is not None:
                cache.put_batch(batch_keys[b], img, {"key": batch_keys[b], "reference": key, "batch": b,
                                                     "seed": seed + b, "spp": per_batch})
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
    ceil(spp / batches) samples per pixel each, seeds seed, seed+1, ...; mean and variance of the mean.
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
    request = _request(scene, integrator, per_batch * batches, batches, seed, max_depth, variant, hide)
    key = request_key(request)
    batch_keys = [batch_key(key, b) for b in range(batches)]
    if cache is not None:
        hit = cache.get(key)
        if hit is not None:
            cache.drop_batches(batch_keys)  # left by a run stopped after the put
            return hit
    mi = mitsuba(variant)
    ms = _load_mitsuba_scene(mi, scene)
    overrides = _overrides(ms, integrator, per_batch * batches)
    if integrator == "direct":
        _register_direct(mi)
        integ = mi.load_dict({"type": "phongval_direct", "hide_emitters": hide})
    else:
        integ = mi.load_dict({"type": "path", "max_depth": int(max_depth), "hide_emitters": hide})
    sensor = mi.load_dict(_sensor_dict(mi, scene, {"type": "independent", "sample_count": per_batch}))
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


# ---------------------------------------------------------------------------------------------- storage
_CHANNELS = ["R", "G", "B", "var.R", "var.G", "var.B"]


def save_reference(path: str, ref: Reference) -> None:
    """One multi-channel EXR (float32): R, G, B = mean, var.R, var.G, var.B = variance of the mean, and the
    metadata as JSON in the string attribute phongval:meta. Written atomically (OpenImageIO)."""
    from .imageio import write_image

    data = np.concatenate([ref.mean, ref.variance], axis=-1)
    write_image(path, data, channels=_CHANNELS, metadata={"phongval:meta": json.dumps(ref.meta, sort_keys=True)})


def load_reference(path: str, expect_shape: tuple[int, int] | None = None) -> Reference:
    """Read a reference EXR written by save_reference (or any EXR with R, G, B and var.R, var.G, var.B)."""
    from .imageio import read_exr

    data, channels, attrs = read_exr(path)
    missing = [c for c in _CHANNELS if c not in channels]
    if missing:
        raise InputError(f"{path}: reference EXR lacks channel {missing[0]}; expected {', '.join(_CHANNELS)}")
    idx = [channels.index(c) for c in _CHANNELS]
    data = data[..., idx].astype(np.float64)
    if expect_shape is not None and data.shape[:2] != tuple(expect_shape):
        raise InputError(f"{path}: reference is {data.shape[1]}x{data.shape[0]}, the scene renders "
                         f"{expect_shape[1]}x{expect_shape[0]}; expected the same size")
    try:
        meta = json.loads(attrs.get("phongval:meta", "{}"))
    except json.JSONDecodeError:
        raise InputError(f"{path}: metadata phongval:meta is not valid JSON") from None
    return Reference(mean=data[..., :3], variance=data[..., 3:], meta=meta)


def _discard(path: str, then: str) -> None:
    """Warn that a cache entry is corrupt, remove it, and return None (a miss)."""
    import warnings

    warnings.warn(f"cache entry {path} is corrupt; {then}", RuntimeWarning, stacklevel=3)
    try:
        os.unlink(path)
    except OSError:
        pass
    return None


class ReferenceCache:
    """Content-addressed references in `root/references/<key>.exr`. A truncated or corrupt entry is detected on
    read (unreadable, wrong channels, or a key that does not match its name), removed and rendered again.
    While a reference renders, each finished batch is kept in `root/batches/<batch key>.exr` (R, G, B), so an
    interrupted render resumes; they are removed once the reference is stored."""

    def __init__(self, root: str | None = None):
        self.root = os.path.join(root or default_cache_dir(), "references")
        self.batch_root = os.path.join(root or default_cache_dir(), "batches")

    def batch_path(self, key: str) -> str:
        return os.path.join(self.batch_root, f"{key}.exr")

    def get_batch(self, key: str) -> np.ndarray | None:
        """A cached batch image (H, W, 3) float64, or None; a corrupt entry is removed (and rendered again)."""
        from .imageio import read_exr

        p = self.batch_path(key)
        if not os.path.isfile(p):
            return None
        try:
            data, channels, attrs = read_exr(p)
            if channels[:3] != ["R", "G", "B"] or json.loads(attrs.get("phongval:meta", "{}")).get("key") != key:
                raise InputError(f"{p}: not the batch it is named after")
            return data[..., :3].astype(np.float64)
        except (PhongvalError, OSError, ValueError):
            return _discard(p, "rendering that batch again")

    def put_batch(self, key: str, image: np.ndarray, meta: dict) -> str:
        from .imageio import write_image

        os.makedirs(self.batch_root, exist_ok=True)
        p = self.batch_path(key)
        write_image(p, image, channels=["R", "G", "B"], metadata={"phongval:meta": json.dumps(meta, sort_keys=True)})
        return p

    def drop_batches(self, keys) -> None:
        for k in keys:
            try:
                os.unlink(self.batch_path(k))
            except FileNotFoundError:
                pass

    def path(self, key: str) -> str:
        return os.path.join(self.root, f"{key}.exr")

    def get(self, key: str) -> Reference | None:
        p = self.path(key)
        if not os.path.isfile(p):
            return None
        try:
            ref = load_reference(p)
            if ref.meta.get("key") != key:
                raise InputError(f"{p}: key mismatch")
            return dataclasses.replace(ref, meta={**ref.meta, "cache": "hit", "cache_path": p})
        except (PhongvalError, OSError, ValueError):
            return _discard(p, "rendering it again")

    def put(self, key: str, ref: Reference) -> str:
        os.makedirs(self.root, exist_ok=True)
        p = self.path(key)
        save_reference(p, dataclasses.replace(ref, meta={**ref.meta, "key": key}))
        return p


# ---------------------------------------------------------------------------------------- correspondence
def render_aov(scene: Scene, variant: str | None = None) -> dict:
    """Mitsuba's view of the pixel centres: position (H, W, 3), shading normal (H, W, 3), geometric normal
    "geo_normal" (H, W, 3), shape index (H, W) (position in Mitsuba's scene.shapes(), -1 where nothing is hit) and
    "member" (H, W) (a shape group's shape, see `_aov_shape_index`), from the `aov` integrator with one sample per
    pixel at the pixel centre (stratified sampler without jitter)."""
    mi = mitsuba(choose_variant(variant))
    ms = _load_mitsuba_scene(mi, scene)
    sensor = mi.load_dict(_sensor_dict(mi, scene, {"type": "stratified", "sample_count": 1, "jitter": False}))
    aov = mi.load_dict({"type": "aov", "aovs": "pp:position,nn:sh_normal,ng:geo_normal,si:shape_index"})
    t0 = time.perf_counter()
    mi.render(ms, sensor=sensor, integrator=aov, spp=1)
    seconds = time.perf_counter() - t0
    parts = dict(sensor.film().bitmap().split())
    value = np.rint(np.array(parts["si"], dtype=np.float64)).astype(np.int64)
    value = value.reshape(scene.camera.height, scene.camera.width)
    shape, member = _aov_shape_index(mi, ms, value)
    return {"position": np.array(parts["pp"], dtype=np.float64), "normal": np.array(parts["nn"], dtype=np.float64),
            "geo_normal": np.array(parts["ng"], dtype=np.float64), "shape": shape, "member": member,
            "render_seconds": seconds}


def _aov_shape_index(mi, ms, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The aov's shape index (H, W) as (position in scene.shapes(), or -1; the group shape's number of
    `phongval.scene.group_shapes`, or -1). The aov reports the shape's registry id in JIT variants (process-wide,
    so it keeps growing from scene to scene) and its position + 1 in scalar variants; 0 is a miss. On an instance's
    hit, the scalar variants report the Instance's position + 1 and the JIT variants the registry id of the group's
    shape that was hit (the same for every instance of the group): that is its `member` number, and the position is
    -1 (the hit's place tells the instances apart)."""
    ids, members = {}, {}
    jit = not mi.variant().startswith("scalar")
    if jit:
        import drjit as dr

        def reg(shape):
            return int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0])
        k = 0
        for shapes in group_shapes(mi, ms).values():
            for inner in shapes:
                members[reg(inner)] = k
                k += 1
    for pos, shape in enumerate(ms.shapes()):
        ids[pos + 1 if not jit else reg(shape)] = pos
    pos_of = np.vectorize(lambda v: ids.get(int(v), -1), otypes=[np.int64])
    member_of = np.vectorize(lambda v: members.get(int(v), -1), otypes=[np.int64])
    return pos_of(value), member_of(value)


POSITION_TOLERANCE = 1e-5  # hit positions, relative to the scene's extent
NORMAL_TOLERANCE = 1e-5  # 1 - n_caster . n_mitsuba (one-sided materials), 1 - |n_caster . n_mitsuba| (two-sided)
EDGE_TIE = 1e-6  # a barycentric coordinate this close to 0 puts the caster's hit on a triangle's edge


@dataclass(frozen=True)
class Correspondence:
    """How exactly the ray caster's G-buffer at pixel centres matches Mitsuba's AOVs."""
    pixels: int
    hit_pixels: int
    mask_mismatches: int
    shape_mismatches: int
    max_position_error: float  # relative to the scene's extent
    max_normal_error: float  # 1 - n_caster . n_mitsuba (1 - |.| on two-sided materials), worst pixel
    normal_flips: int = 0  # pixels of two-sided materials where the two normals point opposite ways (not an error:
    # the caster orients a two-sided material's normal towards the viewer, Mitsuba its BSDF's frame)
    position_tolerance: float = POSITION_TOLERANCE
    render_seconds: float = 0.0  # Mitsuba's time in mi.render for the AOV pass
    edge_ties: int = 0  # pixels on an edge two shapes share: the same point, another shape's name (left out)
    perturbed_normals: int = 0  # pixels of bump- or normal-mapped materials: normals not compared (Mitsuba's differ)
    mismatch: np.ndarray | None = field(default=None, repr=False, compare=False)  # (H, W) pixels that disagree

    @property
    def passed(self) -> bool:
        return (self.mask_mismatches == 0 and self.shape_mismatches == 0
                and self.max_position_error <= self.position_tolerance and self.max_normal_error <= NORMAL_TOLERANCE)

    @property
    def mismatched_pixels(self) -> int:
        return int(self.mismatch.sum()) if self.mismatch is not None else 0

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "mismatch"}
        return {**d, "mismatched_pixels": self.mismatched_pixels, "passed": self.passed}


def _on_triangle_edge(caster, g, idx: np.ndarray) -> np.ndarray:
    """(len(idx),) bool: the caster's hit of G-buffer sample i lies on an edge of its triangle (a barycentric
    coordinate within EDGE_TIE of 0). For the few pixels where only the caster hits: solved here, in float64."""
    a = caster.arrays
    n_meshes = len(caster.scene.meshes)
    out = np.zeros(len(idx), bool)
    for j, i in enumerate(idx):
        if g.prim[i] < 0 or g.shape[i] < 0 or g.shape[i] >= n_meshes:
            continue  # analytic shapes have no edges
        rows = np.nonzero((a.tri_shape == g.shape[i]) & (a.tri_local == g.prim[i]))[0]
        if not len(rows):
            continue
        t = rows[0]
        d, e1, e2 = g.p[i] - a.v0[t], a.e1[t], a.e2[t]
        d00, d01, d11, d20, d21 = e1 @ e1, e1 @ e2, e2 @ e2, d @ e1, d @ e2
        den = d00 * d11 - d01 * d01
        if den <= 0:
            continue
        b1, b2 = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
        out[j] = min(b1, b2, 1.0 - b1 - b2) <= EDGE_TIE
    return out


NORMAL_PERTURBING = ("bumpmap", "normalmap")  # BSDFs whose shading normals Mitsuba perturbs by design


def _perturbed_normals(scene: Scene, g, shape_shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the caster's pixel centre is on a material whose BSDF (or a wrapper in it) is a bump or normal
    map. Mitsuba's shading normal there is the perturbed one, which the caster does not reproduce (the material is
    not fitted), so its normals are not compared; the pixels are counted."""
    perturbing = np.array([m.bsdf in NORMAL_PERTURBING or any(m.reason.startswith(f"{p}:") or f" {p}:" in m.reason
                                                             for p in NORMAL_PERTURBING) for m in scene.materials]
                          + [False], bool)
    mat = np.array([m.material for m in scene.meshes] + [q.material for q in scene.quadrics] + [-1])
    return perturbing[mat[g.shape]].reshape(shape_shape)


def check_correspondence(scene: Scene, caster=None, variant: str | None = None, aov: dict | None = None,
                         gbuffer=None) -> Correspondence:
    """Compare Mitsuba's AOVs with the caster's G-buffer at pixel centres (`gbuffer`, cast when not given)."""
    from .raycast import RayCaster

    caster = caster or RayCaster(scene)
    aov = aov or render_aov(scene, variant)
    cam = scene.camera
    g = gbuffer if gbuffer is not None else caster.primary(1)
    shapes = np.array([m.index for m in scene.meshes] + [q.index for q in scene.quadrics] + [-1])
    members = np.array([m.member for m in scene.meshes] + [q.member for q in scene.quadrics] + [-1])
    theirs_member = aov.get("member", np.full(aov["shape"].shape, -1))
    # where Mitsuba names a shape group's shape (JIT variants), the caster's shape is compared by that number;
    # elsewhere by position in scene.shapes() (an instance's, for a group's shape in scalar variants)
    by_member = theirs_member >= 0
    ours = np.where(by_member, members[g.shape].reshape(cam.height, cam.width),
                    shapes[g.shape].reshape(cam.height, cam.width))
    theirs = np.where(by_member, theirs_member, aov["shape"])
    hit_o = shapes[g.shape].reshape(cam.height, cam.width) >= 0
    hit_t = theirs >= 0
    both = hit_o & hit_t
    p = g.p.reshape(cam.height, cam.width, 3)
    n = g.n_sh.reshape(cam.height, cam.width, 3)
    per_p = np.linalg.norm(p[both] - aov["position"][both], axis=-1) / scene.extent
    nrm = aov["normal"][both]
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-300)
    # sign-aware: a one-sided material's flipped normal turns its front away (black in the caster), so it is a full
    # miss (up to 2); a two-sided material is shaded the same from either side, so a flip there is counted only
    cos_n = np.einsum("ij,ij->i", n[both], nrm)
    twosided = np.array([m.twosided for m in scene.materials] + [False])[g.material.reshape(ours.shape)[both]]
    per_n = np.where(twosided, 1 - np.abs(cos_n), 1 - cos_n)
    per_n = np.where(np.isfinite(per_n), per_n, 1.0)  # a NaN or zero normal from Mitsuba counts as a full miss
    # an edge tie: a pixel centre on an edge two shapes share (a Cornell box's wall corners), where both renderers
    # hit the same point but name different shapes. Not a disagreement about the scene, but no one material's either:
    # it is left out of the fit and counted, and the normals there are not compared
    ties = np.zeros_like(both)
    ties[both] = (ours[both] != theirs[both]) & (per_p <= POSITION_TOLERANCE)
    # ... and a pixel centre on an open edge of a mesh (a floor's border, say): the caster's hit lies on the edge
    # (a barycentric coordinate within EDGE_TIE of 0) and Mitsuba's ray passes it by
    lone = np.nonzero((hit_o & ~hit_t).reshape(-1))[0]
    ties.reshape(-1)[lone[_on_triangle_edge(caster, g, lone)]] = True
    # ... and a pixel centre on an edge inside one mesh where its normal jumps (a flat-shaded mesh: the triangles on
    # either side have other face normals): both renderers hit the same point of the same shape, and each may take
    # either triangle's normal
    jumps = (ours[both] == theirs[both]) & (per_p <= POSITION_TOLERANCE) & (per_n > NORMAL_TOLERANCE)
    on = np.nonzero(both.reshape(-1))[0][jumps]
    ties.reshape(-1)[on[_on_triangle_edge(caster, g, on)]] = True
    perturbed = _perturbed_normals(scene, g, ours.shape) & both
    per_n = np.where(perturbed[both], 0.0, per_n)
    same = ~ties[both]
    pos_err = float(np.max(per_p)) if both.any() else 0.0
    n_err = float(np.max(per_n[same])) if same.any() else 0.0
    flips = int(np.sum(twosided & same & (cos_n < 0)))
    # pixels where the two renderers disagree (mask, shape, position or normal): the fit leaves them out
    mismatch = hit_o != hit_t
    mismatch[both] = (ours[both] != theirs[both]) | ~(per_p <= POSITION_TOLERANCE) | (per_n > NORMAL_TOLERANCE)
    return Correspondence(pixels=int(ours.size), hit_pixels=int(both.sum()),
                          mask_mismatches=int(((hit_o != hit_t) & ~ties).sum()),
                          shape_mismatches=int((both & (ours != theirs) & ~ties).sum()), max_position_error=pos_err,
                          max_normal_error=max(n_err, 0.0), render_seconds=float(aov.get("render_seconds", 0.0)),
                          edge_ties=int(ties.sum()), normal_flips=flips, perturbed_normals=int(perturbed.sum()),
                          mismatch=mismatch)


def mitsuba_scene_and_sensor(mi, scene: Scene, spp: int):
    """(Mitsuba scene, sensor) of `scene` as its references render it: the scene loaded as render_reference loads
    it, and the sensor built from phongval's camera (box filter, independent sampler at `spp`). For renderers
    that render the same scene many times (phongval.fitting.transport)."""
    return _load_mitsuba_scene(mi, scene), mi.load_dict(_sensor_dict(mi, scene, {"type": "independent",
                                                                                 "sample_count": int(spp)}))
