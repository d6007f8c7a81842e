"""The scene: the frozen scene model and how Mitsuba 3 XML becomes it.

- `model`: Camera, the lights, TriangleMesh, Quadric, PhongParams, Material, Scene (values, no Mitsuba);
- `reader`: `load_scene`, the camera and the integrator, composing
  `shapes` (meshes, quadrics, area-light patches; `instances` for shape groups), `bsdf_reading` (each BSDF's
  parameters and Phong starting values, through `traverse`) and `emitters` (a registry of one reader per emitter
  class; `envmap` for environment maps, `area_lights` for area emitters);
- `files`: the files a scene reads, found as Mitsuba finds them (`resolve`, the one resolver), and their digests;
- `xml`: the one place that reads or edits a scene's XML text (includes inlined, fitted and white-Lambertian
  copies, batch variants).

The names below are the public scene API; each is defined in the module named above.
"""

from .area_lights import area_light_patches
from .bsdf_reading import BSDFReading, phong_from_bsdf, read_bsdf
from .emitters import EMITTER_READERS, EmitterOptions, EmitterReading
from .files import file_digest, referenced_files
from .instances import ShapeInstance, group_shapes, instance_groups
from .model import (
                    DEFAULT_AREA_LIGHT_SAMPLES,
                    SPOT_FALLOFFS,
                    Camera,
                    DirectionalLight,
                    Material,
                    PhongParams,
                    PointLight,
                    Quadric,
                    Scene,
                    SpotLight,
                    TriangleMesh,
                    x_fov_from,
)
from .reader import load_scene

__all__ = [
    "Camera", "PointLight", "SpotLight", "DirectionalLight", "TriangleMesh", "Quadric", "PhongParams", "Material",
    "Scene", "load_scene", "x_fov_from", "SPOT_FALLOFFS", "DEFAULT_AREA_LIGHT_SAMPLES", "BSDFReading",
    "phong_from_bsdf", "read_bsdf", "referenced_files", "file_digest", "area_light_patches", "EmitterOptions",
    "EmitterReading", "EMITTER_READERS", "group_shapes", "instance_groups", "ShapeInstance",
]
