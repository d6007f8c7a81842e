"""The seed's ray caster: camera rays through Mitsuba's pixels, Embree 4 packets and float64 refinement, shadow rays,
and the Phong model of the lecture, evaluated by numba kernels on both cores.

- `camera`: camera rays and the stratified samples of each pixel;
- `raycast`: `RayCaster`, intersection (Embree for triangles, exact float64 for analytic shapes) into a `GBuffer`;
- `lights`: the seed's lights as kernels (attenuation, spot falloffs, (V.R)^n, shadow rays);
- `shading`: per-sample basis terms and their Phong shading;
- `render`: the render modes lit, unlit and wireframe;
- `basis`: the per-pixel Phong basis the fits are linear in; `adaptive`: adaptive supersampling of it;
- `_embree`: the Embree 4 library embreex ships, called in 16-ray packets from numba.

The names below are the public caster API; each is defined in the module named above.
"""

from .adaptive import adaptive_basis
from .basis import Basis, compute_basis
from .camera import camera_rays, pixel_samples, pixel_samples_of, tile_rays
from .lights import specular_power
from .raycast import GBuffer, RayCaster
from .render import render
from .shading import (
                      DEFAULT_TILE_SAMPLES,
                      RENDER_MODES,
                      LightSample,
                      SampleTerms,
                      light_geometry,
                      orient,
                      sample_terms,
                      shade_samples,
)

__all__ = ["RayCaster", "GBuffer", "camera_rays", "tile_rays", "pixel_samples", "pixel_samples_of", "render",
           "RENDER_MODES", "DEFAULT_TILE_SAMPLES", "Basis", "compute_basis", "adaptive_basis", "SampleTerms",
           "sample_terms", "shade_samples", "orient", "light_geometry", "LightSample", "specular_power"]
