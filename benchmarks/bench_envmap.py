"""Environment emitters: the lighting error of the median-cut quadrature against N, and the cost per direction.

(a) Lighting error against N: a diffuse sphere on a diffuse plane under a generated sky (a sun 2.5 degrees in
    radius, 30 degrees above the horizon, carrying most of the power, over a sky gradient and a dim ground), at
    160x120. One Mitsuba render of the scene with every BSDF a white Lambertian (phongval's deterministic `direct`
    integrator, 4096 spp in 16 batches) against the caster's diffuse basis (K_D = 1/pi, k = 4) with N = 4 .. 1024
    lights, both weightings (envmap.QUADRATURE_WEIGHTINGS). Prints the RMS relative error, the part of it the
    reference's noise explains, the excess (noise removed), the bias, and the caster's time for
    that image (the fused lit kernel, k = 4).
(b) Issue 13 benchmark 6a: the 1024x1024 lit frame of benchmarks/bench_raycast.py's scene (a 20,480-triangle
    sphere on a plane), shadows on, lit by N = 16, 64 and 256 environment directions, against the same frame under
    its single point light, in the same run. The cost of one light is the frame's time minus that of the same
    frame with no light (primary rays, shading and the misses' lookups alone): per direction (T_N - T_0,env) / N
    against T_point - T_0, both from the same round of timings; and against (T_16 points - T_0) / 16, the same
    point light 16 times over, whose difference is less noisy. Target: at most 1.2x.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_envmap.py [--repeat 5] [--size 1024] [--spp 4096]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from benchmarks.scenes import sphere_on_plane  # noqa: E402
from benchmarks.timing import times  # noqa: E402

__all__ = ["map_directions", "sky_map", "write_map", "env_scene_xml", "SUN_ELEVATION_DEG", "SUN_RADIUS_DEG"]

SUN_ELEVATION_DEG = 30.0
SUN_AZIMUTH_DEG = 40.0
SUN_RADIUS_DEG = 2.5
CURVE_N = (4, 8, 16, 32, 64, 128, 256, 512, 1024)
FRAME_N = (16, 64, 256)


def map_directions(width: int, height: int) -> np.ndarray:
    """(H, W, 3) float64: the direction of each texel in the map's frame, Mitsuba's convention (row j at theta =
    pi j / (H - 1), column i at phi = 2 pi (i + 1/2) / W; (sin phi sin theta, cos theta, -cos phi sin theta))."""
    th = (np.pi * np.arange(height) / (height - 1))[:, None]
    ph = (2 * np.pi * (np.arange(width) + 0.5) / width)[None, :]
    return np.stack(np.broadcast_arrays(np.sin(ph) * np.sin(th), np.cos(th) + 0 * ph, -np.cos(ph) * np.sin(th)), -1)


def sky_map(width: int = 256, height: int = 129, sun: bool = True, sun_radius_deg: float = SUN_RADIUS_DEG,
            sun_radiance: float = 2000.0) -> np.ndarray:
    """A real-looking HDR sky, (H, W, 3) float32 linear RGB: a blue gradient brighter towards the horizon above,
    a dim brown ground below, and a sun disc (smooth edge) of radiance `sun_radiance` x (1, 0.93, 0.8)."""
    d = map_directions(width, height)
    up = d[..., 1]
    sky = np.array([0.30, 0.50, 1.00])[None, None, :] * (0.35 + 0.65 * (1 - np.clip(up, 0, 1)) ** 2)[..., None]
    ground = np.array([0.12, 0.10, 0.08])[None, None, :] * np.ones_like(up)[..., None]
    img = np.where((up >= 0)[..., None], sky, ground)
    if sun:
        el, az = math.radians(SUN_ELEVATION_DEG), math.radians(SUN_AZIMUTH_DEG)
        s = np.array([math.cos(el) * math.sin(az), math.sin(el), -math.cos(el) * math.cos(az)])
        ang = np.arccos(np.clip(d @ s, -1, 1))
        edge = np.clip((math.radians(sun_radius_deg) - ang) / math.radians(0.5 * sun_radius_deg) + 0.5, 0, 1)
        img = img + sun_radiance * np.array([1.0, 0.93, 0.8])[None, None, :] * edge[..., None]
    return img.astype(np.float32)


def write_map(path: str, img: np.ndarray) -> str:
    from phongval.imageio import write_image

    write_image(path, np.asarray(img, np.float32))
    return path


def env_scene_xml(folder: str, map_file: str, *, shapes: str = "sphere_plane", width: int = 160, height: int = 120,
                  rotate_y: float = 0.0, scale: float = 1.0, rho_sphere=(0.7, 0.5, 0.3), rho_floor=(0.5, 0.5, 0.5),
                  emitter: str | None = None, origin=(0, 2.2, 5.5), target=(0, 0.7, 0), up=(0, 1, 0),
                  fov: float = 45.0, name: str = "env_scene.xml") -> str:
    """A Mitsuba scene lit by the envmap `map_file` (or by the `emitter` XML given instead): shapes
    "sphere_plane" (a unit sphere at y = 1 on an 8 x 8 floor at y = 0), "plane" (the floor alone) or "none".
    Returns the XML path."""
    rs = ", ".join(str(v) for v in rho_sphere)
    rf = ", ".join(str(v) for v in rho_floor)
    geo = {
        "none": "",
        "plane": f"""<shape type="rectangle" id="floor"><transform name="to_world"><rotate x="1" angle="-90"/>
      <scale value="4"/></transform><bsdf type="diffuse" id="floor_clay"><rgb name="reflectance" value="{rf}"/>
      </bsdf></shape>""",
    }
    geo["sphere_plane"] = f"""<shape type="sphere" id="ball"><point name="center" value="0, 1, 0"/>
      <float name="radius" value="1"/><bsdf type="diffuse" id="clay"><rgb name="reflectance" value="{rs}"/></bsdf>
    </shape>
    {geo["plane"]}"""
    em = emitter or f"""<emitter type="envmap" id="sky"><string name="filename" value="{map_file}"/>
      <float name="scale" value="{scale}"/><transform name="to_world"><rotate y="1" angle="{rotate_y}"/></transform>
    </emitter>"""
    o = ", ".join(str(v) for v in origin)
    t = ", ".join(str(v) for v in target)
    u = ", ".join(str(v) for v in up)
    xml = f"""<scene version="3.0.0">
  <integrator type="direct"/>
  <sensor type="perspective"><float name="fov" value="{fov}"/>
    <transform name="to_world"><lookat origin="{o}" target="{t}" up="{u}"/></transform>
    <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
    <film type="hdrfilm"><integer name="width" value="{width}"/><integer name="height" value="{height}"/>
      <rfilter type="box"/></film>
  </sensor>
  {geo[shapes]}
  {em}
</scene>"""
    path = os.path.join(folder, name)
    with open(path, "w") as f:
        f.write(xml)
    return path


def _fmt(ts: np.ndarray, unit: float = 1e3) -> str:
    return f"{np.median(ts) * unit:8.1f} [{ts.min() * unit:.1f}-{ts.max() * unit:.1f}]"


def curve(folder: str, spp: int, repeat: int) -> None:
    from phongval.analysis.lighting import lighting_error, white_params
    from phongval.caster import RayCaster, render
    from phongval.reference import ReferenceCache
    from phongval.scene import load_scene
    from phongval.scene.envmap import QUADRATURE_WEIGHTINGS

    xml = env_scene_xml(folder, write_map(os.path.join(folder, "sky.exr"), sky_map()))
    cache = ReferenceCache(os.path.join(folder, "cache"))
    print(f"(a) lighting error against N: {os.path.basename(xml)} 160x120, sky 256x129 (sun {SUN_RADIUS_DEG} deg, "
          f"{SUN_ELEVATION_DEG} deg up); white-Lambertian Mitsuba direct reference {spp} spp in 16 batches; "
          f"caster k = 4")
    t0 = time.perf_counter()
    lighting_error(load_scene(xml, env_lights=4), supersample=4, spp=spp, batches=16, cache=cache)
    print(f"reference rendered in {time.perf_counter() - t0:.1f} s (reused below from the cache)")
    print(f"{'weighting':>9} {'N':>5} {'rms':>8} {'noise':>8} {'excess':>8} {'bias':>8}   caster ms, median [range]")
    for weighting in QUADRATURE_WEIGHTINGS:
        for n in CURVE_N:
            scene = load_scene(xml, env_lights=n)
            if weighting != scene_weighting():
                scene = _reweighted(scene, xml, n, weighting)
            caster = RayCaster(scene)
            err = lighting_error(scene, supersample=4, spp=spp, batches=16, cache=cache, caster=caster)
            white = white_params(scene)
            ts = times(lambda: render(scene, params=white, supersample=4, caster=caster), repeat)
            print(f"{weighting:>9} {n:5d} {err.rms:8.4f} {err.noise:8.4f} {err.excess:8.4f} {err.bias:+8.4f}   "
                  f"{_fmt(ts)}")


def scene_weighting() -> str:
    from phongval.scene.envmap import DEFAULT_WEIGHTING

    return DEFAULT_WEIGHTING


def _reweighted(scene, xml: str, n: int, weighting: str):
    """The scene with its environment lights rebuilt with another weighting (load_scene uses the default)."""
    from phongval.scene import DirectionalLight
    from phongval.scene.envmap import median_cut

    env = scene.environment
    quad = median_cut(env, n, weighting)
    others = tuple(lt for lt in scene.lights if not lt.name.startswith(f"{env.name}#env"))
    lights = tuple(DirectionalLight(name=f"{env.name}#env{k}", direction=-quad.directions[k],
                                    irradiance=quad.irradiance[k]) for k in range(n))
    return dataclasses.replace(scene, lights=others + lights)


def frame(folder: str, size: int, repeat: int) -> None:
    from phongval.caster import RayCaster, render
    from phongval.scene import load_scene

    xml = sphere_on_plane(os.path.join(folder, "frame"), size=size)
    with open(xml) as f:
        text = f.read()
    start = text.index('<emitter type="point"')
    stop = text.index("</emitter>", start) + len("</emitter>")
    write_map(os.path.join(folder, "frame", "sky.exr"), sky_map())
    env_xml = os.path.join(folder, "frame", "sphere_on_plane_env.xml")
    with open(env_xml, "w") as f:
        f.write(text[:start] + '<emitter type="envmap" id="sky"><string name="filename" value="sky.exr"/></emitter>'
                + text[stop:])
    point = load_scene(xml)
    caster = RayCaster(point)
    scenes = {"point light": point, "point light x16": dataclasses.replace(point, lights=point.lights * 16),
              "no light": dataclasses.replace(point, lights=())}
    for n in FRAME_N:
        scenes[f"N = {n}"] = load_scene(env_xml, env_lights=n)
    scenes["envmap, no light"] = dataclasses.replace(scenes[f"N = {FRAME_N[0]}"], lights=())
    print(f"\n(b) benchmark 6a: {size}x{size} lit frame, 20,480-triangle sphere on a plane, shadows on, k = 1; "
          f"{repeat} rounds after a warm-up, each round timing every frame in turn (the machine is shared: the "
          f"rounds see the same load); ms, median [range]")
    for s in scenes.values():
        render(s, caster=caster)  # warm-up
    times = {k: [] for k in scenes}
    for _ in range(repeat):
        for k, s in scenes.items():
            t = time.perf_counter()
            render(s, caster=caster)
            times[k].append(time.perf_counter() - t)
    t = {k: np.array(v) for k, v in times.items()}
    # per round: the single-light pass and each per-direction cost, so a round's load cancels in the ratio
    one = t["point light"] - t["no light"]
    one16 = (t["point light x16"] - t["no light"]) / 16  # the same pass 16 times: less noise in the difference
    for k in ("point light", "point light x16", "no light", "envmap, no light"):
        print(f"{k:>17}: frame {_fmt(t[k])}")
    print(f"single-light pass: point light - no light {_fmt(one)};  (x16 - no light) / 16 {_fmt(one16)}")
    for n in FRAME_N:
        per = (t[f"N = {n}"] - t["envmap, no light"]) / n
        r1, r16 = per / one, per / one16
        print(f"{'N = ' + str(n):>17}: frame {_fmt(t[f'N = {n}'])};  per direction {_fmt(per)};  "
              f"/ single-light pass {np.median(r1):.2f} [{r1.min():.2f}-{r1.max():.2f}], "
              f"/ x16 pass {np.median(r16):.2f} [{r16.min():.2f}-{r16.max():.2f}]")
    # the fastest of each frame is the one least disturbed by the other users of the machine
    fast = (t["point light x16"].min() - t["no light"].min()) / 16
    print(f"fastest frames: per point light {fast * 1e3:.1f} ms (x16), per direction " + ", ".join(
        f"N = {n}: {(t[f'N = {n}'].min() - t['envmap, no light'].min()) / n * 1e3:.1f} ms "
        f"({(t[f'N = {n}'].min() - t['envmap, no light'].min()) / n / fast:.2f}x)" for n in FRAME_N))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--spp", type=int, default=4096)
    ap.add_argument("--only", choices=("curve", "frame"), default=None)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-envmap-") as tmp:
        if args.only in (None, "curve"):
            curve(tmp, args.spp, args.repeat)
        if args.only in (None, "frame"):
            frame(tmp, args.size, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
