"""Textured reflectances, evaluated by Mitsuba itself at the ray caster's own hits.

A material whose diffuse reflectance is a texture in Mitsuba (a bitmap with its filter, wrap mode and colour
handling, a checkerboard, a mesh attribute, a volume: anything that is not spatially constant) keeps the texture's
pattern in the fit: K_D(x) = k_d * T(x), with T(x) the texture's value at the sample's hit, so a textured diffuse
BSDF gives k_d = 1/pi. T is never reimplemented here: each caster camera sample's ray is traced again in Mitsuba
(origin = the camera origin, direction = -view; one vectorised `ray_intersect_preliminary` per call), the
surface interaction is completed by Mitsuba and `bsdf.eval_diffuse_reflectance(si)` gives T through Mitsuba's own
texture code (mitsuba-facts.md, "Textures and BSDF values at the caster's own hits").

Mitsuba's hit must be the caster's: the same shape and the same distance within the correspondence tolerance
(`reference.POSITION_TOLERANCE` of the scene's extent). Where it is not (a ray grazing a triangle edge, a silhouette
in float32), the sample's interaction is rebuilt from the caster's own hit (its distance, shape, triangle and the
triangle's barycentrics of the caster's point; for spheres the distance alone, as Mitsuba's sphere recomputes its
interaction from the ray), and the mismatch is counted (`TextureStats`).

Detection reads Mitsuba's own scene objects (not the XML text): for each phongval material, the BSDF of its first
shape in Mitsuba's `scene.shapes()` (through a `twosided` wrapper), and the child texture bound to its diffuse
reflectance (`reflectance` of diffuse, `diffuse_reflectance` of plastic and roughplastic, `base_color` of
principled). A texture is one when Mitsuba says it is spatially varying (`Texture.is_spatially_varying`) or when it
is not a constant spectrum (a mesh attribute, which Mitsuba does not report as spatially varying).
"""

from __future__ import annotations

import functools
import logging
import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .._mitsuba import choose_variant, mitsuba
from ..caster.raycast import GBuffer
from ..errors import InputError, SceneError
from ..scene.files import referenced_files
from ..scene.model import Scene
from .correspondence import POSITION_TOLERANCE
from .mitsuba_scene import load_mitsuba_scene

__all__ = ["TextureInfo", "TextureStats", "TextureEvaluator", "PendingTexture", "find_textures", "texture_evaluator",
           "DIFFUSE_PARAMETERS", "TEXTURE_PLUGINS", "UV_TEXTURES",
           "TEXTURE_THREADS"]

log = logging.getLogger("phongval")

DIFFUSE_PARAMETERS = {"SmoothDiffuse": "reflectance", "SmoothPlastic": "diffuse_reflectance",
                      "RoughPlastic": "diffuse_reflectance", "Principled": "base_color"}
"""Mitsuba BSDF class -> the parameter phongval maps to K_D (what eval_diffuse_reflectance returns)."""

TEXTURE_PLUGINS = {"Bitmap": "bitmap", "Checkerboard": "checkerboard", "MeshAttribute": "mesh_attribute",
                   "Volume": "volume"}
"""The start of a Mitsuba texture's class name -> its XML plugin name (others keep their class name)."""

TEXTURE_THREADS = 1
"""drjit threads while a texture kernel runs (restored when its values are read). The kernel overlaps the tile's
numba Phong terms, which take both cores; with drjit's default 2 threads as well the cores were oversubscribed and
each tile's wait stalled (benchmarks/bench_textures.py: 1.6x the untextured basis with 2 threads, 1.1-1.3x with 1)."""

UV_TEXTURES = ("bitmap", "checkerboard")  # textures that Mitsuba evaluates from the hit's uv alone
_WRAPPERS = ("TwoSided", "TwoSidedBRDF")


@dataclass(frozen=True)
class TextureInfo:
    """The texture K_D scales for one material. bsdf : Mitsuba's class of the BSDF holding it (SmoothDiffuse,
    RoughPlastic, ...; inside a twosided wrapper, the wrapped one); parameter : the BSDF parameter it is bound to;
    plugin : the texture plugin (bitmap, checkerboard, mesh_attribute, volume, or Mitsuba's class name);
    file : the bitmap's file (absolute path, or its name as Mitsuba reports it when that file cannot be found),
    None for other plugins; raw : the bitmap's `raw` flag (no sRGB decoding), None for other plugins."""
    material: str
    bsdf: str
    parameter: str
    plugin: str
    file: str | None = None
    raw: bool | None = None

    def to_dict(self) -> dict:
        return {"plugin": self.plugin, "parameter": self.parameter, "bsdf": self.bsdf, "file": self.file,
                "raw": self.raw, "scale": "K_D(x) = k_d * T(x), T the texture's value at the hit"}


@dataclass(frozen=True)
class TextureStats:
    """What an evaluator did. samples : camera samples on textured materials evaluated; shape_mismatches : samples
    where Mitsuba's ray hit another shape (or nothing); position_mismatches : the same shape at another distance
    (beyond the tolerance); rebuilt : samples whose interaction was rebuilt from the caster's hit (every mismatch)."""
    samples: int
    shape_mismatches: int
    position_mismatches: int
    rebuilt: int
    position_tolerance: float = POSITION_TOLERANCE

    @property
    def mismatches(self) -> int:
        return self.shape_mismatches + self.position_mismatches

    def to_dict(self) -> dict:
        return {"samples": self.samples, "shape_mismatches": self.shape_mismatches,
                "position_mismatches": self.position_mismatches, "rebuilt": self.rebuilt,
                "position_tolerance": self.position_tolerance}


def _children(mi, obj) -> list[tuple[str, object]]:
    """(name, object) of the Mitsuba objects directly below `obj` (its traverse callback)."""
    out = []

    class _Callback(mi.TraversalCallback):
        def put_parameter(self, *args):
            pass

        def put_object(self, name, value, *args):
            out.append((name, value))

        def put(self, name, value, *args):
            if hasattr(value, "class_name"):
                out.append((name, value))

    obj.traverse(_Callback())
    return out


def _field(text: str, name: str) -> str | None:
    """The value of `name = value` in a Mitsuba object's description (its str())."""
    for line in text.splitlines():
        key, sep, value = line.strip().partition("=")
        if sep and key.strip() == name:
            return value.strip().rstrip(",").strip('"')
    return None


def _bitmap_file(scene: Scene, name: str | None) -> str | None:
    """The file of a bitmap Mitsuba names `name` (its file name only): the scene's referenced file of that name."""
    if not name:
        return None
    hits = [f for f in referenced_files(scene.path) if os.path.basename(f) == name]
    return hits[0] if len(hits) == 1 else name


def _material_bsdfs(scene: Scene, ms) -> dict[int, object]:
    """phongval material index -> the Mitsuba BSDF of its first top-level shape. A shape group's shapes are left
    out: scene.shapes() holds their instance, whose BSDF is not theirs, and Mitsuba's hits there are the instance's
    (phongval.scene does not fit a textured diffuse material on a group's shape, and says why)."""
    shapes = ms.shapes()
    out: dict[int, object] = {}
    for s in list(scene.meshes) + list(scene.quadrics):
        if s.material not in out and 0 <= s.index < len(shapes) and s.member < 0:
            out[s.material] = shapes[s.index].bsdf()
    return out


def _varies(tex) -> bool:
    """Whether a Mitsuba texture can vary over a surface. Mitsuba's own `is_spatially_varying` says so for bitmaps,
    checkerboards and volumes, but not for mesh attributes (vertex colours), so anything that is not one of the
    constant spectra (SRGBReflectanceSpectrum, UniformSpectrum, RegularSpectrum, ...: class names ending in
    Spectrum, which vary with wavelength alone) counts as a texture too."""
    return bool(tex.is_spatially_varying()) or not tex.class_name().endswith("Spectrum")


def _texture_of(mi, scene: Scene, name: str, bsdf) -> TextureInfo | None:
    inner = bsdf
    if bsdf.class_name() in _WRAPPERS:
        kids = [v for _, v in _children(mi, bsdf) if hasattr(v, "class_name")]
        inner = kids[0] if kids else bsdf
    param = DIFFUSE_PARAMETERS.get(inner.class_name())
    if param is None:
        return None
    for child_name, tex in _children(mi, inner):
        if child_name != param or not _varies(tex):
            continue
        cls = tex.class_name()
        plugin = next((p for prefix, p in TEXTURE_PLUGINS.items() if cls.startswith(prefix)), cls)
        file = raw = None
        if plugin == "bitmap":
            desc = str(tex)
            file = _bitmap_file(scene, _field(desc, "name"))
            raw = _field(desc, "raw") in ("1", "true")
        return TextureInfo(material=name, bsdf=inner.class_name(), parameter=param, plugin=plugin, file=file,
                           raw=raw)
    return None


def _load(scene: Scene, variant: str | None):
    """(mi, its variant, the scene as Mitsuba loads it). Textures are evaluated in a JIT (llvm) variant, whatever
    variant the reference used (Mitsuba's texture code is the same in all of them): the requested one when it is
    JIT, else the default choice; scalar_rgb only where no llvm variant runs (detection works, evaluation not)."""
    variant = variant if variant and not variant.startswith("scalar") else choose_variant(None)
    mi = mitsuba(variant)
    try:
        # as the reference loads it: the user's -D values, its <path>s kept out of the resolver, optimize=False
        # (shapes() in phongval's order)
        ms = load_mitsuba_scene(mi, scene)
    except InputError as exc:
        raise SceneError(str(exc)) from None
    return mi, variant, ms


def find_textures(scene: Scene, variant: str | None = None) -> dict[str, TextureInfo]:
    """{material name: TextureInfo} for every material of `scene` whose diffuse reflectance is a texture in
    Mitsuba; empty for a scene without textures."""
    mi, _, ms = _load(scene, variant)
    return _textures(mi, scene, ms)


def _textures(mi, scene: Scene, ms) -> dict[str, TextureInfo]:
    out = {}
    for m, bsdf in _material_bsdfs(scene, ms).items():
        info = _texture_of(mi, scene, scene.materials[m].name, bsdf)
        if info is not None:
            out[info.material] = info
    return out


class TextureEvaluator:
    """T(x) at the caster's camera samples, by Mitsuba: call it with a GBuffer to get (N, 3) float64, the texture
    value of each sample on a textured material and 1 elsewhere (untextured materials, misses). It keeps the
    Mitsuba scene (built once) and counts what it did (`stats`). Not thread-safe (its counters). While an evaluation
    is pending (called, not yet read), drjit runs on TEXTURE_THREADS threads; reading it restores the count."""

    def __init__(self, scene: Scene, variant: str | None = None, textures: dict[str, TextureInfo] | None = None):
        self.scene = scene
        self._mi, self._variant, self._ms = _load(scene, variant)
        self.textures = _textures(self._mi, scene, self._ms) if textures is None else dict(textures)
        if self.textures and self._variant.startswith("scalar"):
            raise SceneError(f"{scene.path}: materials {', '.join(sorted(self.textures))} are textured; their "
                             f"texture is evaluated by Mitsuba in a vectorised variant, but only {self._variant} "
                             f"runs here; expected llvm_ad_rgb (install libllvm19)")
        names = [m.name for m in scene.materials]
        self.textured = np.array([n in self.textures for n in names] + [False])  # (M + 1,) bool; -1 is a miss
        # caster shape index (meshes, then quadrics, then -1 for a miss) -> position in Mitsuba's shapes()
        self._shape_index = np.array([m.index for m in scene.meshes] + [q.index for q in scene.quadrics] + [-1],
                                     np.int64)
        self._tolerance = POSITION_TOLERANCE * scene.extent
        self._counts = np.zeros(4, np.int64)
        self._saved_threads: int | None = None  # drjit's thread count while a launched kernel is pending
        # bitmaps and checkerboards read the hit's uv alone (with the shading frame, which twosided needs for the
        # side): half the cost of a full interaction; any other texture gets everything Mitsuba computes
        uv_only = all(i.plugin in UV_TEXTURES for i in self.textures.values())
        mi = self._mi
        self._flags = (mi.RayFlags.Minimal | mi.RayFlags.UV | mi.RayFlags.ShadingFrame) if uv_only else mi.RayFlags.All

    @property
    def stats(self) -> TextureStats:
        s, sh, pos, rb = (int(v) for v in self._counts)
        return TextureStats(samples=s, shape_mismatches=sh, position_mismatches=pos, rebuilt=rb)

    def __call__(self, g: GBuffer) -> "PendingTexture":
        """Start evaluating T at every sample of g; np.asarray(the result) is (N, 3) float64 (1 where untextured).
        Mitsuba's kernel runs in its own threads meanwhile, so a caller can compute something else before it reads
        the values (compute_basis computes the tile's Phong terms)."""
        sel = g.hit & self.textured[g.material]
        idx = np.nonzero(sel)[0]
        launched = self._launch(g, idx) if len(idx) else None
        return PendingTexture(len(g), idx, None if launched is None else functools.partial(self._finish, g, idx,
                                                                                            launched))

    def evaluate(self, g: GBuffer, idx: np.ndarray, trace: bool = True) -> np.ndarray:
        """T at the samples idx (K,) of g, all of them hits: (K, 3) float64. trace False: every interaction is
        rebuilt from the caster's hit, none traced by Mitsuba (and nothing is counted)."""
        if not trace:
            mi, dr = self._modules()
            rho = self._reflectance(mi, self._caster_hit(mi, dr, g, idx), self._rays(mi, g, idx), self._flags)
            return np.array(rho, np.float64).reshape(3, -1).T
        return self._finish(g, idx, self._launch(g, idx))

    def _modules(self):
        mi = mitsuba(self._variant)  # the variant may have been switched since (references, AOVs)
        import drjit as dr  # with mitsuba: the heavy optional dependency stays out of the module's import

        return mi, dr

    def _rays(self, mi, g: GBuffer, idx: np.ndarray):
        o = self.scene.camera.origin
        d = np.empty((3, len(idx)), np.float32)
        np.negative(g.view[idx].T, out=d)  # one gather, then negated and rounded into Mitsuba's layout
        return mi.Ray3f(mi.Point3f(float(o[0]), float(o[1]), float(o[2])), mi.Vector3f(d))

    def _launch(self, g: GBuffer, idx: np.ndarray):
        """Trace the samples idx in Mitsuba and evaluate T there: one kernel, launched, not waited for."""
        mi, dr = self._modules()
        if self._saved_threads is None:  # restored by _finish, once the kernel's values are read
            self._saved_threads = dr.thread_count()
            dr.set_thread_count(TEXTURE_THREADS)
        ray = self._rays(mi, g, idx)
        pi = self._ms.ray_intersect_preliminary(ray, coherent=True)
        rho = self._reflectance(mi, pi, ray, self._flags)
        dr.eval(pi.t, pi.shape_index, rho)  # asynchronous in the llvm backend: reading the values waits for it
        return pi.t, pi.shape_index, rho

    def _finish(self, g: GBuffer, idx: np.ndarray, launched) -> np.ndarray:
        """Read a launched evaluation; check Mitsuba's hits against the caster's and rebuild the ones that differ."""
        t, shape_index, rho = launched
        try:
            t_m = np.asarray(t)  # float32: a miss is inf
            s_m = np.asarray(shape_index)
            out = np.asarray(rho, np.float64).reshape(3, -1).T
        finally:
            self._restore_threads()
        ours = self._shape_index[g.shape[idx]]
        same_shape = np.isfinite(t_m) & (s_m == ours)
        near = np.abs(np.where(same_shape, t_m, 0.0) - g.t[idx]) <= self._tolerance
        bad = ~(same_shape & near)
        self._counts += (len(idx), int((~same_shape).sum()), int((same_shape & ~near).sum()), int(bad.sum()))
        if bad.any():
            mi, dr = self._modules()
            sub = idx[bad]
            out[bad] = np.array(self._reflectance(mi, self._caster_hit(mi, dr, g, sub), self._rays(mi, g, sub),
                                                  self._flags), np.float64).reshape(3, -1).T
        return out

    def _restore_threads(self) -> None:
        if self._saved_threads is not None:
            _, dr = self._modules()
            dr.set_thread_count(self._saved_threads)
            self._saved_threads = None

    @staticmethod
    def _reflectance(mi, pi, ray, flags):
        """Mitsuba's diffuse reflectance at the completed interactions of pi (lazy: not yet evaluated)."""
        si = pi.compute_surface_interaction(ray, flags)
        return si.bsdf(ray).eval_diffuse_reflectance(si, si.is_valid())

    def _caster_hit(self, mi, dr, g: GBuffer, idx: np.ndarray):
        """The caster's hits idx as a Mitsuba PreliminaryIntersection (the recipe of mitsuba-facts.md)."""
        pi = dr.zeros(mi.PreliminaryIntersection3f, len(idx))
        pi.t = mi.Float(g.t[idx].astype(np.float32))
        pi.prim_index = mi.UInt32(np.maximum(g.prim[idx], 0).astype(np.uint32))
        pi.shape_index = mi.UInt32(self._shape_index[g.shape[idx]].astype(np.uint32))
        pi.prim_uv = mi.Point2f(np.ascontiguousarray(self._caster_uv(g, idx).T, np.float32))
        pi.shape = dr.gather(mi.ShapePtr, self._ms.shapes_dr(), pi.shape_index)
        pi.valid = mi.Bool(np.ones(len(idx), bool))  # without it every interaction is invalid (mitsuba-facts.md)
        return pi

    def _caster_uv(self, g: GBuffer, idx: np.ndarray) -> np.ndarray:
        """Mitsuba's prim_uv of the caster's hits idx: a triangle's barycentrics (b1, b2) of its vertices 1 and 2
        at the caster's point; (0, 0) for analytic shapes (a sphere's interaction comes from the ray and t)."""
        uv = np.zeros((len(idx), 2))
        nm = len(self.scene.meshes)
        for s in np.unique(g.shape[idx]):
            if s < 0 or s >= nm:
                continue
            on = g.shape[idx] == s
            mesh = self.scene.meshes[s]
            F = mesh.faces[g.prim[idx[on]]]
            v0 = mesh.vertices[F[:, 0]]
            e1, e2 = mesh.vertices[F[:, 1]] - v0, mesh.vertices[F[:, 2]] - v0
            q = g.p[idx[on]] - v0
            d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
            q1, q2 = (q * e1).sum(1), (q * e2).sum(1)
            den = d11 * d22 - d12 * d12
            with np.errstate(invalid="ignore", divide="ignore"):
                uv[on, 0] = np.where(den > 0, (d22 * q1 - d12 * q2) / den, 0.0)
                uv[on, 1] = np.where(den > 0, (d11 * q2 - d12 * q1) / den, 0.0)
        return uv


class PendingTexture:
    """T(x) of a G-buffer's samples being evaluated by Mitsuba (TextureEvaluator.__call__): np.asarray(it), or
    .values(), waits for it and gives (N, 3) float64, 1 where the sample is not on a textured material."""

    def __init__(self, samples: int, idx: np.ndarray, finish: Callable[[], np.ndarray] | None):
        self._parts = (samples, idx, finish)
        self._values: np.ndarray | None = None

    def values(self) -> np.ndarray:
        if self._values is None:
            samples, idx, finish = self._parts
            if finish is not None and len(idx) == samples:  # every sample textured
                out = finish()
            else:
                out = np.ones((samples, 3))
                if finish is not None:
                    out[idx] = finish()
            self._values, self._parts = out, None
        return self._values

    def __array__(self, dtype=None, copy=None):
        v = self.values()
        return v if dtype is None else v.astype(dtype)


def texture_evaluator(scene: Scene, variant: str | None = None) -> TextureEvaluator | None:
    """The scene's TextureEvaluator, or None when no material has a textured diffuse reflectance (the basis then
    stays exactly what it was without textures)."""
    ev = TextureEvaluator(scene, variant)
    if not ev.textures:
        return None
    for info in ev.textures.values():
        log.info("material %s: K_D scales the %s texture%s bound to %s", info.material, info.plugin,
                 f" {info.file}" if info.file else "", info.parameter)
    return ev
