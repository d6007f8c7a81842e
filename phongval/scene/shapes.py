"""Every shape of a Mitsuba scene with its material: meshes, quadrics and area-light patches."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from .area_lights import area_light_patches, tessellate_quadric
from .bsdf_reading import read_material
from .instances import ShapeInstance, instance_groups, placed_mesh
from .model import Material, Quadric, SpotLight, TriangleMesh, vector
from .traverse import TEXTURE_FATE, ParameterReader, matrix4


def _unique(name: str, used: set[str]) -> str:
    out, k = name, 2
    while out in used:
        out, k = f"{name}_{k}", k + 1
    used.add(out)
    return out


def _shape_name(shape, index: int, used: set[str]) -> str:
    """A shape's id; else the stem of its mesh file (Mitsuba names a loaded mesh after its file, shown in its
    description since it has no accessor); else its kind and position, `sphere3`."""
    if shape.id():
        return _unique(shape.id(), used)
    if shape.is_mesh():
        head = str(shape).split("\n", 2)
        if len(head) > 1 and head[1].strip().startswith("name = \""):
            stem = os.path.splitext(head[1].strip()[len("name = \""):].rstrip("\",").strip())[0]
            if stem:
                return _unique(stem, used)
    kind = shape.class_name().lower().replace("mesh", "") or "shape"
    return _unique(f"{kind}{index}", used)


def _mesh_arrays(shape, name: str, notes: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """World-space vertices (V, 3) float64, faces (F, 3) int64 and vertex normals (V, 3) or None."""
    V = np.array(shape.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3)
    F = np.array(shape.faces_buffer(), dtype=np.int64).reshape(-1, 3)
    N = None
    if shape.has_vertex_normals():
        N = np.array(shape.vertex_normals_buffer(), dtype=np.float64).reshape(-1, 3)
        bad = ~(np.all(np.isfinite(N), axis=1) & (np.linalg.norm(np.nan_to_num(N), axis=1) > 1e-12))
        if bad.any():
            used = np.isin(F, np.nonzero(bad)[0]).any(axis=1)
            notes.append(f"mesh {name!r}: {int(bad.sum())} of {len(N)} vertex normals are NaN or zero-length "
                         f"({int(used.sum())} of {len(F)} triangles use them); Mitsuba renders those triangles "
                         f"black (its film drops NaN samples), phongval shades them with the face normal, and "
                         f"validate leaves their pixels out of the fit (correspondence mismatches)")
    area2 = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    if np.any(area2 <= 0):
        notes.append(f"mesh {name!r}: {int((area2 <= 0).sum())} zero-area triangles; neither renderer can hit "
                     f"them, so they are ignored")
    return V, F, N


@dataclass(frozen=True)
class Shapes:
    materials: tuple[Material, ...]
    meshes: tuple[TriangleMesh, ...]
    quadrics: tuple[Quadric, ...]
    area_lights: tuple[SpotLight, ...]


_INSTANCE_TEXTURE_REASON = ("a textured diffuse reflectance on a shape of a shapegroup: phongval evaluates "
                            "textures at Mitsuba's top-level shapes, which an instance's shapes are not, and a "
                            "mean would stand in for the texture silently")


class _ShapeReader:
    """Reads shapes one by one into materials, meshes, quadrics and area-light patches (`read_shapes`)."""

    def __init__(self, mi, path: str, area_light_samples: int, hide_emitters: bool, notes: list[str]):
        self.mi, self.path, self.samples, self.hide, self.notes = mi, path, area_light_samples, hide_emitters, notes
        self.kinds = {int(mi.ShapeType.Sphere): "sphere", int(mi.ShapeType.Disk): "disk",
                      int(mi.ShapeType.Cylinder): "cylinder"}
        self.materials: list[Material] = []
        self.by_key: dict[tuple, int] = {}  # ("bsdf", id) named, ("shape", index) or ("member", k) of its own
        self.meshes, self.quadrics, self.lights = [], [], []
        self.shape_names: set[str] = set()
        self.material_names: set[str] = set()

    def material(self, shape, own_key: tuple, own_name: str, in_group: bool) -> int:
        bsdf, emitter = shape.bsdf(), shape.emitter()
        key = ("bsdf", bsdf.id()) if bsdf.id() and emitter is None else own_key
        if key not in self.by_key:
            m = read_material(self.mi, bsdf, _unique(key[1] if key[0] == "bsdf" else own_name,
                                                      self.material_names), emitter)
            if emitter is not None and self.hide:
                m = dataclasses.replace(m, phong=dataclasses.replace(m.phong, k_e=vector(0.0)))
            if not m.fittable and emitter is None:
                self.notes.append(f"material {m.name}: not fittable ({m.reason})")
            self.notes.extend(m.texture_notes)
            self.by_key[key] = len(self.materials)
            self.materials.append(m)
        mid = self.by_key[key]
        m = self.materials[mid]
        if in_group and m.fittable and any(f".{k}:" in n for k in TEXTURE_FATE for n in m.texture_notes):
            # a textured BSDF shared by a top-level shape (read first) and a group's shape
            self.materials[mid] = dataclasses.replace(m, fittable=False, reason=_INSTANCE_TEXTURE_REASON)
            self.notes.append(f"material {m.name}: not fittable ({_INSTANCE_TEXTURE_REASON})")
        return mid

    def geometry(self, shape, sname: str, mid: int, index: int, T: np.ndarray | None = None, member: int = -1):
        """Adds one shape, placed by an instance's to_world T when it is a group's shape."""
        if shape.is_mesh():
            V, F, N = _mesh_arrays(shape, sname, self.notes)
            if T is not None:
                V, F, N = placed_mesh(V, F, N, T)
            self.meshes.append(TriangleMesh(name=sname, vertices=V, faces=F, normals=N, material=mid, index=index,
                                            member=member))
            geo = (V, F)
        else:
            kind = self.kinds.get(int(shape.shape_type()))
            if kind is None:
                raise SceneError(f"{self.path}: shape {sname!r} of type {shape.class_name()} not supported; "
                                 f"expected a mesh, sphere, disk or cylinder")
            tw = matrix4(self.mi.traverse(shape)["to_world"])
            tw = tw if T is None else T @ tw
            self.quadrics.append(Quadric(name=sname, kind=kind, to_world=tw, material=mid,
                                         flip_normals=bool(shape.has_flipped_normals()), index=index,
                                         member=member))
            geo = tessellate_quadric(kind, tw)
        if shape.emitter() is not None:
            le = ParameterReader(self.mi, shape.emitter(), f"{sname}.emitter").rgb("radiance", 0.0)
            self.lights.extend(area_light_patches(sname, geo[0], geo[1], le, self.samples))

    def instance(self, inst: ShapeInstance, shape, member_names: dict[int, str]) -> None:
        """Each of the group's shapes, placed by the instance's to_world after its own; its material is the group
        shape's own (one material per BSDF, shared by every instance)."""
        iname = _unique(shape.id() or f"instance{inst.index}", self.shape_names)
        for member, inner in zip(inst.members, inst.shapes):
            if member not in member_names:
                member_names[member] = _shape_name(inner, member, set(member_names.values()))
            mname = member_names[member]
            mid = self.material(inner, ("member", member), mname, True)
            self.geometry(inner, _unique(f"{iname}/{mname}", self.shape_names), mid, inst.index, inst.to_world,
                          member)


def read_shapes(mi, ms, path: str, area_light_samples: int, hide_emitters: bool, notes: list[str],
                 state=None) -> Shapes:
    """Every shape of the scene with its material. A named BSDF is one material shared by its shapes; an unnamed
    (nested) one is named after its shape; an emitting shape has its own material (its K_E). With hide_emitters
    the camera does not see emission, so K_E is 0 while the area light still lights the scene. An instance of a
    shapegroup becomes the group's shapes, each placed by the instance's to_world (`instance_groups`; `state` is
    Mitsuba's parse of the scene, needed only when it has instances)."""
    r = _ShapeReader(mi, path, area_light_samples, hide_emitters, notes)
    instances = {i.index: i for i in instance_groups(mi, ms, state, path)} if state is not None else {}
    member_names: dict[int, str] = {}
    for si, shape in enumerate(ms.shapes()):
        if shape.class_name() == "Instance":
            if si not in instances:
                raise SceneError(f"{path}: shape {si} is an instance of a shapegroup, read without the scene's "
                                 f"parse; expected load_scene")
            r.instance(instances[si], shape, member_names)
            continue
        sname = _shape_name(shape, si, r.shape_names)
        mid = r.material(shape, ("shape", si), sname, False)
        r.geometry(shape, sname, mid, si)
    return Shapes(tuple(r.materials), tuple(r.meshes), tuple(r.quadrics), tuple(r.lights))
