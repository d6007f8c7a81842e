"""What a material's analysis and page need, so that no run pays for what a material cannot use:

- "full": Phong departs beyond the reference's noise and the material's BSDF has a lobe Phong may not reproduce:
  everything;
- "transport": Phong departs beyond the noise, but the BSDF is Lambertian, which Phong's K_D term reproduces
  exactly in BSDF space (K_D = rho/pi): the departure is the scene's light transport (interreflection, an area or
  environment light), which no lobe can fix, so the model family and the BSDF-space view, which compare lobes,
  are left out;
- "short": Phong reproduces the material within the noise (fitting.summary.within_noise): the analyses that
  explain a departure have none to explain, and the page keeps the verdict, the comparison, the parameters with
  their intervals and every table of numbers;
- `--full` (ReportOptions.full) gives every material everything.

Each page names what it left out, and fit.json's materials.<name>.report records it."""

from __future__ import annotations

from dataclasses import dataclass

from ..fitting.fit import FitResult
from ..fitting.summary import NOISE_VERDICT, within_noise

__all__ = ["LOBE_ANALYSES", "DEPARTURE_ANALYSES", "Needs", "needs"]

LOBE_ANALYSES = ("the model family", "the BSDF-space view")  # what compares lobes
DEPARTURE_ANALYSES = ("residuals by angle", "the corner plot", "error against run time")  # what explains a departure


@dataclass(frozen=True)
class Needs:
    """page: "full", "transport" or "short" (the module docstring); reason: why, in words."""
    page: str
    reason: str

    @property
    def lobes(self) -> bool:
        """The model family and the BSDF-space view."""
        return self.page == "full"

    @property
    def departure(self) -> bool:
        """Residuals by angle, the corner plot and error against run time."""
        return self.page != "short"

    @property
    def left_out(self) -> tuple[str, ...]:
        return (() if self.lobes else LOBE_ANALYSES) + (() if self.departure else DEPARTURE_ANALYSES)

    def to_dict(self) -> dict:
        return {"page": self.page, "reason": self.reason, "left_out": list(self.left_out)}


def needs(fit: FitResult, lambertian: bool, full: bool = False) -> Needs:
    """What this material needs; lambertian: its BSDF is a diffuse (Lambertian) one; full: --full."""
    chi = float(fit.chi2["reduced_chi2_noise_only"])
    if full:
        return Needs("full", "--full: every analysis for every material")
    if within_noise(fit):
        return Needs("short", f"Phong reproduces the material within the noise (noise-only reduced chi-square "
                              f"{chi:.3g} <= {NOISE_VERDICT:g}), so " + ", ".join(LOBE_ANALYSES + DEPARTURE_ANALYSES)
                     + " are left out; --full draws them")
    departs = f"Phong departs beyond the noise (noise-only reduced chi-square {chi:.3g} > {NOISE_VERDICT:g})"
    if lambertian:
        return Needs("transport", departs + ", but the BSDF is Lambertian, which Phong's K_D reproduces exactly in "
                                  "BSDF space: the departure is the scene's light transport, which no lobe fixes, so "
                                  + " and ".join(LOBE_ANALYSES) + " are left out; --full draws them")
    return Needs("full", departs)
