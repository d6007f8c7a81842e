"""Error against run time (phongval study-time)."""

import json
import math
import os

from phongval.analysis import study_time
from phongval.reference import ReferenceCache
from phongval.scene import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SLOPE_TOL = 0.3  # the MSE of unbiased Monte Carlo falls as 1/spp: slope -1, up to the scatter of 6 short renders


def test_study_time_laws(tmp_path):
    scene = load_scene(os.path.join(ROOT, "reference_scenes", "roughplastic_sphere_spot.xml"), resolution=(48, 36))
    st = study_time(scene, "path", converged_spp=1024, spps=(4, 8, 16, 32, 64, 128),
                    cache=ReferenceCache(str(tmp_path)))
    assert abs(st["reference_fit"]["slope"] + 1) < SLOPE_TOL
    cas = st["caster"]
    assert [r["supersample"] for r in cas] == [1, 2, 4, 8]
    assert cas[-1]["mse"] <= cas[0]["mse"]  # supersampling never makes the box integral worse here
    c = st["crossover"]
    assert math.isfinite(c["spp"]) and c["spp"] > 0 and c["seconds"] > 0
    assert st["optimizer"][-1]["neg_loglike_gap"] < 1e-3  # a full budget reaches the optimum
    assert all(r["ess"] > 0 for r in st["posterior"])


def test_study_cli_writes_files(tmp_path):
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    out = tmp_path / "study"
    from cli_here import run_here  # the command line's entry point in this process

    r = run_here(["study-time", os.path.join(ROOT, "reference_scenes", "diffuse_sphere_point.xml"), "--resolution",
                  "40x30", "--converged-spp", "256", "--out", str(out)], tmp_path, env)
    assert r.returncode == 0, r.stderr
    assert "Equal-error crossover" in r.stdout
    for f in ("study.json", "study.png", "study.md"):
        assert (out / f).is_file()
    assert json.loads((out / "study.json").read_text())["integrator"] == "path"  # the scene's own integrator
