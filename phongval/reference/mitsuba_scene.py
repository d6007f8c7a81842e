"""The scene as Mitsuba renders it for phongval: loaded through Mitsuba, with the sensor rebuilt from phongval's camera.

The sensor is replaced by one built from phongval's Camera (same to_world, x_fov, clip planes, film size and crop)
with a box reconstruction filter (pixels independent: a pixel is the box integral over its area); every change to
the scene's own settings is recorded as an override."""

from __future__ import annotations

import numpy as np

from .._mitsuba import clean_mitsuba_message, isolated_file_resolver
from ..errors import InputError
from ..scene.model import Scene


def sensor_dict(mi, scene: Scene, sampler: dict) -> dict:
    cam = scene.camera
    film = {"type": "hdrfilm", "width": cam.full_width, "height": cam.full_height, "rfilter": {"type": "box"},
            "pixel_format": "rgb", "component_format": "float32"}
    if (cam.width, cam.height) != (cam.full_width, cam.full_height):
        film.update(crop_offset_x=cam.crop_offset[0], crop_offset_y=cam.crop_offset[1], crop_width=cam.width,
                    crop_height=cam.height)
    return {"type": "perspective", "fov": float(cam.x_fov), "fov_axis": "x",
            "to_world": mi.ScalarTransform4f(np.asarray(cam.to_world, dtype=np.float64)),
            "near_clip": float(cam.near_clip), "far_clip": float(cam.far_clip), "film": film, "sampler": sampler}


def load_mitsuba_scene(mi, scene: Scene):
    """The Mitsuba scene of `scene`, with the same load-time parameters, its `<path>`s kept out of the resolver."""
    try:
        with isolated_file_resolver(mi):
            return mi.load_file(scene.path, optimize=False, **dict(scene.parameters))
    except Exception as exc:  # noqa: BLE001 - Mitsuba raises RuntimeError for every load failure
        raise InputError(f"{scene.path}: {clean_mitsuba_message(exc)}") from None


def scene_overrides(ms, integrator: str, spp: int) -> list[str]:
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


def mitsuba_scene_and_sensor(mi, scene: Scene, spp: int):
    """(Mitsuba scene, sensor) of `scene` as its references render it: the scene loaded as render_reference loads
    it, and the sensor built from phongval's camera (box filter, independent sampler at `spp`). For renderers
    that render the same scene many times (phongval.fitting.transport)."""
    return load_mitsuba_scene(mi, scene), mi.load_dict(sensor_dict(mi, scene, {"type": "independent",
                                                                                 "sample_count": int(spp)}))
