"""The physical BSDF, exactly as Mitsuba builds it: its own ``bsdf.eval`` as a lobe function."""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
from dataclasses import dataclass, field

import numpy as np

from .._mitsuba import choose_variant, clean_mitsuba_message
from ..errors import InputError, SceneError
from ..scene.instances import group_shapes

log = logging.getLogger("phongval")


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
def using_variant(variant: str):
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
    with using_variant(var) as mi:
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
    with using_variant(var) as mi:
        try:
            obj = mi.load_dict(dict(spec))
        except Exception as exc:  # Mitsuba raises RuntimeError for every bad plugin dictionary
            raise InputError(f"bsdf {spec.get('type')!r}: {clean_mitsuba_message(exc)}") from None
    return PhysicalBsdf(name=name or str(spec.get("type")), plugin=obj.class_name(), variant=var, bsdf=obj)
