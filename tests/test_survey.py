"""`phongval survey FOLDER`: which files are scenes, and what each validation did (ok, refused with the reason,
correspondence, crash, timeout), each scene in its own process."""

from __future__ import annotations

import os
import shutil

from phongval import cli
from phongval.batch.survey import SurveyOptions, classify, survey
from phongval.data import scene_path
from phongval.scene.xml import find_scene_files

TRACEBACK = "phongval: fitting\nTraceback (most recent call last):\n  File \"x.py\", line 1\nKeyError: 'k_d'\n"


def test_classify_names_what_the_process_did():
    # the rules of phongval's exit statuses (README "Bad input": 2 is a refusal; 1 a failed correspondence)
    assert classify(0, "") == ("ok", "")
    assert classify(1, "phongval: correspondence failed: 3 pixels\n") == ("correspondence",
                                                                         "phongval: correspondence failed: 3 pixels")
    assert classify(2, "phongval: error: x.xml: sensor type Orthographic not supported\n")[0] == "refused"
    assert classify(1, TRACEBACK) == ("crash", "KeyError: 'k_d'")  # a traceback is a crash, whatever the status
    assert classify(134, "Assertion failed\n") == ("crash", "exit status 134: Assertion failed")
    assert classify(None, "") == ("timeout", "")


def _folder(tmp_path):
    """A scene, a scene split over an include (the fragment is skipped), a file that is not XML, and a scene with a
    sensor phongval refuses."""
    root = tmp_path / "scenes"
    root.mkdir()
    shutil.copy(scene_path("diffuse_sphere_point.xml"), root / "ok.xml")
    text = (root / "ok.xml").read_text()
    head, body = text.split("<scene version=\"3.0.0\">", 1) if "<scene version=\"3.0.0\">" in text else (None, None)
    assert body is not None, "the bundled scene's root element changed"
    (root / "part.xml").write_text("<scene version=\"3.0.0\">" + body)  # a whole scene, included below
    (root / "main.xml").write_text("<scene version=\"3.0.0\"><include filename=\"part.xml\"/></scene>")
    (root / "broken.xml").write_text("<scene><sensor")
    (root / "ortho.xml").write_text(text.replace("type=\"perspective\"", "type=\"orthographic\""))
    return root


def test_find_scene_files_skips_fragments_and_bad_xml(tmp_path):
    root = _folder(tmp_path)
    scenes, skipped = find_scene_files(str(root))
    assert sorted(os.path.basename(s) for s in scenes) == ["main.xml", "ok.xml", "ortho.xml"]
    why = {os.path.basename(k): v for k, v in skipped.items()}
    assert why == {"broken.xml": "not well-formed XML", "part.xml": "<include>d by main.xml"}


def test_survey_validates_each_scene_in_its_own_process(tmp_path, capsys):
    root = _folder(tmp_path)
    res = survey(str(root), SurveyOptions(resolution=(16, 12), spp=4, timeout=300))
    got = {os.path.basename(o.scene): o for o in res.outcomes}
    assert got["ok.xml"].category == "ok" and got["main.xml"].category == "ok"
    assert got["ok.xml"].detail.startswith("2 fitted, 0 not fitted")  # clay and the floor
    assert got["ortho.xml"].category == "refused" and "orthographic" in got["ortho.xml"].detail.lower()
    assert res.counts() == {"ok": 2, "correspondence": 0, "refused": 1, "crash": 0, "timeout": 0}
    # the command line prints the same, and the totals; no crash, so exit 0
    assert cli.main(["survey", str(root), "--resolution", "16x12", "--spp", "4"]) == 0
    out = capsys.readouterr().out
    assert "totals: 3 scenes, 2 ok, 0 correspondence, 1 refused, 0 crash, 0 timeout; 2 files skipped" in out


def test_survey_of_a_missing_folder_is_one_line(tmp_path, capsys):
    assert cli.main(["survey", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err.strip() == f"phongval: error: {tmp_path / 'nope'}: not a folder; expected a " \
                                              f"folder of Mitsuba 3 scenes"
