"""The material itself, in BSDF space: the physical BSDF (Mitsuba's own ``bsdf.eval``) beside Phong lobes.

- `lobes`: the model family's lobes (classic, normalised, Blinn-Phong, Phong with Schlick's Fresnel), `PhongLobe`;
- `physical`: `PhysicalBsdf`, a Mitsuba BSDF object as a lobe function;
- `quadrature`: the (viewer, light) quadrature over both hemispheres, and lobes tabulated on it;
- `intrinsic`: each model's best fit in BSDF space (Ngan et al. 2005's metric) and the residual of any lobe;
- `views`: the lobe table of the seed, directional albedo and the (theta_h, theta_d) residual, as data;
- `conversion`: roughness to shininess (Walter et al. 2007), measured.

The figures are phongval.plots'. The names below are the public BSDF-space API.
"""

from .conversion import ConversionResult, mirror_phong_exponent, roughness_conversion, walter_blinn_exponent
from .intrinsic import IntrinsicFit, LobeResidual, intrinsic_fit, intrinsic_fits, lobe_residual
from .lobes import GRAZING_DEG, MODELS, SEED_INCIDENCES_DEG, LobeFunction, PhongLobe, phong_lobe_from_params
from .physical import PhysicalBsdf, mitsuba_bsdf, physical_bsdf, physical_bsdfs
from .quadrature import BsdfTable, Quadrature, fit_quadrature, tabulate
from .views import (
                    AlbedoCurve,
                    HalfDiffResidual,
                    LobeSlices,
                    directional_albedo,
                    halfdiff_angles,
                    halfdiff_residual,
                    lobe_slices,
                    observed_ranges,
)

__all__ = [
    "MODELS", "GRAZING_DEG", "SEED_INCIDENCES_DEG", "LobeFunction",
    "PhysicalBsdf", "physical_bsdf", "physical_bsdfs", "mitsuba_bsdf",
    "PhongLobe", "phong_lobe_from_params",
    "Quadrature", "fit_quadrature", "BsdfTable", "tabulate",
    "IntrinsicFit", "intrinsic_fit", "intrinsic_fits", "LobeResidual", "lobe_residual",
    "LobeSlices", "lobe_slices", "observed_ranges",
    "AlbedoCurve", "directional_albedo",
    "HalfDiffResidual", "halfdiff_residual", "halfdiff_angles",
    "walter_blinn_exponent", "mirror_phong_exponent", "ConversionResult", "roughness_conversion",
]
