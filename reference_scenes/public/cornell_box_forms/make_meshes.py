"""Writes assets/meshes/ from ../cornell_box.xml: the floor as a serialized mesh (format version 4, as Mitsuba's
serialized plugin documents it), the back wall and the large box as OBJ, the small box as PLY (Mitsuba's own
writer). Vertices are Mitsuba's world-space buffers, so the meshes need no to_world. Run from anywhere:

    /work/main/.venv/bin/python reference_scenes/public/cornell_box_forms/make_meshes.py
"""

import os
import struct
import zlib

import mitsuba as mi
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "assets", "meshes")


def write_obj(path: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    """vertices (V, 3) float, faces (F, 3) int, 0-based; OBJ indices are 1-based."""
    with open(path, "w") as fh:
        fh.write(f"# {os.path.basename(path)}: written by make_meshes.py from ../../cornell_box.xml\n")
        fh.writelines(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in vertices)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)


def write_serialized(path: str, name: str, vertices: np.ndarray, faces: np.ndarray) -> None:
    """One mesh in the serialized format, version 4: uint16 0x041C, uint16 4, then a zlib stream of uint32 flags
    (0x1000: single precision), the null-terminated name, uint64 V, uint64 F, V x 3 float32 positions and F x 3
    uint32 indices; the file ends with the offset table (uint64 0) and the mesh count (uint32 1)."""
    body = (struct.pack("<I", 0x1000) + name.encode() + b"\0" + struct.pack("<QQ", len(vertices), len(faces))
            + np.ascontiguousarray(vertices, dtype="<f4").tobytes()
            + np.ascontiguousarray(faces, dtype="<u4").tobytes())
    with open(path, "wb") as fh:
        fh.write(struct.pack("<HH", 0x041C, 4) + zlib.compress(body) + struct.pack("<QI", 0, 1))


def main() -> None:
    mi.set_variant("scalar_rgb")
    scene = mi.load_file(os.path.join(HERE, "..", "cornell_box.xml"), optimize=False)
    shapes = {s.id(): s for s in scene.shapes()}

    def arrays(sid):
        s = shapes[sid]
        return (np.array(s.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3),
                np.array(s.faces_buffer(), dtype=np.int64).reshape(-1, 3))

    os.makedirs(OUT, exist_ok=True)
    write_serialized(os.path.join(OUT, "floor.serialized"), "floor", *arrays("floor"))
    write_obj(os.path.join(OUT, "back.obj"), *arrays("back"))
    write_obj(os.path.join(OUT, "largebox.obj"), *arrays("large-box"))
    shapes["small-box"].write_ply(os.path.join(OUT, "smallbox.ply"))


if __name__ == "__main__":
    main()
