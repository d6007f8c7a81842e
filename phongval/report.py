"""Reports: per material a self-contained HTML page (images embedded) and a Markdown page with PNG figures, an index
page, and the fitted materials as Wavefront MTL.

MTL convention: MTL's Kd is an albedo, so phongval writes Kd = pi K_D (a diffuse BSDF's rho), and likewise
Ka = pi K_A and Ks = pi K_S, with Ns = n. A renderer that computes (Kd/pi)(N.L) E reproduces phongval's radiance;
one that uses Kd (N.L) E directly (legacy OpenGL) must divide the three colours by pi.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os

import numpy as np

__all__ = ["write_material_report", "write_index", "write_mtl", "MAX_FIGURE_WIDTH"]

MAX_FIGURE_WIDTH = 512  # pixels


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _tonemap(img: np.ndarray, scale: float) -> np.ndarray:
    from .imageio import srgb_encode

    return srgb_encode(np.nan_to_num(img) / scale)


def _save(fig, path: str) -> bytes:
    """Save a figure as PNG no wider than MAX_FIGURE_WIDTH; returns the bytes."""
    w_in = fig.get_size_inches()[0]
    dpi = min(100, MAX_FIGURE_WIDTH / w_in)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    _plt().close(fig)
    data = buf.getvalue()
    from .imageio import atomic_path

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return data


def figure_strip(ref_mean, phong, dep, path: str) -> bytes:
    plt = _plt()
    scale = float(np.percentile(ref_mean[dep.mask], 99.5)) if dep.mask.any() else 1.0
    scale = scale or 1.0
    fig, axes = plt.subplots(1, 4, figsize=(10.24, 2.6))
    res = np.where(dep.mask, np.nan_to_num(dep.residual).mean(axis=-1), np.nan)  # NaN off the material
    z = np.where(dep.mask, np.nan_to_num(dep.sigma_units).mean(axis=-1), np.nan)
    lim = float(np.nanpercentile(np.abs(res), 99)) if np.isfinite(res).any() else 1.0
    panels = [(_tonemap(ref_mean, scale), "reference (Mitsuba)", None),
              (_tonemap(phong, scale), "Phong fit", None),
              (res, "reference - Phong", ("RdBu_r", -lim or -1, lim or 1)),
              (z, "residual / sigma", ("RdBu_r", -5, 5))]
    for ax, (img, title, cmap) in zip(axes, panels):
        if cmap:
            im = ax.imshow(img, cmap=cmap[0], vmin=cmap[1], vmax=cmap[2])
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02)
        else:
            ax.imshow(np.clip(img, 0, 1))
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    # fixed margins: tight_layout would draw the figure once more to measure it (a third of the report's time)
    fig.subplots_adjust(left=0.01, right=0.97, bottom=0.02, top=0.88, wspace=0.12)
    return _save(fig, path)


def figure_angles(dep, path: str) -> bytes:
    from matplotlib.ticker import NullLocator

    plt = _plt()
    keys = [("theta_i", "theta_i (N, L)"), ("theta_o", "theta_o (N, V)"), ("alpha", "alpha (V, R)"),
            ("theta_h", "theta_h (N, H)")]
    fig, axes = plt.subplots(1, 4, figsize=(10.24, 2.8), sharey=True)
    for ax, (key, label) in zip(axes, keys):
        for light, per in list(dep.angles.items())[:6]:
            b = per[key]
            if not b["count"]:
                continue
            e = np.array(b["edges_deg"])
            mid = 0.5 * (e[:-1] + e[1:])
            ax.plot(mid, np.array(b["rms_sigma"], dtype=float), marker="o", ms=3, label=light[:14])
        ax.axhline(1.0, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(f"{label}, degrees", fontsize=8)
        ax.set_yscale("log")
        ax.yaxis.set_minor_locator(NullLocator())  # log-axis minor ticks cost more than the plot itself
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("RMS residual / sigma", fontsize=8)
    axes[0].legend(fontsize=6)
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.18, top=0.96, wspace=0.08)
    return _save(fig, path)


def figure_corner(fit, path: str) -> bytes | None:
    samples = np.array(fit.correlations.get("samples_thinned") or [])
    names = fit.correlations.get("names") or []
    if samples.ndim != 2 or len(samples) < 10:
        return None
    want = [n for n in ("k_a.g", "k_d.g", "k_s.g", "log10_n", "log10_sigma_model") if n in names]
    idx = [names.index(n) for n in want]
    plt = _plt()
    k = len(idx)
    fig = plt.figure(figsize=(5.12, 5.12))
    from matplotlib.ticker import MaxNLocator, NullLocator

    # the lower triangle only; tick labels on the outer row and column, three ticks each, none inside: axes and
    # ticks are where matplotlib spends its time
    for i in range(k):
        for j in range(i + 1):
            ax = fig.add_subplot(k, k, i * k + j + 1)
            if i == j:
                ax.hist(samples[:, idx[i]], bins=30, color="#4477aa")
            else:
                ax.plot(samples[:, idx[j]], samples[:, idx[i]], ",", color="#4477aa", alpha=0.4)
            ax.xaxis.set_major_locator(MaxNLocator(3) if i == k - 1 else NullLocator())
            ax.yaxis.set_major_locator(MaxNLocator(3) if j == 0 and i > 0 else NullLocator())
            ax.tick_params(labelsize=5)
            if i == k - 1:
                ax.set_xlabel(want[j], fontsize=6)
            if j == 0 and i > 0:
                ax.set_ylabel(want[i], fontsize=6)
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.1, top=0.98, wspace=0.08, hspace=0.08)
    return _save(fig, path)


def _param_rows(fit) -> list[tuple[str, str, str, str, str]]:
    rows = []
    post = fit.posterior or {}
    opt = fit.optimum
    for key in ("k_a", "k_d", "k_s"):
        for c, ch in enumerate("rgb"):
            name = f"{key}.{ch}"
            o = opt[key][c]
            p = post.get(name)
            if p is None and o == 0:
                continue
            rows.append((name, f"{o:.6g}", f"{p['median']:.6g} +/- {p['stderr']:.2g}" if p else "-",
                         f"[{p['ci68'][0]:.5g}, {p['ci68'][1]:.5g}]" if p else "-",
                         f"[{p['ci95'][0]:.5g}, {p['ci95'][1]:.5g}]" if p else "-"))
    for key, col in (("n", "n"), ("sigma_model", "sigma_model")):
        if opt.get(key) is not None:
            p = post.get(col)
            rows.append((key, f"{opt[key]:.6g}", f"{p['median']:.6g}" if p else "-",
                         f"[{p['ci68'][0]:.5g}, {p['ci68'][1]:.5g}]" if p else "-",
                         f"[{p['ci95'][0]:.5g}, {p['ci95'][1]:.5g}]" if p else "-"))
    return rows


def _correlations(fit, threshold=0.1) -> list[tuple[str, str, float]]:
    names = fit.correlations.get("names") or []
    m = np.array(fit.correlations.get("matrix") or [], dtype=float)  # an undefined (null) correlation is NaN
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(m[i, j]) > threshold:
                out.append((names[i], names[j], float(m[i, j])))
    return sorted(out, key=lambda t: -abs(t[2]))


def _sections(fit, dep, context) -> list[tuple[str, list[str], list[list[str]]]]:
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
         [list(r) for r in _param_rows(fit)]),
        ("Correlations above 0.1", ["parameter", "parameter", "correlation"],
         [[a, b, f"{v:+.3f}"] for a, b, v in _correlations(fit)]),
        ("Left out", ["term", "reason"], [[k, v] for k, v in fit.left_out.items()] or [["-", "nothing"]]),
        ("Models compared", ["model", "free parameters", "BIC", "AIC", "chi-square"],
         [[m, str(v["k"]), f"{v['bic']:.6g}", f"{v['aic']:.6g}", f"{v['chi2']:.6g}"] for m, v in fit.models.items()]),
        ("Chain diagnostics", ["quantity", "value"],
         [[k, f"{v:.4g}" if isinstance(v, float) else str(v)] for k, v in d.items() if k != "tau"]
         + [[f"tau {k}", f"{v:.3g}" if v is not None else "-"] for k, v in (d.get("tau") or {}).items()]),
        ("Metrics (material pixels)", ["metric", "value"], [[k, f"{v:.5g}"] for k, v in dep.metrics.items()]),
        ("Angular coverage (degrees)", ["angle", "min", "max"],
         [[k, f"{v[0]:.1f}", f"{v[1]:.1f}"] for k, v in dep.coverage.items()]),
        ("Timings (s)", ["stage", "seconds"],
         [[k, f"{v:.4g}" if isinstance(v, float) else str(v)] for k, v in {**fit.timings,
                                                                          **context.get("timings", {})}.items()]),
        ("Overrides made to the scene", ["override"], [[o] for o in context.get("overrides", [])] or [["none"]]),
        ("Correspondence with Mitsuba", ["quantity", "value"],
         [[k, str(v)] for k, v in (context.get("correspondence") or {}).items()])]
    if context.get("split"):
        out.append(("Departure split (path vs direct)", ["part", "RMSE", "rel. MSE", "FLIP"],
                    [[k, f"{v['rmse']:.4g}", f"{v['rel_mse']:.4g}", f"{v['flip']:.4g}"]
                     for k, v in context["split"].items()]))
    return out


def write_material_report(folder: str, scene_label: str, fit, dep, reference_mean: np.ndarray, context: dict
                          ) -> tuple[str, str]:
    """Write <material>.html (self-contained) and <material>.md with PNGs in <material>_files/."""
    os.makedirs(folder, exist_ok=True)
    base = fit.material.replace(os.sep, "_")
    files = os.path.join(folder, f"{base}_files")
    os.makedirs(files, exist_ok=True)
    figs = [("Reference, Phong fit and residuals", "strip.png",
             figure_strip(reference_mean, dep.phong, dep, os.path.join(files, "strip.png"))),
            ("Residuals by angle, per light", "angles.png", figure_angles(dep, os.path.join(files, "angles.png")))]
    corner = figure_corner(fit, os.path.join(files, "corner.png"))
    if corner:
        figs.append(("Posterior (corner plot)", "corner.png", corner))
    sections = _sections(fit, dep, context)
    title = f"{scene_label}: {fit.material}"
    # HTML
    h = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
         "<style>body{font-family:sans-serif;max-width:1100px;margin:1em auto}table{border-collapse:collapse;"
         "margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}img{max-width:100%}</style>",
         f"</head><body><h1>{html.escape(title)}</h1><p><a href='index.html'>index</a></p>"]
    for cap, _, data in figs:
        h.append(f"<h2>{html.escape(cap)}</h2><img alt='{html.escape(cap)}' "
                 f"src='data:image/png;base64,{base64.b64encode(data).decode()}'>")
    for name, header, rows in sections:
        h.append(f"<h2>{html.escape(name)}</h2><table><tr>" + "".join(f"<th>{html.escape(x)}</th>" for x in header)
                 + "</tr>" + "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in r) + "</tr>"
                                     for r in rows) + "</table>")
    # records how many images decoded, for a browser check (tests/test_browser.py) or a reader's devtools
    h.append("<script>window.addEventListener('load',function(){var i=Array.prototype.slice.call(document.images);"
             "document.body.setAttribute('data-images-loaded',i.filter(function(x){return x.complete&&"
             "x.naturalWidth>0}).length+'/'+i.length)})</script>")
    h.append("</body></html>")
    html_path = os.path.join(folder, f"{base}.html")
    md_path = os.path.join(folder, f"{base}.md")
    from .imageio import atomic_path

    with atomic_path(html_path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(h))
    m = [f"# {title}", "", "[index](index.md)", ""]
    for cap, fname, _ in figs:
        m += [f"## {cap}", "", f"![{cap}]({base}_files/{fname})", ""]
    for name, header, rows in sections:
        m += [f"## {name}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        m += ["| " + " | ".join(str(x).replace("|", "\\|") for x in r) + " |" for r in rows] + [""]
    with atomic_path(md_path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(m))
    return html_path, md_path


def write_index(folder: str, entries: list[dict]) -> tuple[str, str]:
    """index.html and index.md linking every material report: entries have scene, material, model, page (html),
    md, and the headline figures."""
    from .imageio import write_text

    cols = ["scene", "material", "model", "K_D (g)", "K_S (g)", "n", "red. chi2", "FLIP"]

    def row(e):
        return [e["scene"], e["material"], e["model"], e["k_d"], e["k_s"], e["n"], e["reduced_chi2"], e["flip"]]

    h = ["<!doctype html><html><head><meta charset='utf-8'><title>phongval reports</title><style>body{font-family:"
         "sans-serif;max-width:1100px;margin:1em auto}td,th{border:1px solid #ccc;padding:2px 6px}table{border-"
         "collapse:collapse}</style></head><body><h1>phongval reports</h1><table><tr>"
         + "".join(f"<th>{c}</th>" for c in cols) + "</tr>"]
    for e in entries:
        cells = row(e)
        cells[1] = f"<a href='{html.escape(e['page'])}'>{html.escape(e['material'])}</a>" if e.get("page") else \
            html.escape(e["material"])
        h.append("<tr>" + "".join(f"<td>{c if i == 1 else html.escape(str(c))}</td>" for i, c in enumerate(cells))
                 + "</tr>")
    h.append("</table></body></html>")
    m = ["# phongval reports", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for e in entries:
        cells = row(e)
        if e.get("md"):
            cells[1] = f"[{e['material']}]({e['md']})"
        m.append("| " + " | ".join(str(c) for c in cells) + " |")
    paths = (os.path.join(folder, "index.html"), os.path.join(folder, "index.md"))
    for p, text in zip(paths, ("\n".join(h), "\n".join(m) + "\n")):
        write_text(p, text)
    return paths


def write_mtl(path: str, fits: dict) -> str:
    """The fitted materials as Wavefront MTL (Ka, Kd, Ks = pi x phongval's K; Ns = n; see the module docstring)."""
    from .imageio import atomic_path

    lines = ["# phongval fit: Kd = pi K_D (albedo), Ka = pi K_A, Ks = pi K_S, Ns = n", ""]
    for name, fit in fits.items():
        o = fit.optimum
        lines.append(f"newmtl {name}")
        for key, mtl in (("k_a", "Ka"), ("k_d", "Kd"), ("k_s", "Ks")):
            lines.append(f"{mtl} " + " ".join(f"{math.pi * v:.6g}" for v in o[key]))
        lines.append(f"Ns {o['n'] if o.get('n') is not None else 0:.6g}")
        lines.append("illum 2")
        lines.append("")
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(lines))
    return path
