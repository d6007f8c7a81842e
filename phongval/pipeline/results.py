"""What the pipeline returns: a scene's fits (FitRun) and a validated scene (ValidationResult)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..caster.basis import Basis
from ..fitting.fit import FitResult
from ..reference.correspondence import Correspondence
from ..reference.image import Reference
from ..scene.model import Scene


# ------------------------------------------------------------------------------------------------------ results
@dataclass(frozen=True)
class FitRun:
    """The fits of one scene. fits : {material: FitResult}; skipped : {material: why it was not fitted}."""
    scene: Scene
    reference: Reference
    integrator: str
    fits: dict[str, FitResult]
    skipped: dict[str, str]
    basis: Basis
    basis_seconds: float
    adaptive: dict | None = None


@dataclass(frozen=True)
class ValidationResult:
    """A validated scene: `document` is its fit.json (the data every summary is formatted from); `reused` when the
    folder already held the results of the same inputs and nothing was redone. fits, departures and
    correspondence are the live objects of a fresh run (empty or None when reused)."""
    scene_path: str
    label: str
    out: str
    document: dict
    reused: bool
    fits: dict = field(default_factory=dict)
    departures: dict = field(default_factory=dict)
    correspondence: Correspondence | None = None

    @property
    def index_entries(self) -> list[dict]:
        return self.document["index_entries"]

    def culprits(self) -> dict[str, str]:
        """Each fitted material's culprit (fit.json's materials.<name>.verdict.culprit, phongval.analysis.culprit):
        none, material, transport, both or undetermined; "-" for a fit.json written before verdicts were."""
        return {n: (m.get("verdict") or {}).get("culprit", "-") for n, m in self.document["materials"].items()}

    def departures_above(self, fraction: float) -> dict[str, float]:
        """The materials whose sigma_model / signal (the index's ranking) exceeds `fraction`, with that value."""
        out = {}
        for e in self.index_entries:
            v = e.get("departure_value")
            if v is not None and v > fraction:
                out[e["material"]] = v
        return out

    @property
    def correspondence_passed(self) -> bool:
        return bool(self.document["correspondence"].get("passed", True))
