"""Mitsuba 3 as the measurement: references with their noise, the cache, and the correspondence check.

- `image`: `Reference`, the mean of B batches and the variance of that mean; `combine_references`;
- `render`: `render_reference`, in batches, with the scene's settings overridden where correspondence needs it
  (`mitsuba_scene`) and phongval's deterministic `direct` integrator (`direct`);
- `cache`: the content-addressed cache and the reference EXR format;
- `correspondence`: Mitsuba's AOVs against the caster's G-buffer;
- `noise`: the reference's noise model (the variance the fit assumes);
- `phong_bsdf`: the seed's Phong as a Mitsuba BSDF plugin (`phongval_phong`); `phong_albedo`: its albedo;
- `textures`: Mitsuba's textures evaluated at the caster's own hits.

The names below are the public reference API; each is defined in the module named above.
"""

from .cache import ReferenceCache, default_cache_dir, load_reference, save_reference
from .correspondence import NORMAL_TOLERANCE, POSITION_TOLERANCE, Correspondence, check_correspondence, render_aov
from .image import DEFAULT_MAX_DEPTH, INTEGRATORS, Reference, combine_references, default_integrator, request_key
from .mitsuba_scene import mitsuba_scene_and_sensor
from .render import REFERENCE_FORMAT, batch_key, render_reference

__all__ = ["Reference", "ReferenceCache", "render_reference", "combine_references", "render_aov", "Correspondence",
           "check_correspondence", "INTEGRATORS", "default_integrator", "default_cache_dir", "load_reference",
           "save_reference", "REFERENCE_FORMAT", "DEFAULT_MAX_DEPTH", "POSITION_TOLERANCE", "NORMAL_TOLERANCE",
           "mitsuba_scene_and_sensor", "request_key", "batch_key"]
