"""tests/compare_fits.py's answers check (issue 22 item 6) on hand-made fit.json documents: which optima leave the
earlier 68% interval, by how many half-widths, and a changed model."""

from compare_fits import moved


def doc(model, k_d, n, post):
    return {"materials": {"m": {"model": model, "optimum": {"k_d": k_d, "k_s": [0.0] * 3, "n": n},
                                "posterior": post}}}


POST = {"k_d.r": {"ci68": [0.10, 0.12]}, "k_d.g": {"ci68": [0.20, 0.22]}, "k_d.b": {"ci68": [0.30, 0.32]},
        "log10_n": {"ci68": [1.0, 1.2]}, "n": {"ci68": [10.0, 10 ** 1.2]}, "sigma_model": {"ci68": [0.0, 1e-9]}}


def test_inside_the_interval_is_not_a_move():
    before = doc("D+S", [0.11, 0.21, 0.31], 10 ** 1.1, POST)
    after = doc("D+S", [0.10, 0.22, 0.315], 10 ** 1.05, POST)  # the interval's ends count as inside
    assert moved(before, after) == []


def test_an_optimum_outside_is_listed_with_its_distance_in_half_widths():
    before = doc("D+S", [0.11, 0.21, 0.31], 10 ** 1.1, POST)
    after = doc("D+S", [0.13, 0.21, 0.31], 10 ** 1.5, POST)
    found = moved(before, after)
    # k_d.r: centre 0.11, half-width 0.01, so 0.13 is +2.00 half-widths and +18.18% from the earlier 0.11;
    # log10 n: centre 1.1, half-width 0.1, so 1.5 is +4.00; n itself is not listed twice, and sigma_model (the
    # noise model, not an answer) is not compared
    assert [(m, k) for m, k, _ in found] == [("m", "k_d.r"), ("m", "log10_n")]
    assert "(+2.00 half-widths, +18.18% from 0.11)" in found[0][2]
    assert "(+4.00 half-widths" in found[1][2]


def test_a_changed_model_is_listed_and_not_compared_term_by_term():
    before = doc("D+S", [0.11, 0.21, 0.31], 12.0, POST)
    after = doc("D", [0.5, 0.5, 0.5], None, POST)
    # the K_D far outside the interval is not listed besides: a changed model is one finding
    assert moved(before, after) == [("m", "model", "D+S -> D")]
    assert moved(before, {"materials": {}}) == [("m", "model", "fitted before, not after")]
