"""Shape groups and their instances, found through Mitsuba's own traversal and parser.

Mitsuba's Python API has no accessor for a group's shapes, so phongval finds them through Mitsuba's own scene
traversal and matches each instance to its group through Mitsuba's parser (`mi.parser.parse_file`), checking the
pairing by to_world. Each instance becomes a copy of its group's shapes, placed by the instance's to_world."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from .traverse import matrix4


# --------------------------------------------------------------------------------------- shape groups, instances
@dataclass(frozen=True)
class ShapeInstance:
    """One `instance` of a `shapegroup`: its position in Mitsuba's scene.shapes(), its group's id, its to_world
    (4, 4) as Mitsuba holds it, the group's shapes (Mitsuba's objects, in the group's order) and their numbers among
    all groups' shapes (`group_shapes`' order, the `member` of each copy)."""
    index: int
    group: str
    to_world: np.ndarray
    shapes: tuple
    members: tuple[int, ...]


def node_children(state, node) -> list:
    """The parser nodes `node` holds (resolved references), in the file's order."""
    return [state.nodes[node.props[key].index()] for key in node.props.keys()
            if str(node.props.type(key)).endswith("ResolvedReference")]


def group_shapes(mi, ms) -> dict[str, list]:
    """{shape group id: its shapes as Mitsuba built them, in the group's order}, groups in the scene's order.
    Mitsuba's Python API has no accessor for a group's shapes (an Instance traverses its to_world alone), but its
    traversal of the scene names every parameter by the path of the objects that own it, `<group id>.<shape>.
    <parameter>`, and holds the owning object: a group's shapes are the Shape objects, not among scene.shapes(),
    that own parameters under its id. The numbering of these shapes in this order (the file's, checked by
    `instance_groups`) is each copy's `member`."""
    top = {sh.ptr for sh in ms.shapes()}
    out: dict[str, list] = {}
    seen: set[int] = set()
    for key, value in mi.traverse(ms).properties.items():
        owner = value[2]
        if isinstance(owner, mi.Shape) and owner.ptr not in top and owner.ptr not in seen:
            seen.add(owner.ptr)
            out.setdefault(key.split(".", 1)[0], []).append(owner)
    return out


def instance_groups(mi, ms, state, path: str) -> list[ShapeInstance]:
    """Every instance of the scene (`ms` loaded with optimize=False, `state` Mitsuba's parse of the same file):
    the k-th Instance of scene.shapes() is the k-th `instance` node of the scene, checked by its to_world; its
    group is the node's reference, and the group's shapes come from `group_shapes`, checked against the count of
    shapes the group node holds."""
    nodes = [n for n in node_children(state, state.nodes[0]) if n.props.plugin_name() == "instance"]
    placed = [(si, sh) for si, sh in enumerate(ms.shapes()) if sh.class_name() == "Instance"]
    if not placed:
        return []
    if len(nodes) != len(placed):
        raise SceneError(f"{path}: {len(placed)} instances in Mitsuba's scene but {len(nodes)} instance elements "
                         f"in its file; expected instances at the scene's top level")
    groups = group_shapes(mi, ms)
    in_file = [n.props.id() for n in state.nodes if n.props.plugin_name() == "shapegroup"]
    if [g for g in in_file if g in groups] != list(groups):
        raise SceneError(f"{path}: Mitsuba traverses the shape groups in the order {list(groups)}, the file holds "
                         f"{in_file}; expected the file's order (the numbering of the groups' shapes relies on it)")
    first, k = {}, 0
    for g in groups:
        first[g], k = k, k + len(groups[g])
    out = []
    for (si, shape), node in zip(placed, nodes):
        ref = next((node.props[key].id() for key in node.props.keys()
                    if str(node.props.type(key)).endswith(".Reference")), None)
        if ref not in state.id_to_index:
            raise SceneError(f"{path}: instance {si} refers to {ref!r}, not a shapegroup of the scene")
        tw = matrix4(mi.traverse(shape)["to_world"])
        parsed = matrix4(node.props["to_world"]) if "to_world" in node.props.keys() else np.eye(4)
        if not np.allclose(tw, parsed, rtol=1e-5, atol=1e-5 * max(1.0, float(np.abs(parsed).max()))):
            raise SceneError(f"{path}: instance {si}'s to_world does not match its element's; expected Mitsuba "
                             f"to keep the file's order of instances")
        count = len(node_children(state, state.nodes[state.id_to_index[ref]]))
        if count != len(groups.get(ref, ())):
            raise SceneError(f"{path}: shapegroup {ref!r} holds {count} shapes, Mitsuba's traversal gave "
                             f"{len(groups.get(ref, ()))}; expected shapes Mitsuba traverses")
        out.append(ShapeInstance(index=si, group=ref, to_world=tw, shapes=tuple(groups[ref]),
                                 members=tuple(range(first[ref], first[ref] + len(groups[ref])))))
    return out


def placed_mesh(V: np.ndarray, F: np.ndarray, N: np.ndarray | None, T: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A group's mesh placed by an instance's to_world T, as Mitsuba's Instance sees it: points by T; normals by
    the inverse transpose of T's linear part, left unnormalised (Mitsuba interpolates the group's normals, then
    transforms and normalises, so the caster's interpolate-then-normalise gives the same normal); and, where T
    mirrors (det < 0), each triangle's winding reversed, so the face normal stays the transformed one (Mitsuba's
    Instance transforms the face normal; the cross product of mirrored edges would point the other way)."""
    A = T[:3, :3]
    V2 = V @ A.T + T[:3, 3]
    N2 = None if N is None else N @ np.linalg.inv(A)
    F2 = F[:, [0, 2, 1]] if np.linalg.det(A) < 0 else F
    return V2, np.ascontiguousarray(F2), N2
