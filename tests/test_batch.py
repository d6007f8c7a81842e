"""`phongval batch`: the manifest, serial runs (resume, per-job failures) and a real Dask LocalCluster that loses a
worker mid-task and still produces the serial run's table."""

import json
import math
import os
import signal
import threading
import time

import numpy as np
import pytest

from phongval import batch
from phongval.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
SMALL = """
[defaults]
spp = [16]
batches = 4
resolution = "48x36"
supersample = 2
walkers = 16
steps = 250
"""


def _manifest(tmp_path, body: str, name="m.toml") -> str:
    p = tmp_path / name
    p.write_text(body)
    return str(p)


def _plastic_sweep(values) -> str:
    return (f'[[scene]]\npath = "{SCENES}/plastic_ggx_a0.15.xml"\n[[scene.sweep]]\nbsdf = "plastic"\n'
            f'param = "alpha"\nvalues = {json.dumps(values)}\n')


def _comparable(rows):
    """The table without its wall-time columns, the only ones allowed to differ between runs."""
    return [{k: v for k, v in r.items() if k not in batch.TIMING_COLUMNS} for r in rows]


def _differences(a, b):
    """(row, column, a, b) wherever two tables differ, wall times aside."""
    assert len(a) == len(b)
    return [(i, k, x.get(k), y.get(k)) for i, (x, y) in enumerate(zip(_comparable(a), _comparable(b)))
            for k in sorted(set(x) | set(y)) if x.get(k) != y.get(k) and not (x.get(k) != x.get(k) and
                                                                              y.get(k) != y.get(k))]


# ------------------------------------------------------------------------------------------------ manifest
BAD = [
    ("[defaults]\nspp = 0\n" + _plastic_sweep([0.1]), "defaults.spp", "positive integer"),
    ("[defaults]\nbatches = 1\n" + _plastic_sweep([0.1]), "defaults.batches", "integer >= 2"),
    ("[defaults]\nintegrators = ['pathh']\n" + _plastic_sweep([0.1]), "defaults.integrators", '"path"'),
    ("[defaults]\nresolution = '48by36'\n" + _plastic_sweep([0.1]), "defaults.resolution", "WIDTHxHEIGHT"),
    ("[defaults]\nposterior = 'yes'\n" + _plastic_sweep([0.1]), "defaults.posterior", "true or false"),
    ("[defaults]\nsppp = 3\n" + _plastic_sweep([0.1]), "defaults.sppp", "one of the settings"),
    ("[defualts]\n", "defualts", "only the tables"),
    ("[defaults]\nspp = 4\n", "scene", "at least one [[scene]]"),
    ("[[scene]]\nspp = 4\n", "scene[0].path", "path of a Mitsuba XML scene"),
    ("[[scene]]\npath = 'nope.xml'\n", "scene[0].path", "an existing scene file"),
    (_plastic_sweep([0.1]).replace('bsdf = "plastic"', 'bsdf = "plastik"'), "scene[0].sweep[0].bsdf",
     "the id of a BSDF in"),
    (_plastic_sweep([0.1]).replace("values = [0.1]", "values = [0.1]\nlinspace = [0.1, 0.2, 3]"),
     "scene[0].sweep[0]", "exactly one of values, linspace or logspace"),
    (_plastic_sweep([0.1]).replace("values = [0.1]", "linspace = [0.1, 0.2, 1]"), "scene[0].sweep[0].linspace",
     "integer count >= 2"),
    (_plastic_sweep([0.1]).replace("values = [0.1]", "logspace = [-0.1, 0.2, 3]"), "scene[0].sweep[0].logspace",
     "positive start and stop"),
    (_plastic_sweep([0.1, 0.1]), "scene[0].sweep[0].values", "distinct values"),
    (_plastic_sweep([0.1]) + "step = 2\n", "scene[0].sweep[0].step", "one of bsdf"),
    ("[[scene]]\npath = 'x.xml'\nspp = [4, 4]\n", "scene[0].spp", "list of them"),
    ("[[scene]\n", "", "not valid TOML"),
    (_plastic_sweep([0.1]) * 2, "scene[1]", "comes twice"),
    ("variant = 'nosuch_rgb'\n" + _plastic_sweep([0.1]), "variant", "not a Mitsuba variant"),
]


@pytest.mark.parametrize("body,field,expected", BAD, ids=[b[1] or "toml" for b in BAD])
def test_bad_manifest_is_one_line_exit_2_nothing_written(tmp_path, capsys, body, field, expected):
    (tmp_path / "x.xml").write_text("<scene version='3.0.0'/>")
    m = _manifest(tmp_path, body)
    out, store = tmp_path / "out", tmp_path / "store"
    assert main(["batch", m, "--serial", "--out", str(out), "--store", str(store)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"phongval: error: {m}: {field}") and expected in err[0], err[0]
    assert not out.exists() and not store.exists()


def test_missing_manifest(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "none.toml"), "--serial", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == f"phongval: error: {tmp_path / 'none.toml'}: manifest file not found"
    assert not (tmp_path / "o").exists()


def test_manifest_expands_sweeps_and_writes_variants(tmp_path):
    body = (f'[defaults]\nspp = [16, 64]\n[[scene]]\npath = "{SCENES}/plastic_ggx_a0.15.xml"\n'
            'integrators = ["direct", "path"]\n[[scene.sweep]]\nbsdf = "plastic"\nparam = "alpha"\n'
            'logspace = [0.01, 1.0, 3]\n[[scene.sweep]]\nbsdf = "plastic"\nparam = "distribution"\n'
            'values = ["ggx", "beckmann"]\n[[scene.sweep]]\nbsdf = "plastic"\nparam = "int_ior"\nvalues = [1.3]\n'
            f'[[scene]]\npath = "{SCENES}/diffuse_sphere_point.xml"\nspp = 8\n')
    m = batch.load_manifest(_manifest(tmp_path, body), str(tmp_path / "work"))
    # 3 alphas x 2 distributions x 2 integrators x 2 spp, then the diffuse scene once (its own integrator: path)
    assert len(m.jobs) == 3 * 2 * 2 * 2 + 1
    alphas = sorted({dict(j.params).get("plastic.alpha") for j in m.jobs[:-1]})
    np.testing.assert_allclose(alphas, [0.01, 0.1, 1.0], rtol=1e-15)
    last = m.jobs[-1]
    assert (last.integrator, last.spp, last.params) == ("path", 8, ())
    assert last.scene == os.path.join(SCENES, "diffuse_sphere_point.xml")  # no sweep: the scene itself
    assert len(m.variants) == 6 and not (tmp_path / "work").exists()  # planned, not yet written
    batch.write_variants(m)
    from phongval.scene import load_scene

    job = next(j for j in m.jobs if dict(j.params) == {"plastic.alpha": 0.1, "plastic.distribution": "beckmann",
                                                  "plastic.int_ior": 1.3})
    mat = next(x for x in load_scene(job.scene).materials if x.name == "plastic")
    assert mat.bsdf_params["alpha"] == pytest.approx(0.1, rel=1e-7)  # float32 in Mitsuba
    assert mat.bsdf_params["distribution"] == "beckmann"
    # int_ior, absent from the XML (left at its default), is added: eta = int_ior / ext_ior (air, 1.000277)
    assert mat.bsdf_params["eta"] == pytest.approx(1.3 / 1.000277, rel=1e-6)


# ---------------------------------------------------------------------------------------- serial runs
def test_serial_batch_failure_resume_and_table(tmp_path, capsys):
    broken = tmp_path / "broken.xml"
    broken.write_text("<scene version='3.0.0'><bsdf type='nosuchbsdf' id='x'/></scene>")
    body = SMALL + _plastic_sweep([0.1, 0.3]) + f'[[scene]]\npath = "{broken}"\n'
    m = _manifest(tmp_path, body)
    out, store = tmp_path / "out", tmp_path / "store"
    argv = ["batch", m, "--serial", "--out", str(out), "--store", str(store)]
    assert main(argv) == 1  # the batch completes; a job failed
    rows = batch.read_results_csv(str(out / "results.csv"))
    jobs = sorted({r["job"] for r in rows})
    assert len(jobs) == 3
    bad = [r for r in rows if r["job"].startswith("broken")]
    assert len(bad) == 1 and bad[0]["status"] == "error" and "nosuchbsdf" in bad[0]["error"]
    assert "\n" not in bad[0]["error"] and str(broken) in bad[0]["error"]
    good = [r for r in rows if r["status"] == "ok"]
    # two alphas, two fitted materials each (the floor and the plastic)
    assert sorted((r["param:plastic.alpha"], r["material"]) for r in good) == [
        ("0.1", "floor_white"), ("0.1", "plastic"), ("0.3", "floor_white"), ("0.3", "plastic")]
    plastic = {float(r["param:plastic.alpha"]): r for r in good if r["material"] == "plastic"}
    for r in plastic.values():
        assert r["model"] == "D+S" and float(r["n_lo68"]) <= float(r["n"]) * 1.05 and float(r["n_hi68"]) > 0
        assert float(r["rmse"]) > 0 and 0 < float(r["flip"]) < 1
    assert float(plastic[0.1]["n"]) > float(plastic[0.3]["n"])  # a smoother surface: a sharper highlight
    index = (out / "index.html").read_text()
    assert "nosuchbsdf" in index and "results.parquet" in index
    assert "jobs/plastic_ggx_a0.15__plastic.alpha=0.1__direct_16spp/plastic.html" in index
    assert (out / "jobs" / "plastic_ggx_a0.15__plastic.alpha=0.1__direct_16spp" / "plastic.html").is_file()
    # the sweep's plot: n and FLIP against alpha, embedded in the index and beside it for index.md
    assert "Sweep of plastic.alpha" in index and (out / "sweep_plastic.alpha.png").stat().st_size > 1000
    assert "](sweep_plastic.alpha.png)" in (out / "index.md").read_text()
    # the Parquet table holds the same rows as the CSV, typed
    import pyarrow.parquet as pq

    t = pq.read_table(str(out / "results.parquet")).to_pylist()
    assert [r["job"] for r in t] == [r["job"] for r in rows] and t[1]["spp"] == 16
    for a, b in zip(t, rows):
        for k in ("n", "k_d_g", "reduced_chi2", "flip"):
            if b[k] not in ("", "nan"):
                assert a[k] == float(b[k])  # the CSV holds the exact doubles
    # exactly one reference per (variant, integrator, spp) is in the store
    assert len(os.listdir(store / "references")) == 2
    capsys.readouterr()

    # resume: the two good jobs are not redone (their result.json stays as it is); the failing one is retried
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("jobs/plastic*/result.json")}
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "3 jobs (2 done earlier), 1 to run" in err
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert _comparable(batch.read_results_csv(str(out / "results.csv"))) == _comparable(rows)

    # a job whose result is gone is redone, with the same numbers (fits are seeded)
    job = out / "jobs" / "plastic_ggx_a0.15__plastic.alpha=0.3__direct_16spp"
    (job / "result.json").unlink()
    (job / "fit.json").unlink()
    assert main(argv) == 1
    assert "3 jobs (1 done earlier), 2 to run" in capsys.readouterr().err
    assert _differences(batch.read_results_csv(str(out / "results.csv")), rows) == []


# ------------------------------------------------------------------------------------------ sweep plots
def _row(alpha, material, n=None, lo=None, hi=None, flip=0.1, spp=16, status="ok", **other):
    return {"scene": "s.xml", "material": material, "integrator": "direct", "spp": spp, "status": status,
            "param:plastic.alpha": alpha, "n": n, "n_lo68": lo, "n_hi68": hi, "flip": flip,
            **{f"param:{k}": v for k, v in other.items()}}


def test_sweep_series_groups_by_everything_but_the_swept_value():
    from phongval.analysis import sweep_series

    rows = [_row(0.3, "plastic", 4.0, 3.5, 4.4, 0.2), _row(0.1, "plastic", 49.0, 47.0, 51.0, 0.3),
            _row(0.1, "floor", flip=0.01), _row(0.3, "floor", flip=0.02),
            _row(0.2, "plastic", 10.0, spp=64),  # another spp: a series of one value, not drawn
            _row(0.2, "plastic", status="error")]  # a failed job is no point
    series = sweep_series(rows, ["plastic.alpha"])["plastic.alpha"]
    by = {s.label: s for s in series}
    assert sorted(by) == ["s.xml: floor (direct, 16 spp)", "s.xml: plastic (direct, 16 spp)"]
    p = by["s.xml: plastic (direct, 16 spp)"]
    # sorted by alpha, each point carried over from its own row
    assert (p.x, p.n, p.n_lo68, p.n_hi68, p.flip) == ([0.1, 0.3], [49.0, 4.0], [47.0, 3.5], [51.0, 4.4], [0.3, 0.2])
    assert by["s.xml: floor (direct, 16 spp)"].n == [None, None]
    # a second swept parameter splits the series of the first
    two = [_row(a, "plastic", 5.0, **{"floor.reflectance": r}) for a in (0.1, 0.3) for r in (0.2, 0.5)]
    labels = sorted(s.label for s in sweep_series(two, ["plastic.alpha", "floor.reflectance"])["plastic.alpha"])
    assert labels == ["s.xml: plastic (direct, 16 spp, floor.reflectance=0.2)",
                      "s.xml: plastic (direct, 16 spp, floor.reflectance=0.5)"]


def test_sweep_plot_draws_the_intervals_and_walters_curve():
    from phongval.analysis import sweep_series
    from phongval.plots.sweeps import plot_sweep

    rows = [_row(a, "plastic", n, n - 1, n + 2) for a, n in ((0.05, 180.0), (0.1, 48.0), (0.3, 4.5))]
    fig = plot_sweep("plastic.alpha", sweep_series(rows, ["plastic.alpha"])["plastic.alpha"])
    ax_n, ax_f = fig.axes
    walter = [ln for ln in ax_n.get_lines() if ln.get_label().startswith("Walter")]
    assert len(walter) == 1
    a, n = walter[0].get_xdata(), walter[0].get_ydata()
    # Walter et al. 2007: Blinn-Phong n = 2/alpha^2 - 2, the mirror-lobe exponent a quarter of it
    np.testing.assert_allclose(n, (2 / a ** 2 - 2) / 4, rtol=1e-12)
    assert a.min() == pytest.approx(0.05) and a.max() == pytest.approx(0.3)
    # the error bars span [n_lo68, n_hi68] of each row
    bars = ax_n.containers[0]
    np.testing.assert_allclose(bars.lines[0].get_ydata(), [180.0, 48.0, 4.5])
    segs = bars.lines[2][0].get_segments()
    np.testing.assert_allclose([(s[0][1], s[1][1]) for s in segs], [(179, 182), (47, 50), (3.5, 6.5)])
    assert ax_n.get_xscale() == "log" and ax_n.get_yscale() == "log"
    np.testing.assert_allclose(ax_f.get_lines()[0].get_ydata(), [0.1, 0.1, 0.1])


# ---------------------------------------------------------------------------------------- Dask cluster
@pytest.mark.slow
def test_cluster_survives_a_killed_worker_and_matches_serial(tmp_path):
    from distributed import Client, LocalCluster

    body = SMALL + _plastic_sweep([0.05, 0.1, 0.2, 0.3]) + (
        f'[[scene]]\npath = "{SCENES}/diffuse_sphere_point.xml"\nintegrators = ["direct", "path"]\n')
    m = _manifest(tmp_path, body)
    serial = batch.run_batch(m, out=str(tmp_path / "serial"), store=str(tmp_path / "store-serial"), serial=True)
    assert serial["stats"]["failed"] == 0 and serial["stats"]["references_rendered"] == 6

    cluster = LocalCluster(n_workers=3, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    killed, stop = [], threading.Event()

    def killer():  # SIGKILL a worker process while it executes a fit task
        while not stop.is_set():
            for addr, (pid, keys) in client.run(batch.worker_status).items():
                if any(k.startswith("phongval-fit-") for k in keys):
                    time.sleep(0.3)
                    os.kill(pid, signal.SIGKILL)
                    killed.append((pid, keys))
                    return
            time.sleep(0.05)

    try:
        pids_before = set(client.run(os.getpid).values())
        thread = threading.Thread(target=killer, daemon=True)
        thread.start()
        res = batch.run_batch(m, out=str(tmp_path / "cluster"), store=str(tmp_path / "store-cluster"),
                              client=client)
        stop.set()
        thread.join(30)
        client.wait_for_workers(3, timeout=60)
        pids_after = set(client.run(os.getpid).values())
    finally:
        stop.set()
        client.close()
        cluster.close()
    assert killed, "no worker was killed during the batch"
    pid, keys = killed[0]
    assert pid in pids_before and pid not in pids_after  # the nanny started a new worker process
    # nothing lost: every job done, by a live process, and the table is the serial one to the last bit
    assert res["stats"]["failed"] == 0 and len(res["results"]) == 6
    job = next(k for k in keys if k.startswith("phongval-fit-"))[len("phongval-fit-"):-9]
    assert res["results"][job]["status"] == "ok" and res["results"][job]["pid"] != pid
    assert _differences(res["rows"], serial["rows"]) == []
    assert (tmp_path / "cluster" / "results.csv").read_text().count("\n") == len(serial["rows"]) + 1
    a = batch.read_results_csv(str(tmp_path / "cluster" / "results.csv"))
    b = batch.read_results_csv(str(tmp_path / "serial" / "results.csv"))
    assert _differences(a, b) == []
    # one reference per (variant, integrator, spp), each rendered once, all complete
    refs = sorted(p for p in os.listdir(tmp_path / "store-cluster" / "references") if p.endswith(".exr"))
    assert len(refs) == 6 == sum(1 for r in res["references"].values() if r.get("rendered"))
    from phongval.reference import load_reference

    for p in refs:
        assert load_reference(str(tmp_path / "store-cluster" / "references" / p)).meta["key"] == p[:-4]
    assert all(math.isfinite(float(r["n"])) for r in a if r["material"] == "plastic")


@pytest.mark.slow
def test_scheduler_address_runs_on_an_existing_cluster_and_records_failures(tmp_path, capsys):
    from distributed import LocalCluster

    broken = tmp_path / "broken.xml"
    broken.write_text("<scene version='3.0.0'><shape type='ply'><string name='filename' value='gone.ply'/></shape>"
                      "</scene>")
    m = _manifest(tmp_path, SMALL + _plastic_sweep([0.2]) + f'[[scene]]\npath = "{broken}"\n')
    out = tmp_path / "out"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        code = main(["batch", m, "--scheduler", cluster.scheduler_address, "--out", str(out), "--store",
                     str(tmp_path / "store")])
        # the cluster is someone else's: the batch leaves it running
        assert cluster.scheduler_info["workers"] and len(cluster.workers) == 2
    assert code == 1
    assert f"Dask: scheduler {cluster.scheduler_address}" in capsys.readouterr().err
    rows = batch.read_results_csv(str(out / "results.csv"))
    assert [(r["material"], r["status"]) for r in rows] == [("floor_white", "ok"), ("plastic", "ok"), ("", "error")]
    assert "gone.ply" in rows[2]["error"] and "gone.ply" in (out / "index.md").read_text()
    assert json.loads((out / "jobs" / "broken__path_16spp" / "result.json").read_text())["status"] == "error"
