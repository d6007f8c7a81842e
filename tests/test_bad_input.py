"""The bad-input catalogue: each case gives one line `phongval: error: ...` naming what and where, a non-zero exit,
no partial output (the output folder lists the same files before and after, no temporary files) and an intact
reference cache (every entry still loads and verifies). An interrupted validate resumes from its cached batches."""

import errno
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from cli_here import run_here

from phongval import cli, pipeline
from phongval.cli import commands as cli_main  # the module whose names the command line calls
from phongval.errors import InputError
from phongval.pipeline.fit_json import FIT_JSON_SCHEMA
from phongval.reference import Reference, ReferenceCache, load_reference, render_reference, save_reference
from phongval.scene import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "reference_scenes", "diffuse_sphere_point.xml")
SMALL = ["--resolution", "32x24"]
# a validate small enough for a test: 32x24 pixels, a 16-spp reference in 2 batches, no posterior
QUICK = [*SMALL, "--spp", "16", "--batches", "2", "--supersample", "1", "--no-posterior"]


# ------------------------------------------------------------------------------------------------------ helpers
@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """A reference cache holding one finished reference and one batch of an unfinished render: every case must
    leave both readable."""
    root = str(tmp_path_factory.mktemp("cache"))
    cache = ReferenceCache(root)
    render_reference(load_scene(SCENE, resolution=(32, 24)), "direct", spp=4, batches=2, cache=cache)
    cache.put_batch("0" * 32, np.full((24, 32, 3), 0.25), {"key": "0" * 32, "batch": 0})
    return root


@pytest.fixture()
def env(cache_dir):
    return {**os.environ, "PHONGVAL_CACHE": cache_dir}


def run(args, cwd, env, timeout=300):
    """`python -m phongval ARGS` as a process: where the process boundary is what a test checks."""
    return subprocess.run([sys.executable, "-m", "phongval", *args], capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout)


def listing(folder) -> dict:
    """Every file and folder below `folder` with the bytes of each file: equal listings mean nothing changed."""
    out = {}
    for d, dirs, files in os.walk(folder):
        for name in dirs:
            out[os.path.relpath(os.path.join(d, name), folder) + "/"] = None
        for name in files:
            p = os.path.join(d, name)
            with open(p, "rb") as f:
                out[os.path.relpath(p, folder)] = f.read()
    return out


def error_line(stderr: str) -> str:
    """The one error line; no traceback and no second error line."""
    assert "Traceback" not in stderr, stderr
    errors = [ln for ln in stderr.splitlines() if ln.startswith("phongval: error: ")]
    assert len(errors) == 1, stderr
    assert stderr.rstrip("\n").splitlines()[-1] == errors[0], stderr  # the last thing said
    return errors[0]


def assert_cache_intact(root: str):
    cache = ReferenceCache(root)
    refs = [f for f in os.listdir(cache.root)]
    assert refs and all(f.endswith(".exr") and not f.startswith(".") for f in refs), refs
    for f in refs:
        assert cache.get(f[:-4]) is not None, f
    batches = os.listdir(cache.batch_root) if os.path.isdir(cache.batch_root) else []
    assert all(f.endswith(".exr") and not f.startswith(".") for f in batches), batches
    for f in batches:
        assert cache.get_batch(f[:-4]) is not None, f


def check_case(tmp_path, env, args, *expect, code=2, only_line=True, folder=None):
    """Run phongval with `args` in tmp_path; expect one error line holding every string of `expect`."""
    folder = folder or tmp_path
    before = listing(folder)
    r = run_here(args, tmp_path, env)
    assert r.returncode == code, r.stdout + r.stderr
    line = error_line(r.stderr)
    if only_line:
        assert r.stderr.strip() == line, r.stderr
    for e in expect:
        assert e in line, line
    assert listing(folder) == before  # nothing written, nothing half-written, no temporary file
    assert_cache_intact(env["PHONGVAL_CACHE"])
    return line


# ----------------------------------------------------------------------------------------------- scene errors
BAD_XML = {
    "syntax": ('<scene version="3.0.0"><shape type="sphere"></scene>', "mismatch"),
    "plugin": ('<scene version="3.0.0"><shape type="sphere"><bsdf type="phong"/></shape></scene>', '"phong"'),
    "mesh": ('<scene version="3.0.0"><shape type="ply"><string name="filename" value="missing.ply"/></shape>'
             '</scene>', "missing.ply"),
    "zero_width": ('<scene version="3.0.0"><sensor type="perspective"><film type="hdrfilm">'
                   '<integer name="width" value="0"/></film></sensor><shape type="sphere"/></scene>',
                   "film hdrfilm width is 0; expected a positive integer"),
    "negative_height": ('<scene version="3.0.0"><sensor type="perspective"><film type="hdrfilm">'
                        '<integer name="height" value="-24"/></film></sensor><shape type="sphere"/></scene>',
                        "film hdrfilm height is -24; expected a positive integer"),
    "negative_spp": ('<scene version="3.0.0"><sensor type="perspective"><sampler type="independent">'
                     '<integer name="sample_count" value="-4"/></sampler></sensor><shape type="sphere"/></scene>',
                     "sampler independent sample_count is -4; expected a positive integer"),
}


@pytest.mark.parametrize("command", ["render", "validate"])
@pytest.mark.parametrize("case", sorted(BAD_XML))
def test_bad_scene_files(tmp_path, env, case, command):
    xml, expect = BAD_XML[case]
    (tmp_path / "bad.xml").write_text(xml)
    args = ["render", "bad.xml", "--out", "o.png"] if command == "render" else ["validate", "bad.xml", "--out", "rep"]
    check_case(tmp_path, env, args, "bad.xml", expect)


@pytest.mark.parametrize("args", [["render", "nope.xml", "--out", "o.png"], ["validate", "nope.xml", "--out", "r"],
                                  ["fit", "nope.xml", "--out", "f.json"],
                                  ["reference", "nope.xml", "--out", "r.exr"]])
def test_missing_scene_file(tmp_path, env, args):
    check_case(tmp_path, env, args, "nope.xml: scene file not found")


# ------------------------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize("args,expect", [
    (["render", SCENE, "--resolution", "0x24", "--out", "o.png"], "argument --resolution: expected positive"),
    (["render", SCENE, "--resolution=-32x24", "--out", "o.png"], "argument --resolution: expected positive"),
    (["validate", SCENE, "--resolution", "32x0", "--out", "rep"], "argument --resolution: expected positive"),
    (["reference", SCENE, "--spp", "-4", "--out", "r.exr"], "argument --spp: expected a positive integer, got '-4'"),
    (["validate", SCENE, "--spp", "0", "--out", "rep"], "argument --spp: expected a positive integer or 'auto', got '0'"),
    (["fit", SCENE, "--spp", "-1", "--out", "f.json"], "argument --spp: expected a positive integer, got '-1'"),
    (["reference", SCENE, *SMALL, "--batches", "1", "--out", "r.exr"], "--batches: expected at least 2 batches"),
    (["render", SCENE, "--supersample", "-2", "--out", "o.png"], "argument --supersample: expected a positive"),
    (["render", SCENE], "the following arguments are required: --out"),
])
def test_bad_numbers_and_arguments(tmp_path, env, args, expect):
    line = check_case(tmp_path, env, args, expect)
    assert "--help" in line or "--batches" in line


# --------------------------------------------------------------------------------------------- bad references
def _reference_file(path, width, height, bad=None):
    mean = np.full((height, width, 3), 0.1)
    if bad is not None:
        mean[2, 5, 1] = bad
    save_reference(str(path), Reference(mean=mean, variance=np.full_like(mean, 1e-4), meta={"integrator": "direct"}))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_reference(tmp_path, env, bad):
    _reference_file(tmp_path / "ref.exr", 32, 24, bad)
    check_case(tmp_path, env, ["fit", SCENE, *SMALL, "--reference", "ref.exr", "--out", "fit.json"],
               "ref.exr: 1 pixels are NaN or Inf (first at x=5, y=2)")


def test_reference_of_the_wrong_size(tmp_path, env):
    _reference_file(tmp_path / "ref.exr", 40, 30)
    check_case(tmp_path, env, ["fit", SCENE, *SMALL, "--reference", "ref.exr", "--out", "fit.json"],
               "ref.exr: reference is 40x30, the scene renders 32x24; expected the same size")


def test_reference_that_is_not_an_image(tmp_path, env):
    (tmp_path / "ref.exr").write_bytes(b"\x76\x2f\x31\x01 truncated")
    check_case(tmp_path, env, ["fit", SCENE, *SMALL, "--reference", "ref.exr", "--out", "fit.json"],
               "ref.exr: not a readable image")


# ------------------------------------------------------------------------------------- fit.json with missing keys
FIT = {"scene": SCENE, "integrator": "path", "supersample": 4, "reference": {}, "not_fitted": {},
       "materials": {"clay": {"model": "D", "optimum": {"k_a": [0, 0, 0], "k_d": [0.1, 0.1, 0.1], "k_s": [0, 0, 0],
                                                        "n": None, "sigma_model": 0.01}}}}


@pytest.mark.parametrize("drop,expect", [
    ("optimum", "fit.json: materials.clay: missing key 'optimum'"),
    ("k_d", "fit.json: materials.clay.optimum: missing key 'k_d'; expected k_a, k_d, k_s, n"),
    ("n", "fit.json: materials.clay.optimum: missing key 'n'"),
])
def test_params_from_a_fit_json_with_missing_keys(tmp_path, env, drop, expect):
    doc = json.loads(json.dumps(FIT))
    mat = doc["materials"]["clay"]
    if drop == "optimum":
        del mat["optimum"]
    else:
        del mat["optimum"][drop]
    (tmp_path / "fit.json").write_text(json.dumps(doc))
    check_case(tmp_path, env, ["render", SCENE, *SMALL, "--params", "fit.json", "--out", "o.png"], expect)


def test_params_from_a_complete_fit_json(tmp_path):
    (tmp_path / "fit.json").write_text(json.dumps(FIT))
    scene = load_scene(SCENE, resolution=(32, 24))
    p = cli_main.load_params(str(tmp_path / "fit.json"), scene)
    np.testing.assert_array_equal(p["clay"].k_d, [0.1, 0.1, 0.1])
    base = scene.materials[scene.material_index("clay")].phong
    np.testing.assert_array_equal(p["clay"].k_e, base.k_e)  # emission is the scene's, not the fit's
    # n null (the fit left the specular term out): K_S is 0, so the shininess (FittedPhong's 1) shows nowhere
    np.testing.assert_array_equal(p["clay"].k_s, 0.0)
    assert p["clay"].shininess == 1.0


def test_a_fit_json_of_a_newer_schema_is_refused(tmp_path):
    (tmp_path / "fit.json").write_text(json.dumps({**FIT, "schema": FIT_JSON_SCHEMA + 1}))
    scene = load_scene(SCENE, resolution=(32, 24))
    with pytest.raises(InputError, match=rf"fit.json: fit.json schema {FIT_JSON_SCHEMA + 1} was written by a newer "
                                         rf"phongval; this one reads schemas 1 to {FIT_JSON_SCHEMA}"):
        cli_main.load_params(str(tmp_path / "fit.json"), scene)


@pytest.mark.parametrize("drop", ["files", "index_entries", "materials", "correspondence", "not_fitted", "run_key",
                                  "schema"])
def test_up_to_date_needs_every_key(tmp_path, drop):
    (tmp_path / "index.html").write_text("x")
    doc = {"schema": FIT_JSON_SCHEMA, "run_key": "k", "files": ["index.html"], "index_entries": [], "materials": {},
           "correspondence": {}, "not_fitted": {}}
    (tmp_path / "fit.json").write_text(json.dumps(doc))
    assert pipeline.up_to_date(str(tmp_path), "k") == doc
    del doc[drop]
    (tmp_path / "fit.json").write_text(json.dumps(doc))
    assert pipeline.up_to_date(str(tmp_path), "k") is None  # not trusted: validate redoes the work
    (tmp_path / "fit.json").write_text('{"run_key": "k", "files": [')  # truncated
    assert pipeline.up_to_date(str(tmp_path), "k") is None


# ----------------------------------------------------------------------------------------- unwritable outputs
def test_unwritable_output_folder(tmp_path, env):
    if os.geteuid() == 0:  # root writes through permission bits: use a folder of a file system nobody writes in
        check_case(tmp_path, env, ["render", SCENE, *SMALL, "--out", "/sys/o.png"], "/sys/o.png: cannot write in /sys")
        check_case(tmp_path, env, ["validate", SCENE, *QUICK, "--out", "/sys"], "/sys/fit.json: cannot write in /sys")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        check_case(tmp_path, env, ["render", SCENE, *SMALL, "--out", "ro/o.png"], "ro/o.png: output folder",
                   "is not writable")
    (tmp_path / "file").write_text("a file, not a folder")
    check_case(tmp_path, env, ["render", SCENE, *SMALL, "--out", "file/o.png"], "file/o.png: cannot create output "
               "folder", "(a file is in the way)")
    check_case(tmp_path, env, ["fit", SCENE, *SMALL, "--out", "file/fit.json"], "file/fit.json: cannot create")


def test_interrupted_render_keeps_the_existing_output(tmp_path, monkeypatch, capsys):
    # the caster render is interrupted: exit 130, one line, and the previous image is still there, unchanged (the
    # early writability check used to rename its probe onto the output and delete it)
    out = tmp_path / "o.png"
    out.write_bytes(b"the previous image")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_main, "render", interrupted)  # the caster's render, as the command line calls it
    before = listing(tmp_path)
    assert cli.main(["render", SCENE, *SMALL, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert err.strip().splitlines() == ["phongval: interrupted; no output was written (finished reference batches "
                                        "stay cached, so the next run resumes)"]
    assert listing(tmp_path) == before


class _FullDisk:
    """`open` for the report writers (REPORT_WRITERS): the `fail_at`-th file opened for writing takes half of what is written to it,
    then raises ENOSPC, as a full disk does."""

    def __init__(self, fail_at):
        self.fail_at = fail_at
        self.count = 0

    def __call__(self, path, mode="r", *a, **k):
        f = open(path, mode, *a, **k)
        if "w" not in mode:
            return f
        self.count += 1
        return _HalfWritten(f) if self.count == self.fail_at else f


class _HalfWritten:
    def __init__(self, f):
        self.f = f

    def write(self, data):
        self.f.write(data[:len(data) // 2])
        self.f.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()
        return False


REPORT_WRITERS = ("phongval.plots.figure", "phongval.report.page", "phongval.report.mtl")  # the modules whose
# `open` writes a report's figures, pages and MTL


def patch_report_open(monkeypatch, opener) -> None:
    """Every report file opened for writing goes through `opener` (one object, so its count runs across them)."""
    import importlib

    for name in REPORT_WRITERS:
        monkeypatch.setattr(importlib.import_module(name), "open", opener, raising=False)


def test_full_disk_during_a_report_write(tmp_path, monkeypatch, capsys, cache_dir):
    monkeypatch.setenv("PHONGVAL_CACHE", cache_dir)
    rep = tmp_path / "rep"
    args = ["validate", SCENE, *QUICK, "--out", str(rep)]
    # (a) into a new folder: the disk fills on the 4th report file written (the first material's Markdown page,
    # after its two figures and its HTML page)
    patch_report_open(monkeypatch, _FullDisk(4))
    assert cli.main(args) == 2
    line = error_line(capsys.readouterr().err)
    assert line.startswith(f"phongval: error: {rep}{os.sep}") and "no space left on device; nothing was written" \
        in line, line
    assert ".phongval-" not in line  # names where the file would have gone, not the staging folder
    assert [f for _, _, fs in os.walk(rep) for f in fs] == [] and os.listdir(rep) == []  # no file, no staging left
    assert_cache_intact(cache_dir)
    # (b) a complete report, then --force with the disk filling on the 7th file: the old report stays as it was
    patch_report_open(monkeypatch, open)
    assert cli.main(args) == 0
    capsys.readouterr()
    before = listing(rep)
    assert "fit.json" in before and "clay.html" in before
    patch_report_open(monkeypatch, _FullDisk(7))
    assert cli.main([*args, "--force"]) == 2
    assert "no space left on device" in error_line(capsys.readouterr().err)
    assert listing(rep) == before
    assert_cache_intact(cache_dir)
    # (c) a fit.json lacking a key the reuse needs is not trusted: the work is redone, not an empty summary printed
    patch_report_open(monkeypatch, open)
    assert cli.main(args) == 0
    assert "up to date" in capsys.readouterr().out
    doc = json.loads((rep / "fit.json").read_text())
    del doc["files"]
    (rep / "fit.json").write_text(json.dumps(doc))
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "up to date" not in out and "clay" in out and "report:" in out
    assert "files" in json.loads((rep / "fit.json").read_text())


# ---------------------------------------------------------------------------------------------------- interrupt
def test_interrupted_validate_resumes_from_its_cached_batches(tmp_path):
    """SIGINT while the reference renders: exit 130 with one line, no output, no corrupt cache entry; the next
    identical validate renders only the missing batches and its reference equals an uninterrupted one, bit for bit."""
    cache = ReferenceCache(str(tmp_path / "cache"))
    env = {**os.environ, "PHONGVAL_CACHE": str(tmp_path / "cache")}
    # Mitsuba's scalar variant, path tracing at 3072 spp per batch: about a second per batch here, so the interrupt
    # lands mid-render. Scalar, because the llvm variant is not bit-reproducible at high spp: its film sums a pixel's
    # samples with atomic adds from several threads, and two uninterrupted llvm renders at 24576 spp per batch
    # differed by 1 float32 ulp (measured); only a reproducible renderer can show the resume is exact.
    ref_args = [*SMALL, "--variant", "scalar_rgb", "--integrator", "path", "--max-depth", "3", "--spp",
                str(6 * 3072), "--batches", "6"]
    args = ["validate", SCENE, *ref_args, "--supersample", "1", "--no-posterior", "--out", "rep"]
    # Python turns SIGINT into KeyboardInterrupt only when it was not ignored at start (a shell's background job
    # ignores it): start the child with the default disposition
    p = subprocess.Popen([sys.executable, "-m", "phongval", *args], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 240
    while not (os.path.isdir(cache.batch_root) and any(f.endswith(".exr") and not f.startswith(".")
                                                       for f in os.listdir(cache.batch_root))):
        assert p.poll() is None and time.monotonic() < deadline, p.communicate()
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=240)
    assert p.returncode == 130, err
    assert "Traceback" not in err and [ln for ln in err.splitlines() if "interrupted" in ln] == \
        [err.strip().splitlines()[-1]]
    assert [f for _, _, fs in os.walk(tmp_path / "rep") for f in fs] == []  # no partial report
    assert not os.path.isdir(cache.root) or os.listdir(cache.root) == []  # no combined entry yet
    done = sorted(os.listdir(cache.batch_root))
    assert 1 <= len(done) < 6 and all(not f.startswith(".") for f in done)  # finished batches only, no temp files
    for f in done:
        assert cache.get_batch(f[:-4]) is not None
    # resume: only the missing batches are rendered
    r = run(args, tmp_path, env)
    assert r.returncode == 0, r.stderr
    assert f"phongval: reference: resumed, {len(done)} of 6 batches taken from the cache" in r.stderr
    assert os.path.isfile(tmp_path / "rep" / "fit.json") and os.path.isfile(tmp_path / "rep" / "clay.html")
    (entry,) = os.listdir(cache.root)
    assert os.listdir(cache.batch_root) == []  # the batches are dropped once combined
    resumed = load_reference(os.path.join(cache.root, entry))
    assert resumed.meta["batches_cached"] == len(done)
    # the same reference uninterrupted, without the cache
    r = run(["reference", SCENE, *ref_args, "--no-cache", "--out", "full.exr"], tmp_path, env)
    assert r.returncode == 0, r.stderr
    full = load_reference(str(tmp_path / "full.exr"))
    assert full.meta["batches_cached"] == 0 and full.meta["key"] == resumed.meta["key"]
    np.testing.assert_array_equal(resumed.mean, full.mean)
    np.testing.assert_array_equal(resumed.variance, full.variance)


def test_corrupt_batch_entry_is_rendered_again(tmp_path):
    cache = ReferenceCache(str(tmp_path))
    scene = load_scene(SCENE, resolution=(16, 12))
    whole = render_reference(scene, "direct", spp=8, batches=4, cache=None)
    from phongval.reference import batch_key

    key = whole.meta["key"]
    cache.put_batch(batch_key(key, 1), np.zeros((12, 16, 3)), {"key": "not this batch"})
    with open(cache.batch_path(batch_key(key, 2)), "wb") as f:
        f.write(b"truncated")
    with pytest.warns(RuntimeWarning, match="corrupt"):
        again = render_reference(scene, "direct", spp=8, batches=4, cache=cache)
    assert again.meta["batches_cached"] == 0
    np.testing.assert_array_equal(again.mean, whole.mean)
    assert os.listdir(cache.batch_root) == [] and again.meta["key"] == key
    # a batch left behind by a run stopped between storing the reference and dropping its batches goes on a hit
    cache.put_batch(batch_key(key, 0), np.zeros((12, 16, 3)), {"key": batch_key(key, 0)})
    assert render_reference(scene, "direct", spp=8, batches=4, cache=cache).meta["cache"] == "hit"
    assert os.listdir(cache.batch_root) == []


def test_any_os_error_is_one_line(monkeypatch, capsys):
    # a file-system failure phongval did not foresee still ends as one line naming the file, exit 2
    def unreadable(args):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), "meshes/ball.ply")

    monkeypatch.setattr(cli_main, "cmd_render", unreadable)
    assert cli.main(["render", SCENE, "--out", "o.png"]) == 2
    assert capsys.readouterr().err == "phongval: error: meshes/ball.ply: permission denied\n"


def test_a_missing_posterior_samples_file_is_one_line(tmp_path):
    from phongval.pipeline.fit_json import read_samples

    doc = {"schema": FIT_JSON_SCHEMA, "materials": {"clay": {"correlations": {
        "names": ["k_d.g"], "samples": {"file": "posterior_samples.npz", "array": "m0", "rows": 3, "dtype": "float32"}}}}}
    path = tmp_path / "fit.json"
    with pytest.raises(InputError, match=r"fit.json: materials.clay.correlations.samples: cannot read array 'm0' of "
                                         r".*posterior_samples.npz .*expected the samples file written beside fit.json"):
        read_samples(str(path), doc)
