"""The validation pipeline: one place where the stages are composed.

    Scene --reference--> Reference --correspondence--> Correspondence
    Scene --caster/shading--> Basis --fitting--> FitResult --analysis--> Departure --report--> files, fit.json

`validate(scene_path, out, config)` runs every stage for one scene and publishes its report folder whole;
`fit(scene_path, config)` stops after the fits. Both take a frozen `ValidateConfig` (scene, reference, caster,
fit and report options, each with its default defined once, in `options`) and return data: nothing here prints.
The command line (phongval.cli), the batch runner (phongval.batch) and the time study build a config and call these.
Stage notices go to the `phongval` logger; long work reports through an optional `progress(label)` factory that
returns a `(done, total)` callback.

- `options`: the option dataclasses; `results`: FitRun and ValidationResult;
- `stages`: scene, reference, basis and fits; `spp_auto`: the doublings of `--spp auto` and their stopping rule;
- `export`: fitted.xml, its Mitsuba render and the transport-aware fit; `bsdf_view`: the BSDF-space view;
- `pages`: departures, pages, index, MTL and fit.json; `validate`: `validate` and `validate_many`;
- `reuse`: run keys; `publish`: staging folders published whole; `provenance`: what made a report.

The names below are the public pipeline API.
"""

from .options import (
                      AUTO_START_SPP,
                      CasterOptions,
                      FitOptions,
                      Progress,
                      ReferenceOptions,
                      ReportOptions,
                      SceneOptions,
                      ValidateConfig,
)
from .provenance import provenance
from .results import FitRun, ValidationResult
from .reuse import run_key, up_to_date
from .spp_auto import auto_reference
from .stages import fit_document, fit_json, fit_scene, load, reference_for, scene_label
from .validate import fit, validate, validate_many

__all__ = ["SceneOptions", "ReferenceOptions", "CasterOptions", "FitOptions", "ReportOptions", "ValidateConfig",
           "FitRun", "ValidationResult", "Progress", "load", "reference_for", "fit", "fit_document", "validate",
           "run_key", "up_to_date", "scene_label", "provenance", "validate_many", "fit_scene", "fit_json",
           "auto_reference", "AUTO_START_SPP"]
