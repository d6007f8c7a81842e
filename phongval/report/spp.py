"""The error-against-run-time part of a material page: the history, its figure and its sentence."""

from __future__ import annotations

import os

from ..analysis.spp import crossover_sentence, spp_history
from ..plots.spp import figure_spp


def spp_context(spp_auto: dict | None, fit, meta: dict, files: str, figure: bool = True) -> dict:
    """What a material page needs for its error-against-run-time figure: the history, spp.png written into
    `files` (the page's <material>_files/) and the crossover sentence; keys spp_history, spp_figure (PNG bytes;
    None without `figure`, the short page), spp_sentence."""
    h = spp_history(spp_auto, fit, meta)
    if figure:
        os.makedirs(files, exist_ok=True)
    return {"spp_history": h, "spp_figure": figure_spp(h, os.path.join(files, "spp.png")) if figure else None,
            "spp_sentence": crossover_sentence(h)}
