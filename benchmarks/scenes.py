"""Benchmark scenes written as Mitsuba XML (with PLY meshes) into a folder, so the whole loading path is measured."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["icosphere", "write_ply", "sphere_on_plane"]


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """A unit icosphere: 20 * 4**subdivisions triangles (subdivisions=5: 20,480). Returns (V (n,3), F (m,3))."""
    t = (1 + 5 ** 0.5) / 2
    V = np.array([(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
                  (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)], float)
    F = np.array([(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
                  (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
                  (6, 2, 10), (8, 6, 7), (9, 8, 1)])
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mids = V[uniq[:, 0]] + V[uniq[:, 1]]
        mids /= np.linalg.norm(mids, axis=1, keepdims=True)
        m = inv.reshape(3, -1).T + len(V)
        a, b, c = F[:, 0], F[:, 1], F[:, 2]
        ab, bc, ca = m[:, 0], m[:, 1], m[:, 2]
        F = np.concatenate([np.stack([a, ab, ca], 1), np.stack([b, bc, ab], 1), np.stack([c, ca, bc], 1),
                            np.stack([ab, bc, ca], 1)])
        V = np.concatenate([V, mids])
    return V, F


def write_ply(path: str, V: np.ndarray, F: np.ndarray, normals: np.ndarray | None = None) -> None:
    """A binary little-endian PLY with float vertices (and normals) and int32 triangle lists."""
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {len(V)}",
            "property float x", "property float y", "property float z"]
    if normals is not None:
        head += ["property float nx", "property float ny", "property float nz"]
    head += [f"element face {len(F)}", "property list uchar int vertex_indices", "end_header"]
    cols = V if normals is None else np.hstack([V, normals])
    with open(path, "wb") as f:
        f.write(("\n".join(head) + "\n").encode())
        f.write(np.ascontiguousarray(cols, dtype="<f4").tobytes())
        rec = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<i4", 3)])
        rec["n"] = 3
        rec["i"] = F
        f.write(rec.tobytes())


def sphere_on_plane(folder: str, size: int = 1024, subdivisions: int = 5, smooth: bool = False) -> str:
    """A ~20k-triangle sphere on a plane under one point light; returns the XML path."""
    os.makedirs(folder, exist_ok=True)
    V, F = icosphere(subdivisions)
    write_ply(os.path.join(folder, "sphere.ply"), V, F, V if smooth else None)
    xml = f"""<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="2"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{size}"/><integer name="height" value="{size}"/>
      <rfilter type="box"/></film>
  </sensor>
  <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.6, 0.6, 0.6"/></bsdf>
  <shape type="ply" id="sphere">
    <string name="filename" value="sphere.ply"/>
    <transform name="to_world"><translate y="1"/></transform>
    <ref id="white"/>
  </shape>
  <shape type="rectangle" id="floor">
    <transform name="to_world"><rotate x="1" angle="-90"/><scale value="8"/></transform>
    <ref id="white"/>
  </shape>
  <emitter type="point" id="lamp"><point name="position" value="3, 6, 3"/>
    <rgb name="intensity" value="50, 50, 50"/></emitter>
</scene>"""
    path = os.path.join(folder, "sphere_on_plane.xml")
    with open(path, "w") as f:
        f.write(xml)
    return path
