"""Error against run time for one material's page: the fit's 68% widths and the reference's noise against spp and
seconds, with the equal-error crossover, the spp at which Mitsuba alone beats the Phong fit.

The law is `phongval.study`'s: Mitsuba's per-pixel error variance falls as C / spp, so at s samples it is
noise_rms^2 spp_ref / s (noise_rms: the RMS over pixels and channels of the reference's sigma per pixel at spp_ref),
while the fitted Phong's stays at sigma_model^2 (its misfit per pixel, in radiance). They are equal at

    spp_x = spp_ref noise_rms^2 / sigma_model^2,

taken at the last doubling of `--spp auto` (or at the fixed `--spp N`). When sigma_model is under EXACT_SHARE of
noise_rms the fit cannot tell the misfit from 0 (its prior floor is 1% of the median noise): Phong is exact within
the noise and there is no crossover.

Seconds, on two clocks, each quantity against what it cost: the fit's widths against the run's wall time (with
`--spp auto` the cumulative `seconds` of the doublings: Mitsuba's render and the fits; with a fixed `--spp N` the
reference's render time alone, `meta["render_seconds"]`, the fit's own time not being in the reference), and the
reference's noise against Mitsuba's render time (the cumulative `render_seconds` of the doublings, or
`meta["render_seconds"]`; on a fixed run's cache hit, the time of the render the cache holds). The crossover's
seconds are Mitsuba's alone, as in `phongval.study`: spp_x times Mitsuba's seconds per spp (its render seconds over
the last spp). They are left out when a doubling's reference came from the cache (render_seconds 0) or no render
time is known.

Everything is relative to the material's RMS signal: widths as 68% width / |optimum|, noise and misfit as
noise_rms / signal_rms and sigma_model / signal_rms.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .report import pyplot, save_figure

__all__ = ["spp_history", "crossover_spp", "crossover_sentence", "figure_spp", "spp_context", "short_rule",
           "EXACT_SHARE", "WIDTH_PARAMS", "RULE_CHARS"]

EXACT_SHARE = 0.05  # sigma_model under this share of noise_rms: Phong exact within the noise (5x the fit's floor)
WIDTH_PARAMS = ("k_d.g", "k_s.g", "n")
WIDTH_LABELS = {"k_d.g": "K_D (g)", "k_s.g": "K_S (g)", "n": "n"}
WIDTH_STYLES = {"k_d.g": ("#4477aa", "o"), "k_s.g": ("#228833", "s"), "n": ("#ccbb44", "^")}
NOISE_COLOUR, MISFIT_COLOUR, CROSS_COLOUR, STOP_COLOUR = "black", "#cc3311", "#aa3377", "#777777"
RULE_CHARS = 100  # the stop's annotation is cut to this many characters (two legend lines)


def crossover_spp(spp: float, noise_rms: float, sigma_model: float) -> float | None:
    """The spp at which Mitsuba's per-pixel error variance noise_rms^2 spp / s meets sigma_model^2; None when
    sigma_model <= EXACT_SHARE noise_rms (Phong exact within the noise)."""
    if not (sigma_model > EXACT_SHARE * noise_rms) or not noise_rms > 0:
        return None
    return spp * noise_rms ** 2 / sigma_model ** 2


def _relative(widths: dict, optimum: dict) -> dict:
    """68% width / |optimum| per WIDTH_PARAMS, where both are there and the optimum is not 0."""
    return {k: float(widths[k]) / abs(float(optimum[k])) for k in WIDTH_PARAMS
            if widths.get(k) is not None and optimum.get(k)}


def _fit_optimum(fit) -> dict:
    o = fit.optimum
    return {"k_d.g": o["k_d"][1], "k_s.g": o["k_s"][1], "n": o.get("n")}


def _posterior_widths(fit) -> dict:
    post = fit.posterior or {}
    return {k: post[k]["ci68"][1] - post[k]["ci68"][0] for k in WIDTH_PARAMS if k in post}


def _point(spp, seconds, render_seconds, widths: dict, noise_rms, signal_rms, sigma_model) -> dict:
    """One point; noise and misfit relative to the RMS signal, None for a black material (no signal)."""
    signal = signal_rms if signal_rms > 0 else None
    return {"spp": float(spp), "seconds": seconds, "render_seconds": render_seconds, "widths": widths,
            "noise": noise_rms / signal if signal else None, "misfit": sigma_model / signal if signal else None,
            "noise_rms": noise_rms, "sigma_model": sigma_model}


def _auto_points(spp_auto: dict, material: str) -> list[dict]:
    """The doublings' points of one material: cumulative wall seconds, and cumulative render seconds while every
    doubling so far rendered its reference (None from a cache hit on: its render time is not known)."""
    points, total, render = [], 0.0, 0.0
    for st in spp_auto["stages"]:
        total += float(st["seconds"])
        part = float(st.get("render_seconds") or 0.0)
        render = render + part if render is not None and part > 0 else None
        rec = st["materials"].get(material)
        if rec is None:
            continue
        points.append(_point(st["spp"], total, render, _relative(rec.get("widths_68", {}), rec.get("optimum", {})),
                             rec["noise_rms"], rec["signal_rms"], rec["sigma_model"]))
    return points


def short_rule(rule: str, settled: str | None) -> str:
    """The stop rule, cut to its head ("--max-spp 256 reached", "every material settled") and this material's own
    state, at most RULE_CHARS characters."""
    head = rule.split(";")[0].split(":")[0].strip()
    text = f"{head} (here {'settled: ' + settled if settled else 'not settled'})"
    return text if len(text) <= RULE_CHARS else text[:RULE_CHARS - 3] + "..."


def spp_history(spp_auto: dict | None, fit, meta: dict) -> dict:
    """One material's error against run time as plain data (JSON-ready):
    points: [{spp, seconds (the run's, cumulative; None when unknown), render_seconds (Mitsuba's, cumulative;
    None when unknown), widths {param: 68% width / |optimum|}, noise
    (noise_rms / signal_rms), misfit (sigma_model / signal_rms), noise_rms, sigma_model}], one per `--spp auto`
    doubling (Laplace widths, as the doublings decide with) or the single point of a fixed `--spp N` (the
    posterior's widths, none without a posterior); posterior_widths: the final fit's relative posterior widths at
    the last spp ({} without a posterior); crossover {spp, seconds, phong_exact} (spp and seconds None when Phong
    is exact within the noise, seconds Mitsuba's render time to spp, None when not known); seconds_per_spp
    (Mitsuba's render seconds per spp, None when not known); stop {spp, rule}; max_spp."""
    c = fit.chi2
    post = _relative(_posterior_widths(fit), _fit_optimum(fit))
    points = []
    if spp_auto is not None:
        points = _auto_points(spp_auto, fit.material)
    if points:
        last = spp_auto["stages"][-1]["materials"].get(fit.material) or {}
        stop = {"spp": int(spp_auto["spp"]), "rule": short_rule(spp_auto.get("rule") or "", last.get("settled"))}
        max_spp = int(spp_auto.get("max_spp", stop["spp"]))
    else:
        spp = int(meta["spp"])
        render = float(meta.get("render_seconds") or 0.0) or None
        points = [_point(spp, render, render, post, c["noise_rms"], c["signal_rms"], fit.optimum["sigma_model"])]
        stop, max_spp = {"spp": spp, "rule": f"fixed --spp {spp}"}, spp
    end = points[-1]
    rate = end["render_seconds"] / end["spp"] if end["render_seconds"] else None
    x = crossover_spp(end["spp"], end["noise_rms"], end["sigma_model"])
    return {"material": fit.material, "points": points, "posterior_widths": post,
            "crossover": {"spp": x, "seconds": x * rate if x is not None and rate else None,
                          "phong_exact": x is None},
            "seconds_per_spp": rate, "stop": stop, "max_spp": max_spp}


def _count(spp: float) -> str:
    return f"{spp:.2g}" if spp < 10 else f"{round(spp):,d}"


def _duration(seconds: float) -> str:
    if seconds < 1:
        return f"{1e3 * seconds:.3g} ms"
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    return f"{seconds / 3600:.3g} h"


def crossover_sentence(h: dict) -> str:
    """The page's sentence on the crossover (spp_history's record)."""
    end, c = h["points"][-1], h["crossover"]
    here = f"{end['noise_rms']:.2g} RMS per pixel at {_count(end['spp'])} spp"
    if c["phong_exact"]:
        return (f"Phong is exact within the noise here: more samples keep tightening the fit (Phong's misfit "
                f"sigma_model = {end['sigma_model']:.2g} is under {100 * EXACT_SHARE:.0f}% of the reference's "
                f"noise, {here}).")
    secs = (f" ({_duration(c['seconds'])} of rendering at Mitsuba's {1e3 * h['seconds_per_spp']:.3g} ms per spp)"
            if c["seconds"] is not None else "")
    past = (f"; this reference's {_count(h['stop']['spp'])} spp are past it" if c["spp"] <= h["stop"]["spp"]
            else "")
    return (f"Mitsuba alone beats this Phong fit beyond ~{_count(c['spp'])} spp{secs}: there the reference's "
            f"noise ({here}, falling as 1/sqrt(spp)) drops below Phong's misfit sigma_model = "
            f"{end['sigma_model']:.2g}{past}.")


def _law_segments(h: dict) -> list[np.ndarray]:
    """spp grids of the noise's extrapolation: from the last point to the right, up to max_spp and past the
    crossover (and at least twice the last spp), and from the crossover up to the first point when it lies left of
    it."""
    first, end, x = h["points"][0]["spp"], h["points"][-1]["spp"], h["crossover"]["spp"]
    out = [np.geomspace(end, max(h["max_spp"], 1.5 * (x or 0.0), 2.0 * end), 32)]
    if x is not None and x < first:
        out.append(np.geomspace(x, first, 16))
    return out


def _panel_x(h: dict, axis: str) -> tuple[list | None, list | None, object, str]:
    """The x of the widths and of the noise on this panel (None when not known), the map spp -> x of the noise's
    extrapolation and the crossover (None when not known) and the panel's title."""
    pts, rate = h["points"], h["seconds_per_spp"]
    if axis == "spp":
        xs = [p["spp"] for p in pts]
        return xs, xs, (lambda s: s), "against samples per pixel"
    wall = [p["seconds"] for p in pts]
    wall = wall if all(x is not None and x > 0 for x in wall) else None
    if rate is None:
        return wall, None, None, "against seconds (Mitsuba's render time not known: cached)"
    return (wall, [p["render_seconds"] for p in pts], (lambda s: np.asarray(s) * rate),
            f"against seconds (Mitsuba renders {1e3 * rate:.3g} ms per spp)")


def _draw_widths(ax, h: dict, xs: list) -> None:
    """The relative 68% widths (markers and lines), the final fit's posterior widths as hollow markers."""
    pts, end, posterior = h["points"], h["points"][-1], False
    for k in WIDTH_PARAMS:
        sel = [(x, p["widths"][k]) for x, p in zip(xs, pts) if k in p["widths"]]
        colour, marker = WIDTH_STYLES[k]
        if sel:
            ax.plot(*zip(*sel), color=colour, marker=marker, ms=4, lw=1,
                    label=f"{WIDTH_LABELS[k]}: 68% width / |optimum|")
        if k in h["posterior_widths"] and h["posterior_widths"] != end["widths"]:
            ax.plot([xs[-1]], [h["posterior_widths"][k]], ls="none", marker=marker, ms=7, mfc="none", color=colour)
            posterior = True
    if posterior:  # one legend entry for the three hollow markers
        ax.plot([], [], ls="none", marker="o", ms=7, mfc="none", color="grey",
                label="hollow: the final fit's posterior 68% width / |optimum|")


def _draw_panel(ax, h: dict, axis: str) -> None:
    """One panel: the relative widths, the reference's noise (measured and extrapolated as 1/sqrt(spp)), Phong's
    misfit, the crossover and the stop."""
    wx, nx, to_x, title = _panel_x(h, axis)
    ax.set_title(title, fontsize=9)
    if wx is None and nx is None:
        ax.text(0.5, 0.5, "no run time known", transform=ax.transAxes, ha="center", fontsize=9)
        return
    pts, end, c = h["points"], h["points"][-1], h["crossover"]
    if wx is not None:
        _draw_widths(ax, h, wx)
    if any(p["noise"] is None for p in pts):  # a black material: no signal to be relative to
        nx, to_x = None, None
    if nx is not None:
        ax.plot(nx, [p["noise"] for p in pts], color=NOISE_COLOUR, lw=1.6, marker=".",
                label="reference noise: noise_rms / signal_rms")
    if to_x is not None:
        for i, seg in enumerate(_law_segments(h)):
            ax.plot(to_x(seg), end["noise"] * np.sqrt(end["spp"] / seg), color=NOISE_COLOUR, lw=1, ls="--",
                    label=None if i else "reference noise extrapolated, ~ 1/sqrt(spp)")
    if not c["phong_exact"] and end["misfit"] is not None:
        ax.axhline(end["misfit"], color=MISFIT_COLOUR, lw=1.2, ls="--",
                   label="Phong's misfit: sigma_model / signal_rms")
        if to_x is not None:
            xc = float(to_x(c["spp"]))
            ax.axvline(xc, color=CROSS_COLOUR, lw=1, ls=":", label="equal-error crossover")
            label = f" {_count(c['spp'])} spp " + (f"({_duration(c['seconds'])}) " if axis == "seconds" else "")
            # along the line, on its side towards the data
            ax.text(xc, 0.5, label, transform=ax.get_xaxis_transform(), rotation=90, va="center", fontsize=7,
                    ha="left" if c["spp"] < end["spp"] else "right", color=CROSS_COLOUR)
    rule = h["stop"]["rule"]
    ax.axvline((wx or nx)[-1], color=STOP_COLOUR, lw=2.5, alpha=0.35,
               label=rule if rule.startswith("fixed") else f"stop at {_count(h['stop']['spp'])} spp: "
               + rule.replace(" (here", "\n(here"))


def _axes_style(axes) -> None:
    """Log axes with plain-number ticks at 1, 2 and 5 per decade (powers of 2 on the spp axis) and no minor ticks
    (log-axis minor ticks cost more than the plot itself)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    axes[0].set_xscale("log", base=2)
    if axes[1].lines:
        axes[1].set_xscale("log")
        axes[1].xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    for ax in axes:
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(plain)
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_locator(NullLocator())
        ax.yaxis.set_minor_locator(NullLocator())
        ax.tick_params(labelsize=7)
        ax.grid(True, which="major", lw=0.3, alpha=0.5)


def figure_spp(h: dict, path: str) -> bytes:
    """spp.png: the history (spp_history) against spp (log2 axis) and against cumulative seconds (log axis: the
    widths at the run's wall time, the noise and the crossover at Mitsuba's render time), in
    units of the material's RMS signal (log axis); returns the PNG's bytes."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10.24, 3.8), sharey=True)
    for ax, axis in zip(axes, ("spp", "seconds")):
        _draw_panel(ax, h, axis)
    _axes_style(axes)
    axes[0].set_xlabel("samples per pixel (spp) of the reference", fontsize=8)
    axes[1].set_xlabel("seconds, cumulative (widths: the run's wall time, render and fits;\nnoise and crossover: "
                       "Mitsuba's render time)", fontsize=8)
    axes[0].set_ylabel("relative to the RMS signal", fontsize=8)
    exact = " (Phong exact within the noise: no crossover)" if h["crossover"]["phong_exact"] else ""
    bare = "" if h["posterior_widths"] or any(p["widths"] for p in h["points"]) else " (no widths: no posterior)"
    fig.suptitle(f"{h['material']}: error against run time{exact}{bare}", fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    cols = 3
    fig.legend(handles, labels, loc="lower center", ncol=cols, fontsize=7, frameon=False)
    rows = math.ceil(len(labels) / cols)
    fig.subplots_adjust(left=0.07, right=0.99, top=0.88, wspace=0.06, bottom=0.19 + 0.05 * rows)
    return save_figure(fig, path)


def spp_context(spp_auto: dict | None, fit, meta: dict, files: str) -> dict:
    """What a material page needs for its error-against-run-time figure: the history, spp.png written into
    `files` (the page's <material>_files/) and the crossover sentence; keys spp_history, spp_figure (PNG bytes),
    spp_sentence."""
    h = spp_history(spp_auto, fit, meta)
    os.makedirs(files, exist_ok=True)
    return {"spp_history": h, "spp_figure": figure_spp(h, os.path.join(files, "spp.png")),
            "spp_sentence": crossover_sentence(h)}
