"""The committed reports stay true: two small bundled scenes are validated again, as the regeneration command
(README "Reference scenes") runs them, and their fits must match the committed fit.json: the same chosen model
and every optimum within the committed posterior's 68% width."""

import json
import os

import pytest

from phongval import cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = ["diffuse_spot", "roughplastic_sphere_spot"]  # 160x120, direct light: the cheapest bundled references
PARAMS = (("k_d", "k_d.g"), ("k_s", "k_s.g"), ("n", "n"))


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENES)
def test_committed_report_is_reproduced(tmp_path, monkeypatch, name):
    committed_path = os.path.join(ROOT, "reports", name, "fit.json")
    with open(committed_path) as fh:
        committed = json.load(fh)
    # the regeneration command's settings are validate's defaults: the scene alone
    assert committed["provenance"]["command"].startswith("phongval validate reference_scenes/")
    monkeypatch.setenv("PHONGVAL_CACHE", str(tmp_path / "cache"))
    out = tmp_path / name
    assert cli.main(["validate", os.path.join(ROOT, "reference_scenes", f"{name}.xml"), "--out", str(out)]) == 0
    with open(out / "fit.json") as fh:
        now = json.load(fh)
    assert set(now["materials"]) == set(committed["materials"])
    for mat, then in committed["materials"].items():
        m = now["materials"][mat]
        assert m["model"] == then["model"], (mat, m["model"], then["model"])
        for key, post in PARAMS:
            old, new = then["optimum"][key], m["optimum"][key]
            if old is None or post not in (then.get("posterior") or {}):
                assert (new is None) == (old is None), (mat, key)
                continue
            old, new = (old[1], new[1]) if isinstance(old, list) else (old, new)
            lo, hi = then["posterior"][post]["ci68"]
            assert abs(new - old) <= hi - lo, (mat, key, new, old, (lo, hi))
