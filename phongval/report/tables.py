"""The tables of a material page (fit statistics, parameters, models, diagnostics, family, metrics, ...), shared by
its HTML and Markdown forms."""

from __future__ import annotations

import numpy as np

from ..fitting.family import GRAZING_DEG, MEMBERS


def sigma_model_upper_limit(fit) -> float | None:
    """sigma_model's 95% upper limit where its optimum lies below its own 68% interval (at its prior floor: the data
    bound it from above only), else None. The parameters table, the warnings and the index show it so."""
    post = (getattr(fit, "posterior", None) or {}).get("sigma_model") or {}
    if post.get("ci68") and fit.params.sigma_model < post["ci68"][0]:
        return float((post.get("ci95") or post["ci68"])[1])
    return None


def param_rows(fit) -> list[tuple[str, str, str, str, str]]:
    rows = []
    post = fit.posterior or {}
    for key in ("k_a", "k_d", "k_s"):
        for ch in "rgb":
            name = f"{key}.{ch}"
            o = fit.params.value(name)
            p = post.get(name)
            if p is None and o == 0:
                continue
            rows.append((name, f"{o:.6g}", f"{p['median']:.6g} +/- {p['stderr']:.2g}" if p else "-",
                         f"[{p['ci68'][0]:.5g}, {p['ci68'][1]:.5g}]" if p else "-",
                         f"[{p['ci95'][0]:.5g}, {p['ci95'][1]:.5g}]" if p else "-"))
    for key, col in (("n", "n"), ("sigma_model", "sigma_model")):
        if fit.params.value(key) is not None:
            p = post.get(col)
            o = fit.params.value(key)
            limit = sigma_model_upper_limit(fit) if key == "sigma_model" else None
            if limit is not None:
                rows.append((key, f"{o:.3g} (at its prior floor)", "-", "-", f"< {limit:.5g} (upper limit)"))
                continue
            rows.append((key, f"{o:.6g}", f"{p['median']:.6g}" if p else "-",
                         f"[{p['ci68'][0]:.5g}, {p['ci68'][1]:.5g}]" if p else "-",
                         f"[{p['ci95'][0]:.5g}, {p['ci95'][1]:.5g}]" if p else "-"))
    return rows


def strong_correlations(fit, threshold=0.1) -> list[tuple[str, str, float]]:
    names = fit.correlations.get("names") or []
    m = np.array(fit.correlations.get("matrix") or [], dtype=float)  # an undefined (null) correlation is NaN
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(m[i, j]) > threshold:
                out.append((names[i], names[j], float(m[i, j])))
    return sorted(out, key=lambda t: -abs(t[2]))


def format_or_dash(v, fmt: str = ".4g") -> str:
    """A table cell: a number in `fmt`, "-" for a missing value (None or ""), anything else as text."""
    if v is None or (isinstance(v, str) and v == ""):
        return "-"
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return format(v, fmt)
    return str(v)


def family_table(fit) -> dict | None:
    """The fit's model-family table (fit.extra["family"], phongval.fitting.family), None when it has none."""
    return (getattr(fit, "extra", None) or {}).get("family")


def family_rows(table: dict) -> list[list[str]]:
    """The family table's rows (phongval.fitting.family): per member its chosen model, K_S and n (green) with Laplace
    68% widths, BIC against classic, the noise-only reduced chi-square and the residual overall and at grazing view."""
    rows = []
    for m in MEMBERS:
        r = table.get(m)
        if r is None:
            continue
        if "error" in r:
            rows.append([r["label"], "not fitted: " + r["error"]] + ["-"] * 6)
            continue
        lap = r.get("laplace") or {}
        ks = format_or_dash(r["k_s"][1]) + (f" +/- {lap['k_s'][1]:.2g}" if lap.get("k_s") else "")
        n = "-" if r["n"] is None else format_or_dash(r["n"]) + (f" [{lap['n_ci68'][0]:.4g}, {lap['n_ci68'][1]:.4g}]"
                                                     if lap.get("n_ci68") else "")
        res, gz = r["residual"]["all"], r["residual"]["grazing"]
        rel = lambda x: "-" if x is None else f"{100 * x:.3g}%"  # noqa: E731
        label = r["label"] + (" (= classic, reparametrised)" if r.get("same_fit_as") else "")
        if r.get("f0"):
            label += f" (F0 = {r['f0'][1]:.3g}: {r.get('f0_source', '')})"
        rows.append([label, r["model"], ks,
                     n, f"{r['bic']:.6g} ({r['delta_bic']:+.1f})", format_or_dash(r["reduced_chi2_noise_only"]),
                     rel(res["relative_rms"]), f"{rel(gz['relative_rms'])} ({gz['pixels']} px)"])
    return rows


def _timing_rows(timings: dict) -> list[list[str]]:
    """One row per timing; a nested table (the run's stages, phongval.clock) one row per entry."""
    rows = []
    for k, v in timings.items():
        if isinstance(v, dict):
            rows += [[f"{k}: {sk}", f"{sv:.4g}"] for sk, sv in v.items()]
        else:
            rows.append([k, f"{v:.4g}" if isinstance(v, float) else str(v)])
    return rows


PER_PARAMETER_KEYS = ("tau", "per_parameter", "interval_scale")  # shown as the per-parameter table


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list) and all(isinstance(x, (int, float)) for x in v):
        return ", ".join(_cell(x) for x in v)
    return "-" if v is None else str(v)


def _flat(d: dict, prefix: str = "") -> list[list[str]]:
    """Rows (dotted key, value) of a nested dict: a table, never a printed Python dict; a list of records (nlopt's
    stages) as one row of `key: value` pairs each."""
    rows = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            rows += _flat(v, key + ".") if v else [[key, "-"]]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            rows += [[f"{key}[{i}]", ", ".join(f"{a}: {_cell(b)}" for a, b in x.items())] for i, x in enumerate(v)]
        else:
            rows.append([key, _cell(v)])
    return rows


def _per_parameter_rows(d: dict) -> list[list[str]]:
    per, tau, scale = d.get("per_parameter") or {}, d.get("tau") or {}, d.get("interval_scale") or {}
    names = list(dict.fromkeys(list(tau) + list(per)))
    return [[n, _cell(tau.get(n)), _cell((per.get(n) or {}).get("rhat")), _cell((per.get(n) or {}).get("ess_bulk")),
             _cell((per.get(n) or {}).get("ess_tail")), _cell(scale.get(n))] for n in names] or [["-"] * 6]


def report_sections(fit, dep, context) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows) tables shared by the HTML and Markdown pages."""
    c = fit.chi2
    d = fit.diagnostics
    out = [("Fit statistics", ["quantity", "value"], [
        ["model", f"{fit.model} ({fit.reason})"], ["pixels", str(fit.n_pixels)],
        ["chi-square", f"{c['chi2']:.6g}"], ["degrees of freedom", str(c["dof"])],
        ["reduced chi-square", f"{c['reduced_chi2']:.5g}"],
        ["reduced chi-square, noise only (sigma_model = 0)", f"{c['reduced_chi2_noise_only']:.5g}"],
        ["AIC", f"{c['aic']:.6g}"], ["BIC", f"{c['bic']:.6g}"]]),
        ("Parameters", ["parameter", "optimum", "median +/- stderr", "68% interval", "95% interval"],
         [list(r) for r in param_rows(fit)]),
        ("Correlations above 0.1", ["parameter", "parameter", "correlation"],
         [[a, b, f"{v:+.3f}"] for a, b, v in strong_correlations(fit)]),
        ("Left out", ["term", "reason"], [[k, v] for k, v in fit.left_out.items()] or [["-", "nothing"]]),
        ("Models compared", ["model", "free parameters", "BIC", "AIC", "chi-square"],
         [[m, str(v["k"]), f"{v['bic']:.6g}", f"{v['aic']:.6g}", f"{v['chi2']:.6g}"] for m, v in fit.models.items()]),
        ("Chain diagnostics", ["quantity", "value"],
         _flat({k: v for k, v in d.items() if k not in PER_PARAMETER_KEYS})),
        ("Chain diagnostics per parameter", ["parameter", "tau (steps)", "R-hat", "bulk ESS", "tail ESS",
                                             "interval scale (sandwich)"], _per_parameter_rows(d)),
        ("What would fix the departure: the model family on these pixels (Laplace 68% widths)",
         ["member", "model", "K_S (g)", "n [68%]", "BIC (minus classic)", "noise-only red. chi2", "residual RMS",
          f"residual RMS, theta_o > {GRAZING_DEG:.0f} deg"],
         family_rows(family_table(fit) or {}) or [["not fitted", "-" if not context.get("short_page") else
                                                   "Phong reproduces this material within the noise (--full fits "
                                                   "the family)"] + ["-"] * 6]),
        ("Metrics (material pixels)", ["metric", "value"], [[k, f"{v:.5g}"] for k, v in dep.metrics.items()]),
        ("Angular coverage (degrees)", ["angle", "min", "max"],
         [[k, f"{v[0]:.1f}", f"{v[1]:.1f}"] for k, v in dep.coverage.items()]),
        ("Timings (s)", ["stage", "seconds"], _timing_rows({**fit.timings, **context.get("timings", {})})),
        ("Overrides made to the scene", ["override"], [[o] for o in context.get("overrides", [])] or [["none"]]),
        ("Correspondence with Mitsuba", ["quantity", "value"],
         [[k, str(v)] for k, v in (context.get("correspondence") or {}).items()]),
        ("Made by", ["quantity", "value"], [[k, str(v)] for k, v in (context.get("provenance") or {}).items()])]
    if context.get("lighting_error"):
        out.append(("Lighting error of the caster's light model (white Lambertian scene)", ["quantity", "value"],
                    [[k, f"{v:.4g}" if isinstance(v, float) else str(v)]
                     for k, v in context["lighting_error"].items()]))
    sp = context.get("split")
    if sp:
        out.append(("Departure split: the Phong lobe against the caster's transport", ["part", "RMS", "share"],
                    [["material: reference - Mitsuba(fitted Phong)", f"{sp['material']['rms']:.4g}",
                      f"{100 * sp['material']['share']:.1f}%"],
                     ["transport: Mitsuba(fitted Phong) - caster", f"{sp['transport']['rms']:.4g}",
                      f"{100 * sp['transport']['share']:.1f}%"],
                     ["total: reference - caster", f"{sp['total']['rms']:.4g}", "100%"],
                     ["cross term 2 mean(material . transport)", f"{sp['cross_term']:.4g}", "-"],
                     ["noise of the material part (RMS sigma)", f"{sp['material']['noise_rms']:.4g}", "-"]]))
    tf = context.get("transport_fit")
    if tf:
        out.append(transport_fit_table(tf))
    out += list(context.get("extra_tables", []))  # (title, header, rows) made by the caller (the BSDF-space view)
    return out


def transport_fit_table(tf: dict) -> tuple[str, list[str], list[list[str]]]:
    """The transport-aware fit beside the caster's (phongval.fitting.transport): per parameter the caster's optimum and
    68% width, the transport-aware optimum and standard error, and their distance in the caster's widths."""
    g = format_or_dash
    rows = [[p, g(c["caster"]), g(c["caster_width68"]), g(c["transport"]), g(c["transport_stderr"]),
             format_or_dash(c["distance_widths"], ".3g")] for p, c in tf["caster_comparison"]["parameters"].items()]
    rows.append(["renders, seconds (the whole scene)", str(tf.get("renders", "-")), "-", g(tf.get("seconds")), "-",
                 "-"])
    return ("Transport-aware fit: Mitsuba's path tracer in the loop, beside the caster's fit",
            ["parameter", "caster", "caster 68% width", "transport-aware", "standard error",
             "distance (caster 68% widths)"], rows)
