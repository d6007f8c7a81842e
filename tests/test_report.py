"""Report pieces with closed-form expectations: the RGBE encoding of the interactive viewer, the verdict's words,
the anomaly marks and the index's ranking."""

import math
import types

import numpy as np

from phongval.fitting import MODELS, FittedPhong
from phongval.report import NOISE_VERDICT, anomalies, verdict, write_index
from phongval.report.viewer import comparison_html, rgbe_decode, rgbe_encode, rgbe_stack, rgbe_unstack

# Ward's RGBE keeps 8 mantissa bits of the largest channel, which lies in [128, 256) x 2^(e-136): the decoded value
# (m + 0.5) 2^(e-136) is within half a step, i.e. within 2^-8 of the largest channel (Graphics Gems II, "Real
# pixels")
RGBE_REL = 2.0 ** -8


def test_rgbe_round_trip_within_the_format_precision():
    rng = np.random.default_rng(3)
    img = rng.lognormal(0, 4, (37, 53, 3))  # 1e-7 .. 1e7: sixteen decades
    img[0, 0] = 0.0
    back = rgbe_decode(rgbe_unstack(rgbe_stack(rgbe_encode(img))))
    top = img.max(axis=-1, keepdims=True)
    err = np.abs(back - img) / np.where(top > 0, top, 1)
    assert err.max() <= RGBE_REL
    assert np.all(back[0, 0] == 0)
    # negative and non-finite radiance is shown as black, never as garbage
    bad = np.array([[[-1.0, np.nan, np.inf]]])
    assert np.all(rgbe_decode(rgbe_encode(bad)) == 0)


def test_comparison_html_is_self_contained():
    ref = np.full((6, 8, 3), 0.5)
    page = comparison_html("v", ref, ref * 0.9)
    assert page.count("src='data:image/png;base64,") == 3 and "http" not in page
    for mode in ("reference", "phong", "residual", "wipe"):
        assert f"data-mode='{mode}'" in page


def _fit(chi_noise=1.1, model="D", k_d=0.15, k_s=0.0, n=None, **diag):
    return types.SimpleNamespace(
        chi2={"reduced_chi2_noise_only": chi_noise}, model=model, n_pixels=1000,
        params=FittedPhong(model=model if model in MODELS else "D", k_a=0.0, k_d=k_d, k_s=k_s, n=n, sigma_model=0.0),
        diagnostics={"converged": True, **diag})


def _dep(rel_by_theta_o):
    count = [400, 400, 200]
    bins = {"edges_deg": [0, 10, 20, 30], "count": count, "rel_rms": rel_by_theta_o}
    empty = {"edges_deg": [0, 10], "count": [0], "rel_rms": [None]}
    return types.SimpleNamespace(angles={"lamp": {"theta_o": bins, "theta_i": empty, "theta_h": empty,
                                                  "alpha": empty}}, metrics={"smape": 0.1})


def test_a_degeneracy_of_the_ambient_and_diffuse_terms_is_a_warning():
    both = {"terms": ["k_a", "k_d"], "cosine": [0.968, 0.968, 0.968], "uncertainty_factor": 3.98,
            "model_keeps": ["A", "D"]}
    found = anomalies(_fit(model="A+D", degeneracy=both))
    assert len(found) == 1 and found[0].startswith("K_A and K_D are degenerate") and "cosine 0.9680" in found[0]
    assert "3.98x less certain" in found[0]
    one = {**both, "cosine": [1.0, 1.0, 1.0], "model_keeps": ["A"]}
    found = anomalies(_fit(model="A", k_d=0.0, degeneracy=one))
    assert found[0].startswith("K_D = 0 is not the material's answer") and "kept A alone" in found[0]
    assert anomalies(_fit(model="A+D")) == []  # no degeneracy recorded: no warning


def test_a_posterior_pair_correlated_beyond_0_95_is_named_once():
    names = ["k_a.g", "k_d.g", "k_s.g", "log10_n", "log10_sigma_model"]
    m = np.eye(5)
    m[0, 1] = m[1, 0] = -0.97  # K_A and K_D: named by the degeneracy where it is recorded
    m[2, 3] = m[3, 2] = 0.96  # K_S and n along a highlight that does not fix both
    m[2, 4] = m[4, 2] = 0.95  # not beyond 0.95
    fit = _fit(model="A+D+S", k_s=0.1, n=20.0)
    fit.correlations = {"names": names, "matrix": m.tolist()}
    found = anomalies(fit)
    assert found == ["posterior correlation above 0.95 between k_a.g and k_d.g (-0.970); k_s.g and log10_n (+0.960): "
                     "the data fix a combination of each pair, not each alone; read their intervals together (the "
                     "corner plot)"]
    fit.diagnostics["degeneracy"] = {"terms": ["k_a", "k_d"], "cosine": [0.97] * 3, "uncertainty_factor": 4.1,
                                     "model_keeps": ["A", "D"]}
    found = anomalies(fit)
    assert found[0].startswith("K_A and K_D are degenerate") and "k_a.g and k_d.g" not in found[1]
    assert "k_s.g and log10_n (+0.960)" in found[1]


def test_verdict_within_the_noise():
    words = verdict(_fit(chi_noise=NOISE_VERDICT * 0.9), _dep([0.01, 0.01, 0.01]))
    assert len(words) == 1 and words[0].startswith("Phong (D) reproduces this material within the reference noise")


def test_verdict_names_where_it_departs_most():
    words = verdict(_fit(chi_noise=50.0, model="D+S", k_s=0.1, n=20.0), _dep([0.02, 0.30, 0.05]))
    assert "departs" in words[0] and "theta_o 10-20 degrees (light lamp): 30% RMS" in words[0]
    assert len(words) == 1  # nothing to check


def test_anomalies():
    assert anomalies(_fit()) == []
    assert anomalies(_fit(k_d=0.5))[0].startswith("K_D = 0.5 above 1/pi")  # 0.5 pi = 1.57 > 1
    # K_S 2 pi / (n + 1): 1e16 at n = 36 is a lobe albedo of 1.7e15, not a reflectance
    found = anomalies(_fit(k_s=1e16, n=36.15))
    assert len(found) == 1 and f"{1e16 * 2 * math.pi / 37.15:.3g}" in found[0]
    assert anomalies(_fit(k_s=0.05, n=40.0)) == []  # 0.05 2pi/41 = 0.0077
    assert anomalies(_fit(converged=False, at_bound=True)) == ["a parameter at the edge of its prior range",
                                                               "posterior not converged"]
    ctx = {"correspondence": {"mismatched_pixels": 12}}
    assert anomalies(_fit(), ctx) == ["12 pixels left out where Mitsuba and the caster disagree"]


def test_index_ranks_by_sigma_model_over_signal_worst_first(tmp_path):
    # the noise-only chi-square (which grows with spp) is the reverse order here: it must not decide
    rows = [{"scene": "s", "material": m, "model": "D", "chi2_noise": c, "departure": "-" if v is None else str(v),
             "departure_value": v, "verdict": "material", "k_d": "0", "k_s": "0", "n": "-", "flip": "0",
             "anomalies": "-"} for m, c, v in
            (("ok", "3400", 0.001), ("bad", "1.5", 0.2), ("skipped", "-", None), ("mid", "7.5", 0.05))]
    html_path, md_path = write_index(str(tmp_path), rows)
    md = open(md_path).read()
    order = [line.split("|")[2].strip() for line in md.splitlines() if line.startswith("| s |")]
    assert order == ["bad", "mid", "ok", "skipped"]
    assert "data-v='0.2'" in open(html_path).read() and "who departs" in md


def test_index_marks_a_second_scene_that_measured_the_same_fit(tmp_path):
    def row(scene, material, k_d="0.1147", flip="0.141"):
        return {"scene": scene, "material": material, "model": "D+S", "chi2_noise": "1735", "departure": "0.0574",
                "departure_value": 0.0574, "verdict": "material", "k_d": k_d, "k_s": "0.1564", "n": "19.93",
                "flip": flip, "anomalies": "-"}

    rows = [row("roughplastic_sphere_spot", "blue_plastic"), row("plastic_beckmann_a0.15", "plastic"),
            row("other", "plastic", flip="0.142")]  # one figure differs: a measurement of its own
    _, md_path = write_index(str(tmp_path), rows)
    checks = {line.split("|")[1].strip(): line.split("|")[-2].strip()
              for line in open(md_path).read().splitlines() if line.startswith("| ") and "---" not in line}
    assert checks["plastic_beckmann_a0.15"] == "same measurement as roughplastic_sphere_spot/blue_plastic"
    assert checks["roughplastic_sphere_spot"] == "-" and checks["other"] == "-"


def test_a_thumbnail_fits_its_box_whatever_the_material_shape():
    import io

    from PIL import Image

    from phongval.report.page import THUMB_HEIGHT, THUMB_WIDTH, thumbnail_png

    img = np.full((300, 400, 3), 0.5)
    shapes = ((slice(0, 300), slice(10, 14)), (slice(100, 104), slice(0, 400)), (slice(0, 300), slice(0, 400)))
    for rows, cols in shapes:
        mask = np.zeros((300, 400), bool)
        mask[rows, cols] = True  # a side wall seen edge-on, a thin floor strip, the whole frame
        w, h = Image.open(io.BytesIO(thumbnail_png(img, img, mask))).size
        assert w <= THUMB_WIDTH and h <= THUMB_HEIGHT, (w, h)
