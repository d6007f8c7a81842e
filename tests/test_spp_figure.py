"""Error against run time (phongval.analysis.spp): the history of a material from a hand-made `--spp auto` record and
from a fixed run, the equal-error crossover spp_x = spp noise_rms^2 / sigma_model^2 (derived by hand below), the
figure's PNG and the sentence on the material page. No Mitsuba render: the records and the fit are made here."""

import html
import math
import struct
import types

import numpy as np
import pytest

from phongval import fitting as F
from phongval.analysis import Departure, angle_bins
from phongval.analysis.spp import EXACT_SHARE, RULE_CHARS, crossover_sentence, short_rule, spp_history
from phongval.fitting import FittedPhong
from phongval.plots.figure import MAX_FIGURE_WIDTH, pyplot
from phongval.plots.spp import _draw_panel, figure_spp
from phongval.report import SPP_CAPTION, write_material_report
from phongval.report.spp import spp_context

REL = 1e-12  # every expected number below is a few float operations on exact inputs

# the hand-made --spp auto record: doublings 64 .. 512 spp whose noise falls as 1/sqrt(spp) to 0.02 at 512 spp,
# Phong's misfit 0.01 throughout, RMS signal 0.5. Crossover by hand: 512 (0.02 / 0.01)^2 = 512 x 4 = 2048 spp.
# Wall seconds of the doublings 1, 1.5, 2.5, 4.5: cumulative 1, 2.5, 5, 9.5 s; Mitsuba's render seconds 0.8 of
# them: cumulative 0.8, 2, 4, 7.6 s, so 7.6 / 512 s per spp and Mitsuba alone at the crossover takes
# 2048 x 7.6 / 512 = 4 x 7.6 = 30.4 s.
STAGE_SPP = (64, 128, 256, 512)
STAGE_SECONDS = (1.0, 1.5, 2.5, 4.5)
NOISE_512, SIGMA_MODEL, SIGNAL = 0.02, 0.01, 0.5
OPTIMUM = {"k_d.g": 0.1, "k_s.g": 0.05, "n": 20.0}


def _stage(spp, seconds):
    noise = NOISE_512 * math.sqrt(512 / spp)
    # 68% widths falling with the noise, a different share of each optimum so a mixed-up key shows
    widths = {"k_d.g": 0.1 * noise, "k_s.g": 0.2 * noise, "n": 300.0 * noise}
    return {"spp": spp, "seconds": seconds, "render_seconds": 0.8 * seconds, "reference_seconds": 0.9 * seconds,
            "materials": {"clay": {"reduced_chi2_noise_only": 1.25, "noise_rms": noise, "signal_rms": SIGNAL,
                                   "sigma_model": SIGMA_MODEL, "widths_68": widths, "optimum": dict(OPTIMUM),
                                   "settled": None}}}


def _record():
    return {"spp": 512, "max_spp": 512, "rule": "--max-spp 512 reached; not settled: clay",
            "stages": [_stage(s, t) for s, t in zip(STAGE_SPP, STAGE_SECONDS)],
            "noise_share": 0.1, "width_change": 0.1, "drift": 0.5}


def _fit(noise_rms=NOISE_512, sigma_model=SIGMA_MODEL, posterior=True):
    post = {"k_d.g": {"ci68": [0.0985, 0.1015]}, "k_s.g": {"ci68": [0.049, 0.0515]}, "n": {"ci68": [19.0, 21.0]}}
    return types.SimpleNamespace(material="clay", chi2={"noise_rms": noise_rms, "signal_rms": SIGNAL},
                                 params=FittedPhong(model="D+S", k_a=0.0, k_d=0.1, k_s=0.05, n=20.0,
                                                    sigma_model=sigma_model),
                                 posterior=post if posterior else {})


def test_history_of_a_doubling_record_and_its_crossover():
    h = spp_history(_record(), _fit(), {"spp": 512})
    assert [p["spp"] for p in h["points"]] == list(STAGE_SPP)
    assert [p["seconds"] for p in h["points"]] == pytest.approx([1.0, 2.5, 5.0, 9.5], rel=REL)
    assert [p["render_seconds"] for p in h["points"]] == pytest.approx([0.8, 2.0, 4.0, 7.6], rel=REL)
    end = h["points"][-1]
    assert end["noise"] == pytest.approx(NOISE_512 / SIGNAL, rel=REL)  # 0.04
    assert end["misfit"] == pytest.approx(SIGMA_MODEL / SIGNAL, rel=REL)  # 0.02
    # relative widths: 0.1 x 0.02 / 0.1 = 0.02, 0.2 x 0.02 / 0.05 = 0.08, 300 x 0.02 / 20 = 0.3
    assert end["widths"] == pytest.approx({"k_d.g": 0.02, "k_s.g": 0.08, "n": 0.3}, rel=REL)
    # the final fit's posterior: 0.003 / 0.1, 0.0025 / 0.05, 2 / 20
    assert h["posterior_widths"] == pytest.approx({"k_d.g": 0.03, "k_s.g": 0.05, "n": 0.1}, rel=REL)
    assert h["crossover"]["spp"] == pytest.approx(2048.0, rel=REL)
    assert h["seconds_per_spp"] == pytest.approx(7.6 / 512, rel=REL)
    assert h["crossover"]["seconds"] == pytest.approx(30.4, rel=REL)
    assert h["crossover"]["phong_exact"] is False
    assert h["stop"] == {"spp": 512, "rule": "--max-spp 512 reached (here not settled)"}
    assert h["max_spp"] == 512
    words = crossover_sentence(h)
    # 1e3 x 7.6 / 512 = 14.84 ms per spp
    assert "beyond ~2,048 spp (30.4 s of rendering at Mitsuba's 14.8 ms per spp)" in words, words


def test_a_cached_doubling_leaves_the_seconds_out():
    """A doubling whose reference came from the cache (render_seconds 0) took the fits' time alone: the crossover
    keeps its spp (2048, as above) but has no seconds; the run's wall seconds stay."""
    rec = _record()
    rec["stages"][2]["render_seconds"] = 0.0  # the 256-spp part from the cache: Mitsuba's time unknown from there
    h = spp_history(rec, _fit(), {"spp": 512})
    render = [p["render_seconds"] for p in h["points"]]
    assert render[:2] == pytest.approx([0.8, 2.0], rel=REL) and render[2:] == [None, None]
    assert [p["seconds"] for p in h["points"]] == pytest.approx([1.0, 2.5, 5.0, 9.5], rel=REL)
    assert h["crossover"]["spp"] == pytest.approx(2048.0, rel=REL)
    assert h["seconds_per_spp"] is None and h["crossover"]["seconds"] is None
    assert "spp:" in crossover_sentence(h) and "of rendering" not in crossover_sentence(h)


def test_fixed_run_is_one_point_from_the_fit():
    """--spp 256: noise_rms 0.03, sigma_model 0.02: crossover 256 (0.03 / 0.02)^2 = 256 x 2.25 = 576 spp; a
    3.2 s render is 3.2 / 256 s per spp, so 576 x 3.2 / 256 = 2.25 x 3.2 = 7.2 s."""
    fit = _fit(noise_rms=0.03, sigma_model=0.02)
    h = spp_history(None, fit, {"spp": 256, "render_seconds": 3.2})
    assert len(h["points"]) == 1
    p = h["points"][0]
    assert p["spp"] == 256 and p["seconds"] == p["render_seconds"] == pytest.approx(3.2, rel=REL)
    assert p["noise"] == pytest.approx(0.03 / SIGNAL, rel=REL) and p["misfit"] == pytest.approx(0.02 / SIGNAL,
                                                                                                 rel=REL)
    assert p["widths"] == pytest.approx({"k_d.g": 0.03, "k_s.g": 0.05, "n": 0.1}, rel=REL)  # the posterior's
    assert h["crossover"]["spp"] == pytest.approx(576.0, rel=REL)
    assert h["crossover"]["seconds"] == pytest.approx(7.2, rel=REL)
    assert h["stop"] == {"spp": 256, "rule": "fixed --spp 256"}
    # no render time known (0): no seconds, the spp stays; no posterior: no widths
    h0 = spp_history(None, _fit(noise_rms=0.03, sigma_model=0.02, posterior=False), {"spp": 256,
                                                                                     "render_seconds": 0.0})
    assert h0["points"][0]["seconds"] is None and h0["points"][0]["render_seconds"] is None
    assert h0["crossover"]["seconds"] is None
    assert h0["crossover"]["spp"] == pytest.approx(576.0, rel=REL) and h0["points"][0]["widths"] == {}


def test_phong_exact_within_the_noise_has_no_crossover():
    rec = _record()
    for st in rec["stages"]:
        st["materials"]["clay"]["sigma_model"] = 3.3e-7  # the fit's floor, as the committed exact scenes show
    h = spp_history(rec, _fit(sigma_model=3.3e-7), {"spp": 512})
    assert h["crossover"] == {"spp": None, "seconds": None, "phong_exact": True}
    assert crossover_sentence(h).startswith("Phong is exact within the noise here: more samples keep tightening")
    # the edge: just above EXACT_SHARE x noise the crossover is there, at 512 / (1.01 EXACT_SHARE)^2 spp
    for st in rec["stages"]:
        st["materials"]["clay"]["sigma_model"] = 1.01 * EXACT_SHARE * NOISE_512
    h = spp_history(rec, _fit(), {"spp": 512})
    assert h["crossover"]["spp"] == pytest.approx(512 / (1.01 * EXACT_SHARE) ** 2, rel=REL)


def test_a_crossover_below_the_first_doubling_is_drawn_there():
    """sigma_model 0.16 against the noise 0.02 at 512 spp: 512 (0.02 / 0.16)^2 = 512 / 64 = 8 spp, left of the first
    doubling (64): the sentence says the reference is past it, and the drawn law reaches down to 8 spp, where it
    meets the misfit 0.16 / 0.5 = 0.32."""
    rec = _record()
    for st in rec["stages"]:
        st["materials"]["clay"]["sigma_model"] = 0.16
    h = spp_history(rec, _fit(sigma_model=0.16), {"spp": 512})
    assert h["crossover"]["spp"] == pytest.approx(8.0, rel=REL)
    assert "beyond ~8 spp" in crossover_sentence(h) and "this reference's 512 spp are past it" in crossover_sentence(h)
    plt = pyplot()
    fig, ax = plt.subplots()
    _draw_panel(ax, h, "spp")
    law = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--" and ln.get_color() == "black"]
    xs = np.concatenate([ln.get_xdata() for ln in law])
    ys = np.concatenate([ln.get_ydata() for ln in law])
    assert xs.min() == pytest.approx(8.0, rel=REL) and ys[np.argmin(xs)] == pytest.approx(0.32, rel=1e-9)
    plt.close(fig)


def test_short_rule_keeps_the_head_and_this_material():
    # the two rules auto_reference writes
    assert short_rule("--max-spp 256 reached; not settled: clay, walls", None) == \
        "--max-spp 256 reached (here not settled)"
    rule = short_rule("every material settled: clay: noise 3.1% of the residual variance; walls: noise 2%",
                      "noise 3.1% of the residual variance")
    assert rule == "every material settled (here settled: noise 3.1% of the residual variance)"
    long = short_rule("every material settled: ...", "68% widths moved 3.1% and the optimum 0.12 widths " * 3)
    assert len(long) == RULE_CHARS and long.endswith("...")


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


# figsize 10.24 x 3.8 in at min(100, MAX_FIGURE_WIDTH / 10.24) = 100 dpi
FIGURE_PX = (1024, 380)


@pytest.mark.parametrize("case", ["auto", "exact", "fixed, no render time"])
def test_figure_is_a_png_of_the_expected_size(tmp_path, case):
    if case == "auto":
        h = spp_history(_record(), _fit(), {"spp": 512})
    elif case == "exact":
        h = spp_history(None, _fit(sigma_model=1e-7), {"spp": 512, "render_seconds": 2.0})
    else:
        h = spp_history(None, _fit(posterior=False), {"spp": 512})
    path = tmp_path / "spp.png"
    data = figure_spp(h, str(path))
    assert path.read_bytes() == data
    assert _png_size(data) == FIGURE_PX and FIGURE_PX[0] <= MAX_FIGURE_WIDTH


def test_a_black_material_has_no_relative_noise_but_a_figure(tmp_path):
    """signal_rms 0 (a black material): nothing is relative to the signal, the crossover (a ratio of noise and
    misfit, 576 spp as in the fixed-run test) stays, and the figure is still drawn."""
    fit = _fit(noise_rms=0.03, sigma_model=0.02)
    fit.chi2["signal_rms"] = 0.0
    h = spp_history(None, fit, {"spp": 256, "render_seconds": 3.2})
    assert h["points"][0]["noise"] is None and h["points"][0]["misfit"] is None
    assert h["crossover"]["spp"] == pytest.approx(576.0, rel=REL)
    assert _png_size(figure_spp(h, str(tmp_path / "spp.png"))) == FIGURE_PX


@pytest.mark.parametrize("axis", ["spp", "seconds"])
def test_the_drawn_noise_meets_the_misfit_at_the_crossover_line(axis):
    """On both panels the dashed 1/sqrt(spp) extrapolation of the noise crosses Phong's misfit line (0.02) at the
    vertical crossover line: 2048 spp, or Mitsuba's 30.4 s on the seconds panel (derived above)."""
    h = spp_history(_record(), _fit(), {"spp": 512})
    plt = pyplot()
    fig, ax = plt.subplots()
    _draw_panel(ax, h, axis)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    x_cross = {"spp": 2048.0, "seconds": 30.4}[axis]
    assert lines["equal-error crossover"].get_xdata()[0] == pytest.approx(x_cross, rel=REL)
    assert lines["Phong's misfit: sigma_model / signal_rms"].get_ydata()[0] == pytest.approx(0.02, rel=REL)
    law = lines["reference noise extrapolated, ~ 1/sqrt(spp)"]
    x, y = np.log(law.get_xdata()), np.log(law.get_ydata())  # a straight line in log-log
    assert x.max() > math.log(x_cross)  # drawn past the crossover
    assert math.exp(np.interp(math.log(x_cross), x, y)) == pytest.approx(0.02, rel=1e-9)
    plt.close(fig)


def _diffuse_fit(material="clay", P=200, seed=4):
    """A real FitResult (optimum only) of a diffuse material from noisy synthetic pixels."""
    rng = np.random.default_rng(seed)
    D = np.repeat(rng.uniform(0.2, 1.0, (P, 1)), 3, 1)
    var = np.full((P, 3), 1e-4)
    y = 0.15 * D + rng.normal(0, 1e-2, (P, 3))
    data = F.MaterialData(material=material, pixels=np.arange(P), y=y, var=var, A=np.zeros(3), D=D,
                          spix=np.zeros(0, np.int64), h=np.zeros((0, 1)), w=np.zeros((0, 1, 3)), ambient_kind="none")
    return F.fit_material(data, F.FitConfig(posterior=False))


def test_material_page_shows_the_figure_and_the_sentence(tmp_path):
    fit = _diffuse_fit()
    H, W = 10, 20
    ref = np.full((H, W, 3), 0.1)
    mask = np.ones((H, W), bool)
    res = np.full((H, W, 3), 1e-3)
    theta = np.tile(np.linspace(0, 60, W), (H, 1))
    per = {k: angle_bins(theta, res, np.ones_like(res), ref, mask) for k in ("theta_i", "theta_o", "alpha",
                                                                             "theta_h")}
    dep = Departure(material="clay", phong=ref - res, residual=res, sigma_units=res / 1e-2, mask=mask,
                    angles={"lamp": per}, coverage={"theta_o": [0.0, 60.0]}, metrics={"smape": 0.02, "flip": 0.01})
    ctx = spp_context(_record(), fit, {"spp": 512}, str(tmp_path / "clay_files"))
    page, md = write_material_report(str(tmp_path), "scene", fit, dep, ref, ctx)
    text_md, text_html = open(md).read(), open(page).read()
    sentence = ctx["spp_sentence"]
    assert "Mitsuba alone beats this Phong fit beyond ~2,048 spp (30.4 s" in sentence  # derived above
    assert sentence in text_md and html.escape(sentence) in text_html
    assert f"## {SPP_CAPTION}" in text_md and "(clay_files/spp.png)" in text_md
    assert html.escape(SPP_CAPTION) in text_html
    assert _png_size((tmp_path / "clay_files" / "spp.png").read_bytes()) == FIGURE_PX
