"""Known answers about the bundled scenes, shared by the tests, the benchmarks and the tools (one copy of each).

The answers are read from each scene's XML alone (its own statement of its BSDFs, lights and integrator), not
through phongval's scene loader, so a test comparing a fit with them compares two independent things.
"""

from __future__ import annotations

from .scene.xml import parse_xml_file

__all__ = ["KD_RTOL", "DELTA_EMITTERS", "phong_exact_materials", "EXTREME_EXACT", "DEPARTS", "diagnoses"]

KD_RTOL = 5e-3  # issue 12 item 3: where Phong is exact, K_D = rho / pi within 0.5%
DELTA_EMITTERS = {"point", "spot", "directional"}
DEPARTS = 2.0  # noise-only reduced chi-square above which a fit reports that the model departs from the data

# The Phong-exact materials of reference_scenes/extreme/ (diffuse under delta lights, direct integrator): {scene:
# {material: rho}}. Not here, because Mitsuba's float32 reference is what departs (README, "Stiff and extreme
# cases"): scale_tiny.xml's ground, narrow_spot.xml, and sharp_conductor.xml's mirror.
EXTREME_EXACT = {"grazing.xml": {"ground": 0.5}, "light_touching.xml": {"ground": 0.5},
                 "far_light.xml": {"ground": 0.5, "clay": 0.6}, "scale_tiny.xml": {"clay": 0.7},
                 "scale_huge.xml": {"ground": 0.5, "clay": 0.7},
                 "black_white.xml": {"ground": 0.5, "white": 1.0, "black": 0.0},
                 "dynamic_range.xml": {"clay": 0.6}, "degenerate_mesh.xml": {"clay": 0.5},
                 "sharp_conductor.xml": {"floor_grey": 0.5}}


def phong_exact_materials(path: str) -> dict[str, list[float]]:
    """{material id: rho} of the diffuse BSDFs of a scene whose every emitter is a delta light and whose
    integrator computes direct lighting only (`direct`, or `path` with max_depth 2); {} for any other scene."""
    root = parse_xml_file(path)
    integ = root.find("integrator")
    kind = integ.get("type") if integ is not None else "path"
    depth = {e.get("name"): e.get("value") for e in (integ if integ is not None else [])}.get("max_depth")
    if not (kind == "direct" or (kind == "path" and depth == "2")):
        return {}
    emitters = [e.get("type") for e in root.iter("emitter")]
    if not emitters or any(t not in DELTA_EMITTERS for t in emitters):
        return {}
    out = {}
    for b in root.findall("bsdf"):
        if b.get("type") != "diffuse":
            continue
        refl = {e.get("name"): e.get("value") for e in b if e.tag == "rgb"}.get("reflectance")
        rho = [float(x) for x in refl.split(",")]
        if max(rho) > 0:
            out[b.get("id")] = rho
    return out


def diagnoses(material: dict) -> list[str]:
    """The diagnoses one material of a fit.json carries (at a bound, not converged, not identifiable, departs
    beyond the noise), in words; empty when it carries none."""
    d = material["diagnostics"]
    out = []
    if d.get("at_bound"):
        out.append(f"at bound: {d['at_bound']}")
    if not d.get("converged", True):
        out.append("not converged")
    if d.get("not_identifiable"):
        out.append("not identifiable")
    chi = material["chi2"]["reduced_chi2_noise_only"]
    if chi > DEPARTS:
        out.append(f"departs: reduced chi2 (noise only) {chi:.3g}, sigma_model {material['optimum']['sigma_model']:.3g}")
    return out
