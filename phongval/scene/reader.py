"""`load_scene`: a Mitsuba 3 XML scene into phongval's scene model, through Mitsuba itself.

Values are read back with ``mi.traverse`` (never parsed from the XML text), so Mitsuba and the ray caster see the
same numbers; what is not an object's parameter (the integrator's max_depth and hide_emitters, the files a scene
reads through ``<include>``, ``<path>`` and ``$name``) comes from Mitsuba's own parser (``mi.parser``). Reading is
split by concept: the camera and the integrator here, the shapes (phongval.scene.shapes, with
phongval.scene.bsdf_reading for materials and phongval.scene.instances for shape groups) and the emitters
(phongval.scene.emitters)."""

from __future__ import annotations

import os
import re
import warnings

import numpy as np

from .._mitsuba import clean_mitsuba_message, isolated_file_resolver, mitsuba
from ..errors import InputError, SceneError
from .emitters import EmitterOptions, read_emitters
from .envmap import DEFAULT_ENV_LIGHTS
from .files import files_of, parameter_pairs, parse_scene
from .model import DEFAULT_AREA_LIGHT_SAMPLES, SPOT_FALLOFFS, Camera, Scene
from .shapes import read_shapes
from .traverse import matrix4
from .xml import check_sizes


# --------------------------------------------------------------------------------------------- load_scene
def _read_camera(mi, ms, path: str, resolution, notes: list[str]) -> tuple[Camera, int, str]:
    """(camera, the sensor's own samples per pixel, its reconstruction filter's plugin name)."""
    sensors = ms.sensors()
    if not sensors:
        raise SceneError(f"{path}: no sensor; expected one perspective sensor")
    sensor = sensors[0]
    if sensor.class_name() != "PerspectiveCamera":
        raise SceneError(f"{path}: sensor type {sensor.class_name()} not supported; expected perspective")
    sp = mi.traverse(sensor)
    if abs(float(sp["principal_point_offset_x"])) > 0 or abs(float(sp["principal_point_offset_y"])) > 0:
        raise SceneError(f"{path}: sensor principal_point_offset_x/y not supported; expected 0")
    film = sensor.film()
    full = tuple(int(v) for v in film.size())
    crop = tuple(int(v) for v in film.crop_size())
    off = tuple(int(v) for v in film.crop_offset())
    to_world = matrix4(sensor.world_transform())
    rot = to_world[:3, :3]
    scale = np.linalg.norm(rot, axis=0)
    if np.any(np.abs(scale - 1) > 1e-6):
        to_world = to_world.copy()
        to_world[:3, :3] = rot / scale
        notes.append("sensor to_world had a scale; it was removed (Mitsuba ignores it as well)")
    x_fov = sp["x_fov"]
    cam = Camera(to_world=to_world, x_fov=float(x_fov[0] if hasattr(x_fov, "__len__") else x_fov),
                 width=crop[0], height=crop[1], full_width=full[0], full_height=full[1], crop_offset=off,
                 near_clip=float(sp["near_clip"]), far_clip=float(sp["far_clip"]))
    if resolution is not None:
        cam = cam.with_resolution(*resolution)
    rfilter = _FILTERS.get(film.rfilter().class_name(), film.rfilter().class_name())
    if rfilter != "box":
        notes.append(f"film reconstruction filter {rfilter}: both renderers use box instead (pixels must be "
                     f"independent); the reference records the override")
    return cam, int(sensor.sampler().sample_count()), rfilter


_FILTERS = {"BoxFilter": "box", "GaussianFilter": "gaussian", "TentFilter": "tent", "LanczosSincFilter": "lanczos",
            "MitchellNetravaliFilter": "mitchell", "CatmullRomFilter": "catmullrom"}


_SIMPLE = (bool, int, float, str)


_DEPTH_PLUGINS = ("path", "volpath", "volpathmis", "prb", "prb_basic", "prbvolpath", "ptracer")


def _read_integrator(mi, state) -> tuple[str, dict]:
    """(plugin name, parameters) of the scene's integrator, from Mitsuba's own parsed Properties. A path tracer's
    max_depth is Mitsuba's default -1 (unbounded) unless given; hide_emitters defaults to false. A wrapping
    integrator (aov, moment, ...) records the integrator it wraps as `nested`."""
    nodes = [n for n in state.nodes if n.type == mi.ObjectType.Integrator]
    if not nodes:
        return "path", {"max_depth": -1, "hide_emitters": False}  # Mitsuba's default integrator

    def simple(props) -> dict:
        return {k: props[k] for k in props.keys() if isinstance(props[k], _SIMPLE)}

    top = nodes[0]
    name = top.props.plugin_name()
    params = simple(top.props)
    if len(nodes) > 1:
        inner = nodes[1].props
        params["nested"] = inner.plugin_name()
        for k, v in simple(inner).items():
            params.setdefault(k, v)
    if name in _DEPTH_PLUGINS or params.get("nested") in _DEPTH_PLUGINS:
        params["max_depth"] = int(params.get("max_depth", -1))
    params["hide_emitters"] = bool(params.get("hide_emitters", False))
    return name, params


def load_scene(path: str, area_light_samples: int = DEFAULT_AREA_LIGHT_SAMPLES, spot_falloff: str = "mitsuba",
               resolution: tuple[int, int] | None = None, parameters=None, env_lights: int = DEFAULT_ENV_LIGHTS
               ) -> Scene:
    """Load a Mitsuba 3 XML scene into phongval's scene model.

    area_light_samples : patches per area emitter; spot_falloff : falloff model for Mitsuba spot lights
    ("mitsuba" reproduces Mitsuba exactly, "seed" uses (D.L)^sd); resolution : (width, height) override;
    parameters : {name: value} for the scene's `$name` parameters (else each `<default>`); env_lights : directional
    lights standing for an envmap emitter (median cut, phongval.scene.envmap)."""
    if not os.path.isfile(path):
        raise SceneError(f"{path}: scene file not found")
    if area_light_samples < 1:
        raise InputError(f"area light samples: expected >= 1, got {area_light_samples}")
    if spot_falloff not in SPOT_FALLOFFS:
        raise InputError(f"spot falloff: expected one of {', '.join(SPOT_FALLOFFS)}, got {spot_falloff!r}")
    check_sizes(path)
    params = parameter_pairs(parameters)
    mi = mitsuba("scalar_rgb")
    try:
        with isolated_file_resolver(mi):
            ms = mi.load_file(path, optimize=False, **dict(params))
        parsed = parse_scene(mi, path, params)
    except RuntimeError as exc:  # Mitsuba raises RuntimeError for every load failure
        msg = clean_mitsuba_message(exc)
        undefined = re.search(r"undefined parameter: \$(\w+)", msg)
        if undefined:  # a `$name` with no <default>: the value is the user's to give, as with Mitsuba's own -D
            msg += f" (give it a value with -D {undefined.group(1)}=VALUE)"
        raise SceneError(msg if path in msg else f"{path}: {msg}") from None
    notes: list[str] = []
    cam, sample_count, rfilter = _read_camera(mi, ms, path, resolution, notes)
    integ_name, integ_params = _read_integrator(mi, parsed[0])
    shapes = read_shapes(mi, ms, path, area_light_samples, integ_params["hide_emitters"], notes, parsed[0])
    lights, ambient, environment = read_emitters(
        mi, ms, path, EmitterOptions(spot_falloff, area_light_samples, env_lights, path), notes)
    if integ_params["hide_emitters"]:
        notes.append("integrator hide_emitters: the camera sees no emitter; emitting surfaces get K_E = 0 (the "
                     "caster still shows a constant emitter's radiance where camera rays miss, but not an envmap's)")
    if not shapes.meshes and not shapes.quadrics:
        notes.append("scene has no shapes")
    for n in notes:
        warnings.warn(f"{path}: {n}", RuntimeWarning, stacklevel=2)
    return Scene(camera=cam, lights=shapes.area_lights + lights, meshes=shapes.meshes, quadrics=shapes.quadrics,
                 materials=shapes.materials, ambient=ambient, path=os.path.abspath(path), integrator=integ_name,
                 integrator_params=integ_params, source_files=files_of(mi, path, parsed, params), warnings=tuple(notes),
                 sample_count=sample_count, parameters=params, film_filter=rfilter,
                 environment=None if integ_params["hide_emitters"] else environment)
