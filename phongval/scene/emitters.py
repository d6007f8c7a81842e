"""Mitsuba's emitters as the seed's lights: a registry of one reader per emitter class."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from .envmap import DEFAULT_ENV_LIGHTS, EnvironmentMap, median_cut, read_envmap, region_samples
from .model import DEFAULT_AREA_LIGHT_SAMPLES, DirectionalLight, PointLight, SpotLight, vector
from .traverse import ParameterReader, matrix4


def _seed_sd_for(cutoff: float, beam_width: float) -> float:
    """The seed-model exponent sd whose (cos theta)^sd is 1/2 half-way along Mitsuba's linear ramp (a documented
    default for switching a Mitsuba spot light to the seed falloff)."""
    mid = 0.5 * (cutoff + beam_width)
    c = math.cos(mid)
    return math.log(0.5) / math.log(c) if 0 < c < 1 else 1.0


@dataclass(frozen=True)
class EmitterOptions:
    """What reading an emitter may depend on: the spot falloff model, the patches per area emitter, the directional
    lights per envmap emitter, and the scene file (for messages)."""
    spot_falloff: str = "mitsuba"
    area_light_samples: int = DEFAULT_AREA_LIGHT_SAMPLES
    env_lights: int = DEFAULT_ENV_LIGHTS
    path: str = ""


@dataclass(frozen=True)
class EmitterReading:
    """What one emitter contributes: lights, an ambient I_AL (3,) or None, notes of what was approximated, and an
    environment map for the rays that miss or None."""
    lights: tuple = ()
    ambient: np.ndarray | None = None
    notes: tuple[str, ...] = ()
    environment: EnvironmentMap | None = None


def _point(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    r = ParameterReader(mi, em, name)
    return EmitterReading((PointLight(name=name, position=vector(list(p["position"])),
                                      intensity=r.rgb("intensity", 1.0)),), None, tuple(r.notes))


def _spot(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    """Mitsuba's spot; a `texture` projected through its cone is replaced by its mean (noted)."""
    r = ParameterReader(mi, em, name)
    tw = matrix4(p["to_world"])
    axis = tw[:3, 2] / np.linalg.norm(tw[:3, 2])
    cutoff = math.radians(float(p["cutoff_angle"]))
    beam = math.radians(float(p["beam_width"]))
    intensity = r.rgb("intensity", 1.0) * r.rgb("texture", 1.0)
    return EmitterReading((SpotLight(name=name, position=vector(tw[:3, 3]), direction=vector(axis), intensity=intensity,
                                     cutoff=cutoff, beam_width=beam, falloff=options.spot_falloff,
                                     sd=_seed_sd_for(cutoff, beam)),), None, tuple(r.notes))


def _directional(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    r = ParameterReader(mi, em, name)
    tw = matrix4(p["to_world"])
    d = tw[:3, 2] / np.linalg.norm(tw[:3, 2])
    return EmitterReading((DirectionalLight(name=name, direction=vector(d), irradiance=r.rgb("irradiance", 1.0)),),
                          None, tuple(r.notes))


def _constant(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    r = ParameterReader(mi, em, name)
    return EmitterReading((), math.pi * r.rgb("radiance", 1.0), tuple(r.notes))  # I_AL = pi L


def _envmap(mi, em, p, name: str, options: EmitterOptions) -> EmitterReading:
    """Mitsuba's envmap: options.env_lights shadowed directional lights, one per median-cut region of the map
    (phongval.scene.envmap), each carrying its region's importance-sampled directions (region_samples), which
    the caster shades with, and the map itself for the camera rays that miss."""
    env = read_envmap(p, name, options.path)
    quad = median_cut(env, options.env_lights)
    dirs, irr = region_samples(env, quad)
    return EmitterReading(tuple(DirectionalLight(name=f"{name}#env{k}", direction=vector(-quad.directions[k]),
                                                 irradiance=vector(quad.irradiance[k]),
                                                 samples=(np.ascontiguousarray(-dirs[k]), np.ascontiguousarray(irr[k])))
                                for k in range(len(quad.directions))), None, (), env)


# Mitsuba emitter class -> reader(mi, emitter, its mi.traverse params, name, options) -> EmitterReading.
# Area emitters are read with their shapes (`read_shapes`).
EMITTER_READERS = {"PointLight": _point, "SpotLight": _spot, "DirectionalEmitter": _directional,
                   "ConstantBackgroundEmitter": _constant, "EnvironmentMapEmitter": _envmap}


_EMITTER_PLUGINS = {"EnvironmentMapEmitter": "envmap", "ConstantBackgroundEmitter": "constant",
                    "DirectionalEmitter": "directional", "PointLight": "point", "SpotLight": "spot",
                    "Projector": "projector", "SunSkyEmitter": "sunsky", "DirectionalArea": "directionalarea"}


def read_emitters(mi, ms, path: str, options: EmitterOptions, notes: list[str]
                   ) -> tuple[tuple, np.ndarray, EnvironmentMap | None]:
    """(lights, ambient I_AL (3,), environment map or None) of every emitter that is not a surface; what was
    approximated goes to `notes`."""
    lights: list = []
    ambient = vector(0.0)
    environment = None
    for ei, em in enumerate(ms.emitters()):
        cls = em.class_name()
        if cls == "AreaLight":
            continue
        name = em.id() or f"emitter{ei}"
        reader = EMITTER_READERS.get(cls)
        if reader is None:
            raise SceneError(f"{path}: emitter {name!r} of type {_EMITTER_PLUGINS.get(cls, cls)} ({cls}) not "
                             f"supported; expected point, spot, directional, constant, envmap or area")
        reading = reader(mi, em, mi.traverse(em), name, options)
        lights.extend(reading.lights)
        notes.extend(reading.notes)
        if reading.ambient is not None:
            ambient = vector(ambient + reading.ambient)
        environment = reading.environment if reading.environment is not None else environment
    return tuple(lights), ambient, environment
