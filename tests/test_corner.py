"""The corner plot (phongval.plots.corner, issue 24 item 5): every channel drawn, in its own colour, the optimum
and a known answer marked, the common parameters in one neutral colour."""

import io
import types

import numpy as np
from PIL import Image

from phongval.plots.corner import CHANNEL_COLOURS, KNOWN_COLOUR, OPTIMUM_COLOUR, SHARED_COLOUR, _scale, figure_corner

COLOUR_TOL = 12  # per channel, out of 255: antialiased lines keep their core at the exact colour
MIN_PIXELS = 150  # a channel's contours and histograms over 9 panels are well over a thousand pixels


def rgb(hex_colour):
    return np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])


def pixels_of(png: bytes, colour: str) -> int:
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return int((np.abs(img - rgb(colour)).max(axis=-1) <= COLOUR_TOL).sum())


def fake_fit(names, optimum, seed=0):
    """A fit with 2000 posterior samples: independent normals around each parameter's optimum, 1%, 2.5% and 6% wide
    in r, g and b (2% for the common parameters), so that the channels' contours do not lie on one another."""
    rng = np.random.default_rng(seed)
    x0 = np.array([optimum[n] for n in names])
    width = np.array([{"r": 0.01, "g": 0.025, "b": 0.06}.get(n.partition(".")[2], 0.02) for n in names])
    samples = x0 + width * np.abs(x0) * rng.standard_normal((2000, len(names)))

    class Params:
        def value(self, name):
            if name in ("n", "sigma_model"):
                return 10.0 ** optimum[f"log10_{name}"]
            return optimum[name]

    return types.SimpleNamespace(correlations={"names": names, "samples_thinned": samples}, params=Params())


NAMES = ["k_d.r", "k_d.g", "k_d.b", "k_s.r", "k_s.g", "k_s.b", "log10_n", "log10_sigma_model"]
# K_D of the three channels tenfold apart: on absolute axes two of them would be points at the panel's edge
OPTIMUM = {"k_d.r": 0.3, "k_d.g": 0.1, "k_d.b": 0.03, "k_s.r": 0.2, "k_s.g": 0.2, "k_s.b": 0.2, "log10_n": 1.3,
           "log10_sigma_model": -2.0}


def test_every_channel_is_drawn_in_its_colour(tmp_path):
    png = figure_corner(fake_fit(NAMES, OPTIMUM), str(tmp_path / "c.png"))
    for c, colour in CHANNEL_COLOURS.items():
        assert pixels_of(png, colour) >= MIN_PIXELS, c
    assert pixels_of(png, OPTIMUM_COLOUR) >= MIN_PIXELS
    # log10 n and log10 sigma_model's own three panels: about 950 pixels; grey text and antialiasing alone give
    # about 270 (the same figure with those panels left in the last channel's colour)
    assert pixels_of(png, SHARED_COLOUR) >= 4 * MIN_PIXELS


def test_a_channel_the_fit_lacks_is_not_drawn_and_a_known_answer_is(tmp_path):
    names = [n for n in NAMES if not n.endswith(".b")]
    bare = figure_corner(fake_fit(names, OPTIMUM), str(tmp_path / "a.png"))
    marked = figure_corner(fake_fit(names, OPTIMUM), str(tmp_path / "b.png"), known={"k_d.r": 0.28, "k_d.g": 0.09})
    assert pixels_of(bare, CHANNEL_COLOURS["b"]) == 0
    assert pixels_of(bare, CHANNEL_COLOURS["r"]) >= MIN_PIXELS
    # the known answer's dashed lines add black pixels beyond the axes, ticks and text of the bare figure
    assert pixels_of(marked, KNOWN_COLOUR) > pixels_of(bare, KNOWN_COLOUR) + MIN_PIXELS


def test_a_k_axis_is_the_ratio_to_the_channels_median():
    assert _scale(np.array([0.1, 0.2, 0.4])) == 0.2
    assert _scale(np.array([0.0, 0.0, 0.0, 0.5])) == 0.5  # pinned at 0: its largest value
    assert _scale(np.zeros(4)) == 1.0


def test_too_few_samples_draw_nothing(tmp_path):
    fit = fake_fit(NAMES, OPTIMUM)
    fit.correlations["samples_thinned"] = fit.correlations["samples_thinned"][:9]
    assert figure_corner(fit, str(tmp_path / "c.png")) is None
