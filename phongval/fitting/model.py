"""The model the fits choose among: the seed's terms, the nested models and the prior box.

For material m and channel c, over the pixels fully covered by m (every k x k sample on m and reflecting):

    y_pc ~ K_A,c A_c + K_D,c D_pc + K_S,c S_pc(n),    sigma_pc^2 = var_pc + sigma_model^2

with A_c the ambient basis (I_AL,c; or 1 for a path reference of a scene without ambient light, so that K_A is the
indirect radiance; absent for a direct reference without ambient light), D and S(n) the caster's basis terms, and the
known emission K_E E_p subtracted from y. sigma_model, a nuisance parameter shared by the channels, is the model
discrepancy: without it the posterior of an approximate model is absurdly narrow. Priors: flat on 0 <= K <= K_MAX,
log-uniform on n in [N_MIN, N_MAX] (and on sigma_model, phongval.fitting.selection.sigma_bounds).
"""

from __future__ import annotations

import numpy as np

N_MIN, N_MAX = 0.1, 1e6


K_MAX = 1e6  # upper end of the flat prior on every K (far above any physical value)


TERMS = ("A", "D", "S")


MODELS = ("A", "D", "A+D", "D+S", "A+D+S")  # "A" only where no light but the ambient reaches a material


PARAM_NAMES = {"A": "k_a", "D": "k_d", "S": "k_s"}


FULL_MODEL_PARAMETERS = 11  # A+D+S: K_A, K_D, K_S per channel, n and sigma_model


MIN_PIXELS = FULL_MODEL_PARAMETERS // 3 + 1  # a material needs more values (3 per pixel) than that: 4 pixels


def finite_or_none(x) -> float | None:
    """x as a float, None when it is NaN or infinite (fit.json holds no NaN)."""
    return float(x) if np.isfinite(x) else None
