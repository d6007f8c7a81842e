"""Error against run time for one material's page: the fit's 68% widths and the reference's noise against spp and
seconds, with the equal-error crossover, the spp at which Mitsuba alone beats the Phong fit.

The law is `phongval.analysis.study`'s: Mitsuba's per-pixel error variance falls as C / spp, so at s samples it is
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
seconds are Mitsuba's alone, as in `phongval.analysis.study`: spp_x times Mitsuba's seconds per spp (its render seconds over
the last spp). They are left out when a doubling's reference came from the cache (render_seconds 0) or no render
time is known.

Everything is relative to the material's RMS signal: widths as 68% width / |optimum|, noise and misfit as
noise_rms / signal_rms and sigma_model / signal_rms.
"""

from __future__ import annotations

EXACT_SHARE = 0.05  # sigma_model under this share of noise_rms: Phong exact within the noise (5x the fit's floor)


WIDTH_PARAMS = ("k_d.g", "k_s.g", "n")


RULE_CHARS = 100  # the stop's annotation is cut to this many characters (two legend lines)


def crossover_spp(spp: float, noise_rms: float, sigma_model: float) -> float | None:
    """The spp at which Mitsuba's per-pixel error variance noise_rms^2 spp / s meets sigma_model^2; None when
    sigma_model <= EXACT_SHARE noise_rms (Phong exact within the noise)."""
    if not (sigma_model > EXACT_SHARE * noise_rms) or not noise_rms > 0:
        return None
    return spp * noise_rms ** 2 / sigma_model ** 2


def relative_widths(widths: dict, optimum: dict) -> dict:
    """68% width / |optimum| per WIDTH_PARAMS, where both are there and the optimum is not 0."""
    return {k: float(widths[k]) / abs(float(optimum[k])) for k in WIDTH_PARAMS
            if widths.get(k) is not None and optimum.get(k)}


def optimum_values(fit) -> dict[str, float]:
    """The optimum's K_D, K_S (green) and n, keyed by WIDTH_PARAMS (n absent without a specular term)."""
    values = {k: fit.params.value(k) for k in WIDTH_PARAMS}
    return {k: float(v) for k, v in values.items() if v is not None}


def posterior_widths(fit) -> dict[str, float]:
    """The posterior's 68% widths of WIDTH_PARAMS ({} without a posterior)."""
    post = fit.posterior or {}
    return {k: float(post[k]["ci68"][1] - post[k]["ci68"][0]) for k in WIDTH_PARAMS if k in post}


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
        widths = relative_widths(rec.get("widths_68", {}), rec.get("optimum", {}))
        points.append(_point(st["spp"], total, render, widths, rec["noise_rms"], rec["signal_rms"], rec["sigma_model"]))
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
    post = relative_widths(posterior_widths(fit), optimum_values(fit))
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
        points = [_point(spp, render, render, post, c["noise_rms"], c["signal_rms"], fit.params.sigma_model)]
        stop, max_spp = {"spp": spp, "rule": f"fixed --spp {spp}"}, spp
    end = points[-1]
    rate = end["render_seconds"] / end["spp"] if end["render_seconds"] else None
    x = crossover_spp(end["spp"], end["noise_rms"], end["sigma_model"])
    return {"material": fit.material, "points": points, "posterior_widths": post,
            "crossover": {"spp": x, "seconds": x * rate if x is not None and rate else None,
                          "phong_exact": x is None},
            "seconds_per_spp": rate, "stop": stop, "max_spp": max_spp}


def format_spp(spp: float) -> str:
    return f"{spp:.2g}" if spp < 10 else f"{round(spp):,d}"


def format_seconds(seconds: float) -> str:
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
    here = f"{end['noise_rms']:.2g} RMS per pixel at {format_spp(end['spp'])} spp"
    if c["phong_exact"]:
        return (f"Phong is exact within the noise here: more samples keep tightening the fit (Phong's misfit "
                f"sigma_model = {end['sigma_model']:.2g} is under {100 * EXACT_SHARE:.0f}% of the reference's "
                f"noise, {here}).")
    secs = (f" ({format_seconds(c['seconds'])} of rendering at Mitsuba's {1e3 * h['seconds_per_spp']:.3g} ms per spp)"
            if c["seconds"] is not None else "")
    past = (f"; this reference's {format_spp(h['stop']['spp'])} spp are past it" if c["spp"] <= h["stop"]["spp"]
            else "")
    return (f"Mitsuba alone beats this Phong fit beyond ~{format_spp(c['spp'])} spp{secs}: there the reference's "
            f"noise ({here}, falling as 1/sqrt(spp)) drops below Phong's misfit sigma_model = "
            f"{end['sigma_model']:.2g}{past}.")
