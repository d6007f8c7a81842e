"""Many meshes against one: a scene of 100 small PLY icospheres (10 x 10 on a plane) and the same triangles as one
PLY mesh, written as Mitsuba XML and loaded through phongval's whole loading path. Times, in the same run, the
scene load, the 512x512 lit frame (shadows on) and the Phong basis at k = 4, medians and ranges over repeats, and
prints each ratio many / one (issue 13: within 1.5x).

    bash tools/env.sh python benchmarks/bench_many_meshes.py [--repeat 5] [--size 512]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from benchmarks.scenes import icosphere, write_ply  # noqa: E402
from benchmarks.timing import times  # noqa: E402

GRID = 10  # 10 x 10 = 100 meshes


def write_scenes(folder: str, size: int) -> tuple[str, str]:
    """(many.xml, one.xml): the same 100 spheres as 100 PLY files or one."""
    V, F = icosphere(2)  # 320 triangles each
    r = 0.3
    parts, faces, base = [], [], 0
    shapes = []
    for i in range(GRID):
        for j in range(GRID):
            c = np.array([(i - GRID / 2 + 0.5) * 0.8, r, (j - GRID / 2 + 0.5) * 0.8])
            Vi = V * r + c
            name = f"s{i}_{j}.ply"
            write_ply(os.path.join(folder, name), Vi, F)
            shapes.append(f'<shape type="ply" id="m{i}_{j}"><string name="filename" value="{name}"/><ref id="w"/>'
                          f'</shape>')
            parts.append(Vi)
            faces.append(F + base)
            base += len(Vi)
    write_ply(os.path.join(folder, "all.ply"), np.concatenate(parts), np.concatenate(faces))
    head = f"""<scene version="3.0.0"><integrator type="direct"/>
  <sensor type="perspective"><float name="fov" value="50"/>
    <transform name="to_world"><lookat origin="0, 6, 7" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{size}"/><integer name="height" value="{size}"/>
      <rfilter type="box"/></film></sensor>
  <bsdf type="diffuse" id="w"><rgb name="reflectance" value="0.6"/></bsdf>
  <shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/><scale value="8"/>
    </transform><ref id="w"/></shape>
  <emitter type="point" id="lamp"><point name="position" value="3, 8, 3"/><rgb name="intensity" value="80"/>
  </emitter>"""
    many, one = os.path.join(folder, "many.xml"), os.path.join(folder, "one.xml")
    with open(many, "w") as f:
        f.write(head + "\n".join(shapes) + "</scene>")
    with open(one, "w") as f:
        f.write(head + '<shape type="ply" id="all"><string name="filename" value="all.ply"/><ref id="w"/></shape>'
                       "</scene>")
    return many, one


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--size", type=int, default=512)
    args = ap.parse_args(argv)
    from phongval.caster import RayCaster, compute_basis, render
    from phongval.scene import load_scene

    folder = tempfile.mkdtemp(prefix="phongval-bench-meshes-")
    paths = write_scenes(folder, args.size)
    res = {}
    for label, path in zip(("many", "one"), paths):
        scene = load_scene(path)
        caster = RayCaster(scene)
        res[label] = {"meshes": len(scene.meshes), "triangles": sum(len(m.faces) for m in scene.meshes),
                      "load": times(lambda: load_scene(path), args.repeat),
                      "lit frame": times(lambda: render(scene, "lit", caster=caster), args.repeat),
                      "basis k=4": times(lambda: compute_basis(scene, supersample=4, caster=caster), args.repeat)}
    for label in ("many", "one"):
        print(f"{label}: {res[label]['meshes']} meshes, {res[label]['triangles']} triangles")
    print(f"{'stage':12s} {'many s (median, range)':>30s} {'one s (median, range)':>30s} {'many / one':>10s}")
    for stage in ("load", "lit frame", "basis k=4"):
        a, b = res["many"][stage], res["one"][stage]
        print(f"{stage:12s} {np.median(a):12.4f} ({a.min():.4f}-{a.max():.4f}) {np.median(b):12.4f} "
              f"({b.min():.4f}-{b.max():.4f}) {np.median(a) / np.median(b):10.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
