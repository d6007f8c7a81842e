"""The posterior's corner plot, drawn by the `corner` package: every channel in one grid."""

from __future__ import annotations

import math

import numpy as np

from .figure import pyplot, save_figure, timed

OPTIMUM_COLOUR = "#cc3311"  # the fitted optimum's lines (tests/test_browser.py looks for this colour)
KNOWN_COLOUR = "#000000"  # the known answer's lines, dashed
CHANNEL_COLOURS = {"r": "#ee7733", "g": "#009988", "b": "#0077bb"}  # Paul Tol's vibrant orange, teal and blue
SHARED_COLOUR = "#555555"  # the panels of the channels' common parameters alone
TERMS = ("k_a", "k_d", "k_s")  # one value per channel: drawn as the ratio to the channel's posterior median
SHARED = ("log10_n", "log10_sigma_model")  # one value for all three channels
LABELS = {"k_a": "K_A / median", "k_d": "K_D / median", "k_s": "K_S / median", "log10_n": "log10 n",
          "log10_sigma_model": "log10 sigma_model"}


def _scale(col: np.ndarray) -> float:
    """A channel's unit for a K axis: its posterior median, or (pinned at 0) its largest |value|, or 1."""
    med = float(np.median(col))
    if med > 0:
        return med
    top = float(np.max(np.abs(col))) if col.size else 0.0
    return top if top > 0 else 1.0


@timed
def figure_corner(fit, path: str, known: dict | None = None) -> bytes | None:
    """The posterior's corner plot (the `corner` package) over K_A, K_D, K_S, log10 n and log10 sigma_model, the
    three channels overlaid in CHANNEL_COLOURS. A K axis is the ratio to each channel's own posterior median, so
    that channels whose K differ tenfold share a panel and each shows its spread and its correlations; log10 n and
    log10 sigma_model are the channels' common parameters (their own panels in SHARED_COLOUR). The 2-D panels draw
    the contours enclosing 68% and 95% of each channel's samples; each diagonal is titled, per channel, with the
    median and the 68% interval in the parameter's own units. The fitted optimum is marked in OPTIMUM_COLOUR, and
    known: {parameter ("k_d.r"...): value} the answers the BSDF gives (a Lambertian's K_D = rho/pi) dashed in
    KNOWN_COLOUR. Written as PNG to `path`; returns its bytes, or None when the fit holds fewer than 10 posterior
    samples."""
    samples = fit.correlations.get("samples_thinned")
    samples = np.asarray(samples if samples is not None else [], dtype=float)
    names = list(fit.correlations.get("names") or [])
    if samples.ndim != 2 or len(samples) < 10:
        return None
    terms = [t for t in TERMS if any(f"{t}.{c}" in names for c in "rgb")]
    shared = [s for s in SHARED if s in names]
    dims = terms + shared
    if not dims:
        return None
    channels = [c for c in "rgb" if all(f"{t}.{c}" in names for t in terms)] if terms else ["g"]
    known = known or {}

    def optimum_of(name: str) -> float | None:
        if name.startswith("log10_"):
            value = fit.params.value(name[len("log10_"):])
            return math.log10(value) if value else None
        return fit.params.value(name)

    per = {}  # channel -> (data (S, D), units (D,), optimum marks, known marks), all in the plotted units
    for c in channels:
        cols, units, opt, marks = [], [], [], []
        for d in dims:
            name = f"{d}.{c}" if d in terms else d
            col = samples[:, names.index(name)]
            unit = _scale(col) if d in terms else 1.0
            cols.append(col / unit)
            units.append(unit)
            o, k = optimum_of(name), known.get(name)
            opt.append(None if o is None or not math.isfinite(o) else o / unit)
            marks.append(None if k is None else k / unit)
        per[c] = (np.stack(cols, 1), units, opt, marks)
    # every panel spans every channel's samples, optimum and known answer; a parameter the walkers did not move
    # (pinned at a bound) gets a small span of its own, since corner refuses an empty range
    span = []
    for j in range(len(dims)):
        vals = [v for c in channels for v in (per[c][0][:, j].min(), per[c][0][:, j].max(), per[c][2][j],
                                              per[c][3][j]) if v is not None and math.isfinite(v)]
        lo, hi = min(vals), max(vals)
        pad = 0.02 * (hi - lo) if hi > lo else 1e-6 * max(abs(lo), 1e-12)
        span.append((lo - pad, hi + pad))
    plt = pyplot()
    # imported here, after pyplot() chose the Agg backend: corner imports matplotlib, which this module loads lazily
    import corner

    k = len(dims)
    fig, _ = plt.subplots(k, k, figsize=(5.12, 5.12))
    for c in channels:
        corner.corner(per[c][0], fig=fig, bins=30, range=span, labels=[LABELS[d] for d in dims],
                      label_kwargs={"fontsize": 7}, color=CHANNEL_COLOURS[c], levels=(0.68, 0.95),
                      plot_datapoints=False, plot_density=False, no_fill_contours=True, smooth=1.0, quiet=True,
                      max_n_ticks=3,
                      hist_kwargs={"linewidth": 0.8}, contour_kwargs={"linewidths": 0.7})
    for c in channels:
        corner.overplot_lines(fig, per[c][2], color=OPTIMUM_COLOUR, lw=0.9)
        if any(m is not None for m in per[c][3]):
            corner.overplot_lines(fig, per[c][3], color=KNOWN_COLOUR, lw=0.9, ls="--")
    axes = np.asarray(fig.axes).reshape(k, k)
    # the common parameters' own panels show the same samples for every channel: drawn in one neutral colour
    for j in range(len(terms), k):
        for i in range(len(terms), j + 1):
            for artist in list(axes[j, i].patches) + list(axes[j, i].collections):
                artist.set_edgecolor(SHARED_COLOUR)
    for j, d in enumerate(dims):
        rows = [(c, f"{d}.{c}") for c in channels] if d in terms else [(None, d)]
        for i, (c, name) in enumerate(rows):
            col = samples[:, names.index(name)]
            lo, med, hi = np.percentile(col, (16, 50, 84))
            text = f"{c + ' ' if c else ''}{med:.3g} [{lo:.3g}, {hi:.3g}]"
            axes[j, j].text(0.5, 1.03 + 0.16 * (len(rows) - 1 - i), text, transform=axes[j, j].transAxes,
                            ha="center", va="bottom", fontsize=5.5, color=CHANNEL_COLOURS[c] if c else "#000000")
    for ax in fig.axes:
        ax.tick_params(labelsize=6)
    key = [("channels: " + ", ".join(channels) + " (titles: median [16%, 84%])", "#000000"),
           ("optimum", OPTIMUM_COLOUR)] + ([("known answer (dashed)", KNOWN_COLOUR)]
                                           if any(m is not None for c in channels for m in per[c][3]) else [])
    for i, (text, colour) in enumerate(key):
        fig.text(0.98, 0.97 - 0.03 * i, text, ha="right", va="top", fontsize=6, color=colour)
    fig.subplots_adjust(left=0.12, right=0.95, bottom=0.12, top=0.86, wspace=0.06, hspace=0.38)
    return save_figure(fig, path)
