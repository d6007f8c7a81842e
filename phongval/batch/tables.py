"""The batch's results: one table (results.csv, results.parquet) with a row per (job, material), and its index."""

from __future__ import annotations

import csv
import html
import os

from ..imageio import atomic_path
from ..report.index import IndexRow, write_index_pages
from ..report.tables import format_or_dash
from .manifest import Manifest, format_value

# --------------------------------------------------------------------------------------------------- table
COLUMNS = [("job", "string"), ("scene", "string"), ("variant", "string"), ("integrator", "string"),
           ("spp", "int64"), ("batches", "int64"), ("seed", "int64"), ("resolution", "string"),
           ("material", "string"), ("status", "string"), ("error", "string"), ("model", "string")] + \
          [(f"{k}_{c}", "double") for k in ("k_a", "k_d", "k_s") for c in "rgb"] + \
          [("n", "double"), ("n_median", "double"), ("n_lo68", "double"), ("n_hi68", "double"),
           ("sigma_model", "double"), ("reduced_chi2", "double"), ("reduced_chi2_noise_only", "double"),
           ("rmse", "double"), ("rel_mse", "double"), ("smape", "double"), ("flip", "double"),
           ("ciede2000", "double"), ("pixels", "int64"), ("posterior_converged", "bool"), ("ess", "double"),
           ("correspondence_passed", "bool"), ("reference_key", "string"),
           ("render_s", "double"), ("reference_task_s", "double"), ("fit_task_s", "double")]


# the only columns that differ between runs of the same batch (wall times)
TIMING_COLUMNS = ("render_s", "reference_task_s", "fit_task_s")


def table_rows(manifest: Manifest, results: dict) -> list[dict]:
    rows = []
    for job in manifest.jobs:
        r = results[job.slug]
        o = job.options
        base = {"job": job.slug, "scene": os.path.basename(job.source),
                "variant": ", ".join(f"{k}={format_value(v)}" for k, v in job.params),
                "integrator": job.integrator, "spp": job.spp, "batches": o["batches"], "seed": o["seed"],
                "resolution": "x".join(map(str, o["resolution"])) if o["resolution"] else "",
                **{f"param:{k}": v for k, v in job.params},
                "reference_task_s": r["reference"].get("seconds"), "fit_task_s": r.get("seconds")}
        if r["status"] != "ok":
            rows.append({**base, "material": "", "status": "error", "error": r["error"]})
            continue
        fit = r["fit"]
        base.update(integrator=fit["integrator"], correspondence_passed=fit["correspondence_passed"],
                    reference_key=fit["reference_key"], render_s=fit["render_seconds"])
        for name in sorted(set(fit["materials"]) | set(fit["not_fitted"])):
            if name in fit["not_fitted"]:
                rows.append({**base, "material": name, "status": "not fitted", "error": fit["not_fitted"][name]})
                continue
            f = fit["materials"][name]
            row = {**base, "material": name, "status": "ok", "error": "", "model": f["model"],
                   "n": f["n"], "n_median": f["n_median"], "n_lo68": (f["n_ci68"] or [None, None])[0],
                   "n_hi68": (f["n_ci68"] or [None, None])[1], "sigma_model": f["sigma_model"],
                   "reduced_chi2": f["reduced_chi2"], "reduced_chi2_noise_only": f["reduced_chi2_noise_only"],
                   "pixels": f["pixels"], "posterior_converged": f["converged"], "ess": f["ess"],
                   **{k: f["metrics"][k] for k in ("rmse", "rel_mse", "smape", "flip", "ciede2000")}}
            for k in ("k_a", "k_d", "k_s"):
                for c, ch in enumerate("rgb"):
                    row[f"{k}_{ch}"] = f[k][c]
            rows.append(row)
    return rows


def _columns(manifest: Manifest, rows: list[dict]) -> list[tuple[str, str]]:
    cols = list(COLUMNS)
    at = [c for c, _ in cols].index("integrator")
    for name in reversed(manifest.param_columns):
        vals = [r[f"param:{name}"] for r in rows if f"param:{name}" in r]
        cols.insert(at, (f"param:{name}", "double" if all(isinstance(v, float) for v in vals) else "string"))
    return cols


def _csv_value(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(float(v))  # shortest round-trip form (of a numpy scalar too): the CSV holds the exact doubles
    return str(v)


def write_tables(out: str, manifest: Manifest, rows: list[dict]) -> tuple[str, str]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = _columns(manifest, rows)
    names = [c for c, _ in cols]
    csv_path = os.path.join(out, "results.csv")
    with atomic_path(csv_path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(names)
            for r in rows:
                w.writerow([_csv_value(r.get(c)) for c in names])
    types = {"string": pa.string(), "int64": pa.int64(), "double": pa.float64(), "bool": pa.bool_()}
    schema = pa.schema([(c, types[t]) for c, t in cols])
    data = {c: [(str(r[c]) if t == "string" and r.get(c) is not None else r.get(c)) for r in rows] for c, t in cols}
    table = pa.table(data, schema=schema)
    pq_path = os.path.join(out, "results.parquet")
    with atomic_path(pq_path) as tmp:
        pq.write_table(table, tmp)
    return csv_path, pq_path


def read_results_csv(path: str) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def write_batch_index(out: str, manifest: Manifest, rows: list[dict], summary: str,
                      plots: list[tuple[str, str, bytes]] = ()) -> tuple[str, str]:
    """index.html and index.md (phongval.report.index.write_index_pages): the summary, the sweep plots
    (phongval.plots.sweeps.write_sweep_plots: (param, file, png)), a row per job and material."""
    head = ["job", "variant", "integrator", "spp", "material", "status", "model", "K_D (g)", "K_S (g)", "n [68%]",
            "red. chi2", "RMSE", "FLIP"]

    def cells(r):
        lo, hi = r.get("n_lo68"), r.get("n_hi68")
        n68 = f" [{format_or_dash(lo)}, {format_or_dash(hi)}]" if lo is not None else ""
        status = r["status"] if r["status"] == "ok" else f"{r['status']}: {r['error']}"
        return (r["job"], r["variant"] or "-", r["integrator"], str(r["spp"]), r["material"] or "-", status,
                r.get("model") or "-", format_or_dash(r.get("k_d_g")), format_or_dash(r.get("k_s_g")),
                format_or_dash(r.get("n")) + n68, format_or_dash(r.get("reduced_chi2")),
                format_or_dash(r.get("rmse")), format_or_dash(r.get("flip")))

    note = ("K values are the green channel (results.csv and results.parquet hold r, g and b, with full precision); "
            "n is the optimum with its 68% posterior interval.")
    intro = (f"{html.escape(summary)}</p><p>Table: <a href='results.csv'>results.csv</a>, "
             f"<a href='results.parquet'>results.parquet</a>. {html.escape(note)}",
             f"{summary}\n\nTable: [results.csv](results.csv), [results.parquet](results.parquet). {note}")
    table = [IndexRow(cells=cells(r), link=(4, r.get("page"), r.get("md"))) for r in rows]
    figures = [(f"Sweep of {param}", name, png) for param, name, png in plots]
    return write_index_pages(out, f"phongval batch: {os.path.basename(manifest.path)}", intro, head, table, figures,
                             width=1300)
