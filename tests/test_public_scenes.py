"""Public Mitsuba 3 scenes (reference_scenes/public/, see its README for sources, licence and changes), validated end to
end at a small size: no traceback, every material fitted or carrying a reason, and K_D = rho/pi where Phong is exact.
The envmap-lit scene validates too (phongval.scene.envmap: median-cut directional lights)."""

from __future__ import annotations

import json
import math
import os
import warnings

import numpy as np
import pytest

from phongval import cli
from phongval.scene import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PUBLIC = os.path.join(ROOT, "reference_scenes", "public")
VALIDATED = ["cornell_box.xml", "cornell_box_point.xml", os.path.join("cornell_box_forms", "scene.xml")]
# cornell_box_envmap.xml at 48x36: the floor's open side edges (x = +-1, nothing behind them) cross 4 pixel centres,
# where the caster's hit lies on the edge and Mitsuba's ray misses (measured: position error 3.4e-7, shape
# mismatches 0). The correspondence check counts such hit/miss edge ties as mask mismatches, so validate exits 1.
ENVMAP_EDGE_TIES = 4
SMALL = ["--resolution", "48x36", "--spp", "16", "--steps", "300"]
# mi.cornell_box()'s diffuse reflectances (src/python/python/util.py); Phong-exact under the point light of
# cornell_box_point.xml with direct lighting: K_D = rho / pi
RHO = {"white": (0.885809, 0.698859, 0.666422), "green": (0.105421, 0.37798, 0.076425),
       "red": (0.570068, 0.0430135, 0.0443706)}
# K_D tolerance: the reference's pixel jitter at POINT_SPP (direct lighting of delta lights is otherwise noiseless)
# and the caster's box integral. The default weights (phongval.fitting.weights, "unlimited") weigh the pixels
# equally, not by 1 / their noise, so the brightest pixels, on the ceiling beside the light, carry the estimate:
# measured errors 0.4-0.5% at 16 spp, at most 0.27% at 64 spp
K_D_RTOL = 5e-3
POINT_SPP = "64"
CORNELL_VERTEX_TOL = 1e-6  # float32 rounding of the transforms, XML text against Python floats


def _load(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scene(path, **kw)


def test_cornell_box_is_mitsubas_own():
    # the XML transcription reproduces mi.cornell_box()'s geometry and camera (the dictionary in Mitsuba's package)
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    ours = mi.load_file(os.path.join(PUBLIC, "cornell_box.xml"), optimize=False)
    theirs = mi.load_dict(mi.cornell_box(), optimize=False)
    mine = {s.id(): np.array(s.vertex_positions_buffer()) for s in ours.shapes()}
    truth = {s.id(): np.array(s.vertex_positions_buffer()) for s in theirs.shapes()}
    assert sorted(mine) == sorted(truth)
    for k in truth:
        np.testing.assert_allclose(mine[k], truth[k], atol=CORNELL_VERTEX_TOL, err_msg=k)
    np.testing.assert_allclose(np.array(ours.sensors()[0].world_transform().matrix),
                               np.array(theirs.sensors()[0].world_transform().matrix), atol=CORNELL_VERTEX_TOL)


@pytest.mark.parametrize("name", VALIDATED)
def test_public_scene_validates(tmp_path, capsys, name):
    path = os.path.join(PUBLIC, name)
    scene = _load(path)
    out = tmp_path / "rep"
    small = SMALL if name != "cornell_box_point.xml" else [*SMALL[:3], POINT_SPP, *SMALL[4:]]
    rc = cli.main(["validate", path, *small, "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((out / "fit.json").read_text())
    for m in scene.materials:  # every material is fitted, or carries the reason it is not
        if m.fittable:
            assert m.name in doc["materials"], m.name
        else:
            assert m.reason and doc["not_fitted"].get(m.name) == m.reason, m.name
    assert set(doc["materials"]) | set(doc["not_fitted"]) == {m.name for m in scene.materials}
    if name == "cornell_box_point.xml":
        for mat, rho in RHO.items():
            k_d = np.array(doc["materials"][mat]["optimum"]["k_d"])
            np.testing.assert_allclose(k_d, np.array(rho) / math.pi, rtol=K_D_RTOL, err_msg=mat)


def test_envmap_scene_validates(tmp_path, capsys):
    # lit by an environment map alone (phongval.scene.envmap: median-cut directional lights), the scene validates end to
    # end: every material fitted or carrying a reason; only the floor's edge ties disagree (see ENVMAP_EDGE_TIES)
    path = os.path.join(PUBLIC, "cornell_box_envmap.xml")
    scene = _load(path)
    assert scene.environment is not None and len(scene.lights) == 64
    out = tmp_path / "rep"
    rc = cli.main(["validate", path, *SMALL, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0 and "Traceback" not in err, err  # the floor's open-edge hit/miss pixels are ties, not failures
    doc = json.loads((out / "fit.json").read_text())
    assert set(doc["materials"]) | set(doc["not_fitted"]) == {m.name for m in scene.materials}
    corr = doc["correspondence"]
    assert corr["shape_mismatches"] == 0 and corr["max_position_error"] <= corr["position_tolerance"]
    assert corr["mask_mismatches"] == 0 and 0 < corr["edge_ties"] <= ENVMAP_EDGE_TIES, corr
    # the report measures the light model's own error (a white Lambertian copy against Mitsuba) and shows it
    le = doc["lighting_error"]
    assert le["env_lights"] == 64 and le["pixels"] > 0 and 0 <= le["excess"] <= le["rms"]
    assert "light model (64 sampled environment regions) departs" in (out / f"{next(iter(doc['materials']))}.html"
                                                                     ).read_text()
