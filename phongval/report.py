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
import warnings

import numpy as np

from .fitting.family import GRAZING_DEG, MEMBERS, family_sentences
from .imageio import atomic_path, srgb_encode, write_text
from .viewer import VIEWER_SCRIPT, VIEWER_STYLE, comparison_html, png_bytes

__all__ = ["write_material_report", "write_index", "write_mtl", "pyplot", "save_figure", "verdict", "anomalies",
           "thumbnail_png", "split_sentence", "transport_fit_table", "MAX_FIGURE_WIDTH", "NOISE_VERDICT",
           "SPP_CAPTION"]

MAX_FIGURE_WIDTH = 1024  # pixels: a figure strip of four images, each about 250 px wide
NOISE_VERDICT = 2.0  # noise-only reduced chi-square up to which Phong "reproduces the material within the noise"
MIN_BIN_FRACTION = 0.02  # an angle bin speaks for the verdict when it holds at least this share of the pixels
THUMB_WIDTH = 160  # pixels, reference | Phong side by side
SPP_CAPTION = "Error against run time: posterior widths and the reference's noise against spp and seconds"


def pyplot():
    """matplotlib.pyplot on the Agg backend (imported on first use: matplotlib takes ~0.5 s to import)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _tonemap(img: np.ndarray, scale: float) -> np.ndarray:
    return srgb_encode(np.nan_to_num(img) / scale)


def save_figure(fig, path: str) -> bytes:
    """Save a figure as PNG no wider than MAX_FIGURE_WIDTH; returns the bytes."""
    w_in = fig.get_size_inches()[0]
    dpi = min(100, MAX_FIGURE_WIDTH / w_in)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    pyplot().close(fig)
    data = buf.getvalue()
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return data


def figure_strip(ref_mean, phong, dep, path: str) -> bytes:
    plt = pyplot()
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
    return save_figure(fig, path)


def figure_split(split: dict, path: str) -> bytes:
    """The exact split's three maps (RGB mean), on one symmetric colour scale: material = reference - Mitsuba(fitted
    Phong), transport = Mitsuba(fitted Phong) - caster, total = reference - caster."""
    plt = pyplot()
    maps = {k: split["maps"][k].mean(axis=-1) for k in ("material", "transport", "total")}
    finite = np.concatenate([v[np.isfinite(v)] for v in maps.values()])
    lim = float(np.percentile(np.abs(finite), 99)) if finite.size else 1.0
    fig, axes = plt.subplots(1, 3, figsize=(10.24, 3.0))
    for ax, (k, v) in zip(axes, maps.items()):
        im = ax.imshow(v, cmap="RdBu_r", vmin=-(lim or 1), vmax=lim or 1)
        ax.set_title(f"{k} (RMS {split[k]['rms']:.3g})", fontsize=9)
        ax.axis("off")
    fig.colorbar(im, ax=axes, fraction=0.02, pad=0.01)
    fig.subplots_adjust(left=0.01, right=0.92, bottom=0.02, top=0.9, wspace=0.05)
    return save_figure(fig, path)


def figure_angles(dep, path: str) -> bytes:
    from matplotlib.ticker import NullLocator

    plt = pyplot()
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
    return save_figure(fig, path)


def figure_corner(fit, path: str) -> bytes | None:
    """The posterior's corner plot (the `corner` package): the lower triangle of the green channel's K_A, K_D, K_S,
    log10 n and log10 sigma_model, the fitted optimum marked, the 68% and 95% levels (contours enclosing that share
    of the samples in 2-D, dashed interval bounds in 1-D). Written as PNG to `path`; returns its bytes, or None when
    the fit holds fewer than 10 posterior samples."""
    samples = np.array(fit.correlations.get("samples_thinned") or [])
    names = fit.correlations.get("names") or []
    if samples.ndim != 2 or len(samples) < 10:
        return None
    want = [n for n in ("k_a.g", "k_d.g", "k_s.g", "log10_n", "log10_sigma_model") if n in names]
    if not want:
        return None
    data = samples[:, [names.index(n) for n in want]]
    opt = fit.optimum

    def optimum_of(name: str) -> float | None:
        if name.startswith("log10_"):
            value = opt.get(name[len("log10_"):])
            return math.log10(value) if value else None
        return float(opt[name.split(".")[0]][1])  # the green channel

    truths = [optimum_of(n) for n in want]
    # every panel spans its samples and the optimum; a parameter the walkers did not move (pinned at a bound) gets a
    # small span of its own, since corner refuses an empty range
    span = []
    for col, t in zip(data.T, truths):
        lo, hi = float(col.min()), float(col.max())
        if t is not None and math.isfinite(t):
            lo, hi = min(lo, t), max(hi, t)
        pad = 0.02 * (hi - lo) if hi > lo else 1e-6 * max(abs(lo), 1e-12)
        span.append((lo - pad, hi + pad))
    plt = pyplot()
    # imported here, after pyplot() chose the Agg backend: corner imports matplotlib, which this module loads lazily.
    # corner imports arviz when it is installed, and arviz 0.23 warns at import about its own 1.x refactor
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=FutureWarning, module="arviz")
        import corner

    k = len(want)
    fig, _ = plt.subplots(k, k, figsize=(5.12, 5.12))
    corner.corner(data, fig=fig, bins=30, range=span, labels=want, label_kwargs={"fontsize": 6},
                  truths=truths, truth_color="#cc3311", color="#4477aa", levels=(0.68, 0.95),
                  quantiles=(0.025, 0.16, 0.84, 0.975), plot_datapoints=True, quiet=True, max_n_ticks=3,
                  data_kwargs={"alpha": 0.15, "ms": 1.0}, hist_kwargs={"linewidth": 0.8})
    for ax in fig.axes:
        ax.tick_params(labelsize=5)
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.12, top=0.98, wspace=0.06, hspace=0.06)
    return save_figure(fig, path)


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


def _g(x, fmt: str = ".4g") -> str:
    return "-" if x is None else format(x, fmt)


def _family_table(fit) -> dict | None:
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
        ks = _g(r["k_s"][1]) + (f" +/- {lap['k_s'][1]:.2g}" if lap.get("k_s") else "")
        n = "-" if r["n"] is None else _g(r["n"]) + (f" [{lap['n_ci68'][0]:.4g}, {lap['n_ci68'][1]:.4g}]"
                                                     if lap.get("n_ci68") else "")
        res, gz = r["residual"]["all"], r["residual"]["grazing"]
        rel = lambda x: "-" if x is None else f"{100 * x:.3g}%"  # noqa: E731
        label = r["label"] + (" (= classic, reparametrised)" if r.get("same_fit_as") else "")
        if r.get("f0"):
            label += f" (F0 = {r['f0'][1]:.3g}: {r.get('f0_source', '')})"
        rows.append([label, r["model"], ks,
                     n, f"{r['bic']:.6g} ({r['delta_bic']:+.1f})", _g(r["reduced_chi2_noise_only"]),
                     rel(res["relative_rms"]), f"{rel(gz['relative_rms'])} ({gz['pixels']} px)"])
    return rows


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
        ("What would fix the departure: the model family on these pixels (Laplace 68% widths)",
         ["member", "model", "K_S (g)", "n [68%]", "BIC (minus classic)", "noise-only red. chi2", "residual RMS",
          f"residual RMS, theta_o > {GRAZING_DEG:.0f} deg"], family_rows(_family_table(fit) or {})),
        ("Metrics (material pixels)", ["metric", "value"], [[k, f"{v:.5g}"] for k, v in dep.metrics.items()]),
        ("Angular coverage (degrees)", ["angle", "min", "max"],
         [[k, f"{v[0]:.1f}", f"{v[1]:.1f}"] for k, v in dep.coverage.items()]),
        ("Timings (s)", ["stage", "seconds"],
         [[k, f"{v:.4g}" if isinstance(v, float) else str(v)] for k, v in {**fit.timings,
                                                                          **context.get("timings", {})}.items()]),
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
    return out


def _g(v, fmt: str = ".4g") -> str:
    return "-" if v is None else format(v, fmt)


def transport_fit_table(tf: dict) -> tuple[str, list[str], list[list[str]]]:
    """The transport-aware fit beside the caster's (phongval.fitting.transport): per parameter the caster's optimum and
    68% width, the transport-aware optimum and standard error, and their distance in the caster's widths."""
    rows = [[p, _g(c["caster"]), _g(c["caster_width68"]), _g(c["transport"]), _g(c["transport_stderr"]),
             _g(c["distance_widths"], ".3g")] for p, c in tf["caster_comparison"]["parameters"].items()]
    rows.append(["renders, seconds (the whole scene)", str(tf.get("renders", "-")), "-", _g(tf.get("seconds")), "-",
                 "-"])
    return ("Transport-aware fit: Mitsuba's path tracer in the loop, beside the caster's fit",
            ["parameter", "caster", "caster 68% width", "transport-aware", "standard error",
             "distance (caster 68% widths)"], rows)


def anomalies(fit, context: dict | None = None) -> list[str]:
    """What in a fit a reader should check before trusting its numbers, in words (empty when nothing)."""
    d, o = fit.diagnostics, fit.optimum
    out = []
    if d.get("at_bound"):
        out.append("a parameter at the edge of its prior range")
    if d.get("converged") is False:
        out.append("posterior not converged")
    if d.get("not_identifiable"):
        out.append("not identifiable: " + str(d["not_identifiable"]))
    k_d = max(o["k_d"])
    if k_d > 1.02 / math.pi:  # a diffuse albedo pi K_D above 1 (2% for noise): more light out than in
        out.append(f"K_D = {k_d:.4g} above 1/pi: a diffuse albedo above 1")
    if o.get("n") is not None and max(o["k_s"]) > 0:
        # the lobe's albedo at normal incidence, K_S int (V.R)^n / cos(theta_i) cos(theta_o) dw ~ K_S 2 pi / (n + 1)
        spec = max(o["k_s"]) * 2 * math.pi / (o["n"] + 1)
        if spec > 1.02:
            out.append(f"specular lobe albedo K_S 2pi/(n+1) = {spec:.3g} above 1: K_S is not a reflectance here")
    left = (context or {}).get("correspondence", {}).get("mismatched_pixels", 0)
    if left:
        out.append(f"{left} pixels left out where Mitsuba and the caster disagree")
    return out


def _worst_bin(dep, n_pixels: int):
    """(relative RMS, angle, lo, hi, light) of the theta_o or theta_i bin (the view and incidence angles a reader
    thinks in) with the largest relative RMS residual among bins holding at least MIN_BIN_FRACTION of the pixels;
    None when no bin qualifies."""
    best = None
    for light, per in dep.angles.items():
        for key in ("theta_o", "theta_i"):
            b = per[key]
            for j, (count, rel) in enumerate(zip(b["count"], b["rel_rms"])):
                if rel is None or count < max(1, MIN_BIN_FRACTION * n_pixels):
                    continue
                if best is None or rel > best[0]:
                    best = (rel, key, b["edges_deg"][j], b["edges_deg"][j + 1], light)
    return best


def split_sentence(split: dict) -> str:
    """The exact split's headline: how much of the departure is the Phong lobe and how much the caster's transport."""
    m, t, total = split["material"], split["transport"], split["total"]
    if not (0 <= m["share"] <= 1 and 0 <= t["share"] <= 1):
        # the parts are each larger than the whole and cancel: the fit put transport into the parameters
        return (f"Mitsuba rendering the fitted Phong is far from the reference (RMS {m['rms']:.3g}, against the "
                f"caster's total residual {total['rms']:.3g}): the caster's fit has absorbed light transport into "
                f"its parameters (K_D and K_A stand in for interreflection), which Mitsuba's full transport then "
                f"adds again. The parts ({100 * m['share']:.0f}% lobe, {100 * t['share']:.0f}% transport) cancel "
                f"and do not apportion this departure.")
    noise = " (the material part is within its noise)" if m["rms"] <= 1.5 * m["noise_rms"] else ""
    return (f"Of this material's departure (RMS {total['rms']:.3g}), {100 * m['share']:.0f}% is the Phong "
            f"lobe (Mitsuba rendering the fitted Phong against the reference, RMS {m['rms']:.3g}){noise} and "
            f"{100 * t['share']:.0f}% is the caster's light transport (RMS {t['rms']:.3g}).")


def verdict(fit, dep, context: dict | None = None) -> list[str]:
    """The page's opening sentences: does Phong reproduce the material within the noise, and if not, where does it
    depart most and by how much; the exact split when it was rendered; the equal-error crossover against Mitsuba
    (context["spp_sentence"], phongval.spp_figure); then anything that needs checking."""
    chi = fit.chi2["reduced_chi2_noise_only"]
    out = []
    if chi <= NOISE_VERDICT:
        out.append(f"Phong ({fit.model}) reproduces this material within the reference noise: the noise-only reduced "
                   f"chi-square is {chi:.3g} (1 is noise alone).")
    else:
        worst = _worst_bin(dep, fit.n_pixels)
        text = (f"Phong ({fit.model}) departs from this material beyond the reference noise: the noise-only reduced "
                f"chi-square is {chi:.4g}, and the residual is {100 * dep.metrics['smape'] / 2:.2g}% of the signal "
                f"(SMAPE / 2) over its {fit.n_pixels} pixels.")
        if worst is not None:
            rel, key, lo, hi, light = worst
            text += (f" It departs most at {key} {lo:.0f}-{hi:.0f} degrees (light {light}): {100 * rel:.3g}% RMS of "
                     f"the signal there.")
        out.append(text)
    bad = dep.metrics.get("nonfinite_pixels", 0)
    if bad:
        out.append(f"{bad} of the material's pixels are NaN or infinite in the reference or the Phong image: they "
                   f"are left out of every metric.")
    le = (context or {}).get("lighting_error")
    if le:
        out.append(f"The caster's light model ({le['env_lights']} environment directions) departs from Mitsuba's "
                   f"lighting by {100 * le['excess']:.2g}% RMS beyond the noise ({100 * le['rms']:.2g}% measured, "
                   f"{100 * le['noise']:.2g}% noise), on a white Lambertian copy of the scene: residuals of that "
                   f"size are the light model's, not Phong's.")
    out += family_sentences(_family_table(fit))
    out += list((context or {}).get("lobe_sentences", []))
    if (context or {}).get("split"):
        out.append(split_sentence(context["split"]))
    if (context or {}).get("transport_fit"):
        out.append(context["transport_fit"]["sentence"])
    if (context or {}).get("spp_sentence"):
        out.append(context["spp_sentence"])
    found = anomalies(fit, context)
    if found:
        out.append("Check before trusting the numbers: " + "; ".join(found) + ".")
    return out


def thumbnail_png(reference: np.ndarray, phong: np.ndarray, mask: np.ndarray, width: int = THUMB_WIDTH) -> bytes:
    """A small sRGB PNG: the reference and the Phong fit side by side, cropped to the material's bounding box."""
    ys, xs = np.nonzero(mask)
    if len(ys):
        sl = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1))
        reference, phong, mask = reference[sl], phong[sl], mask[sl]
    scale = float(np.percentile(reference[mask], 99.5)) if mask.any() else 1.0
    pair = np.concatenate([reference, phong], axis=1)
    step = max(1, int(np.ceil(pair.shape[1] / width)))
    small = pair[::step, ::step]
    return png_bytes((np.clip(_tonemap(small, scale or 1.0), 0, 1) * 255).astype(np.uint8))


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
    figs += list(context.get("extra_figures", []))  # written by the caller into <material>_files/ (BSDF space)
    if context.get("split"):
        figs.append(("Departure split: material, transport, total", "split.png",
                     figure_split(context["split"], os.path.join(files, "split.png"))))
    corner = figure_corner(fit, os.path.join(files, "corner.png"))
    if corner:
        figs.append(("Posterior (corner plot)", "corner.png", corner))
    if context.get("spp_figure"):  # written by the caller into <material>_files/ (phongval.spp_figure)
        figs.append((SPP_CAPTION, "spp.png", context["spp_figure"]))
    sections = _sections(fit, dep, context)
    title = f"{scene_label}: {fit.material}"
    words = verdict(fit, dep, context)
    scale = float(np.percentile(reference_mean[dep.mask], 99.5)) if dep.mask.any() else 1.0
    ev = -math.log2(scale) if scale > 0 and math.isfinite(scale) else 0.0
    # HTML: the verdict, the large interactive comparison, the figures, then the numbers
    h = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
         "<style>body{font-family:sans-serif;max-width:1100px;margin:1em auto}table{border-collapse:collapse;"
         "margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}img{max-width:100%}"
         ".verdict{font-size:17px;line-height:1.4}" + VIEWER_STYLE + "</style>",
         f"</head><body><h1>{html.escape(title)}</h1><p><a href='index.html'>index</a></p>"]
    h += [f"<p class='verdict'>{html.escape(w)}</p>" for w in words]
    h.append("<h2>Reference, Phong and residual</h2>")
    h.append(comparison_html(f"viewer-{base}", reference_mean, dep.phong, dep.mask, exposure=ev))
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
    h.append(VIEWER_SCRIPT)
    h.append("</body></html>")
    html_path = os.path.join(folder, f"{base}.html")
    md_path = os.path.join(folder, f"{base}.md")
    with atomic_path(html_path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(h))
    m = [f"# {title}", "", "[index](index.md)", ""] + [w + "\n" for w in words]
    for cap, fname, _ in figs:
        m += [f"## {cap}", "", f"![{cap}]({base}_files/{fname})", ""]
    for name, header, rows in sections:
        m += [f"## {name}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        m += ["| " + " | ".join(str(x).replace("|", "\\|") for x in r) + " |" for r in rows] + [""]
    with atomic_path(md_path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(m))
    with atomic_path(os.path.join(files, "thumb.png")) as tmp:
        with open(tmp, "wb") as f:
            f.write(thumbnail_png(reference_mean, dep.phong, dep.mask))
    return html_path, md_path


INDEX_COLUMNS = [("scene", "scene"), ("material", "material"), ("model", "model"),
                 ("chi2_noise", "noise-only red. chi2"), ("reduced_chi2", "red. chi2"), ("k_d", "K_D (g)"),
                 ("k_s", "K_S (g)"), ("n", "n"), ("flip", "FLIP"), ("anomalies", "check")]

_SORT_SCRIPT = """<script>
document.querySelectorAll('table.pv-index th').forEach(function(th,col){th.style.cursor='pointer';
 th.addEventListener('click',function(){var t=th.closest('table'),rows=Array.prototype.slice.call(t.rows,1);
  var dir=th.getAttribute('data-dir')==='asc'?-1:1;t.querySelectorAll('th').forEach(function(x){
   x.removeAttribute('data-dir');});th.setAttribute('data-dir',dir===1?'asc':'desc');
  rows.sort(function(a,b){var x=a.cells[col].getAttribute('data-v'),y=b.cells[col].getAttribute('data-v');
   var fx=parseFloat(x),fy=parseFloat(y);if(!isNaN(fx)&&!isNaN(fy))return dir*(fx-fy);
   return dir*String(x).localeCompare(String(y));});rows.forEach(function(r){t.tBodies[0].appendChild(r);});
  t.setAttribute('data-sorted',th.textContent+' '+th.getAttribute('data-dir'));});});
</script>"""


def _rank_value(e: dict) -> float:
    try:
        return float(e.get("chi2_noise", "nan"))
    except ValueError:
        return float("nan")


def write_index(folder: str, entries: list[dict]) -> tuple[str, str]:
    """index.html and index.md linking every material report, ranked by the noise-only reduced chi-square (how
    far beyond the noise Phong is), worst first, with anomalies marked; materials not fitted come last. The HTML
    table sorts by any column (click its header) and shows a thumbnail (reference | Phong) per material. Entries
    have scene, material, model, page, md, thumb (paths relative to folder) and the headline figures."""
    ranked = sorted(entries, key=lambda e: (not np.isfinite(_rank_value(e)), -np.nan_to_num(_rank_value(e))))
    h = ["<!doctype html><html><head><meta charset='utf-8'><title>phongval reports</title><style>body{font-family:"
         "sans-serif;max-width:1200px;margin:1em auto}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px}"
         "table{border-collapse:collapse}td.pv-bad{color:#a00}th[data-dir=asc]:after{content:' \\25B2'}"
         "th[data-dir=desc]:after{content:' \\25BC'}</style></head><body><h1>phongval reports</h1>"
         "<p>Ranked by the noise-only reduced chi-square (1 is the reference noise alone; larger is further beyond "
         "it), worst first. Click a column header to sort by it. The thumbnail shows the reference and the Phong fit "
         "side by side.</p><table class='pv-index'><thead><tr><th>thumbnail</th>"
         + "".join(f"<th>{html.escape(label)}</th>" for _, label in INDEX_COLUMNS) + "</tr></thead><tbody>"]
    for e in ranked:
        thumb = ""
        if e.get("thumb") and os.path.isfile(os.path.join(folder, e["thumb"])):
            with open(os.path.join(folder, e["thumb"]), "rb") as fh:
                thumb = (f"<img alt='{html.escape(e['material'])}' src='data:image/png;base64,"
                         f"{base64.b64encode(fh.read()).decode()}'>")
        cells = [f"<td data-v=''>{thumb}</td>"]
        for key, _ in INDEX_COLUMNS:
            v = str(e.get(key, "-"))
            shown = html.escape(v)
            if key == "material" and e.get("page"):
                shown = f"<a href='{html.escape(e['page'])}'>{html.escape(e['material'])}</a>"
            bad = " class='pv-bad'" if key == "anomalies" and v not in ("", "-") else ""
            cells.append(f"<td data-v='{html.escape(v)}'{bad}>{shown}</td>")
        h.append("<tr>" + "".join(cells) + "</tr>")
    h.append("</tbody></table>" + _SORT_SCRIPT + "</body></html>")
    m = ["# phongval reports", "", "Ranked by the noise-only reduced chi-square, worst first.", "",
         "| " + " | ".join(label for _, label in INDEX_COLUMNS) + " |", "|" + "---|" * len(INDEX_COLUMNS)]
    for e in ranked:
        cells = [str(e.get(key, "-")).replace("|", "\\|") for key, _ in INDEX_COLUMNS]
        if e.get("md"):
            cells[1] = f"[{e['material']}]({e['md']})"
        m.append("| " + " | ".join(cells) + " |")
    paths = (os.path.join(folder, "index.html"), os.path.join(folder, "index.md"))
    for p, text in zip(paths, ("\n".join(h), "\n".join(m) + "\n")):
        write_text(p, text)
    return paths


def write_mtl(path: str, fits: dict) -> str:
    """The fitted materials as Wavefront MTL (Ka, Kd, Ks = pi x phongval's K; Ns = n; see the module docstring).
    A material whose K_D scales a bitmap texture (fit.extra["k_d_texture"], phongval.reference.textures) gets
    `map_Kd <file>` (the bitmap's absolute path) beside Kd = pi k_d, which MTL multiplies by the map."""
    lines = ["# phongval fit: Kd = pi K_D (albedo), Ka = pi K_A, Ks = pi K_S, Ns = n", ""]
    for name, fit in fits.items():
        o = fit.optimum
        lines.append(f"newmtl {name}")
        for key, mtl in (("k_a", "Ka"), ("k_d", "Kd"), ("k_s", "Ks")):
            lines.append(f"{mtl} " + " ".join(f"{math.pi * v:.6g}" for v in o[key]))
        tex = fit.extra.get("k_d_texture") or {}
        if tex.get("plugin") == "bitmap" and tex.get("file"):
            lines.append(f"map_Kd {tex['file']}")
        lines.append(f"Ns {o['n'] if o.get('n') is not None else 0:.6g}")
        lines.append("illum 2")
        lines.append("")
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(lines))
    return path
