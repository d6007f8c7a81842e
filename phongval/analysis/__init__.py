"""Where and how much Phong departs, measured.

- `departure`: residuals, sigma maps, angle bins and image metrics per material, and the exact split;
- `lighting`: the caster's light model against Mitsuba's lighting on a white-Lambertian copy of the scene;
- `spp`: error against run time, and the equal-error crossover with Mitsuba;
- `study`: the time study (error against run time of both renderers and of the fit);
- `sweeps`: a batch sweep's fitted parameters as series.

The figures are phongval.plots'. The names below are the public analysis API.
"""

from .departure import Departure, angle_bins, exact_split, flip_map, image_metrics, material_departure, pixel_angles
from .lighting import LightingError, compare_lighting, lighting_error
from .spp import crossover_sentence, crossover_spp, spp_history
from .study import study_markdown, study_time
from .sweeps import SweepSeries, sweep_series

__all__ = ["Departure", "angle_bins", "exact_split", "flip_map", "image_metrics", "material_departure",
           "pixel_angles", "LightingError", "compare_lighting", "lighting_error", "crossover_sentence",
           "crossover_spp", "spp_history", "study_markdown", "study_time", "SweepSeries", "sweep_series"]
