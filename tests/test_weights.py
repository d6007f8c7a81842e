"""The likelihood's weights: from a variance that does not follow each pixel's own Monte Carlo realisation
(issue 16). Synthetic Monte Carlo pixels of known mean, whose rare bright samples make a pixel's batch variance
grow with its batch mean: weights from the measured variances fit K many standard errors low, weights from the
model's predicted variance (noise.model_variance, FitConfig(weights="model")) recover it."""

import numpy as np

from phongval import fitting as F
from phongval.reference.noise import model_variance

K_TRUE = np.array([0.30, 0.45, 0.20])  # the diffuse K_D of the synthetic pixels
P, BATCHES, PER_BATCH = 3000, 8, 8  # pixels, batches per pixel, samples per batch (64 spp, as --spp auto starts)
BRIGHT_P, BRIGHT_SHARE = 0.02, 0.5  # a sample is bright with probability q and carries this share f of the mean;
# the others are (1 - f) / (1 - q) of it times U(0.5, 1.5), E[U^2] = 13 / 12. The per-sample relative variance of
# that mixture (analytic): E[x^2] / mu^2 - 1 = f^2 / q + (1 - f)^2 / (1 - q) 13 / 12 - 1
REL_VAR = BRIGHT_SHARE ** 2 / BRIGHT_P + (1 - BRIGHT_SHARE) ** 2 / (1 - BRIGHT_P) * 13 / 12 - 1
SEEDS = range(5)  # independent sets of pixels
Z_EACH = 3.0  # every model-weighted K lies within this many of its standard errors of the truth ...
Z_MEAN = 1.0  # ... and their mean z over the seeds and channels within this (its own standard error is ~0.3)
CHI2_TOL = 0.1  # the noise-only reduced chi-square with the model's variances lies within this of 1
Z_BIASED = 10.0  # every measured-weight K lies further than this below it (today's bias: ~60 standard errors)


def monte_carlo_pixels(seed: int) -> tuple[F.MaterialData, np.ndarray]:
    """A diffuse material's MaterialData (y = the mean of BATCHES x PER_BATCH samples, var = the variance of that
    mean from the batch means, as reference.py measures it) and the pixels' true variance of the mean (P, 3)."""
    rng = np.random.default_rng(seed)
    D = np.repeat(rng.uniform(0.2, 1.0, (P, 1)), 3, 1)
    mu = K_TRUE * D
    bright = rng.random((BATCHES, PER_BATCH, P, 3)) < BRIGHT_P
    dim = mu * (1 - BRIGHT_SHARE) / (1 - BRIGHT_P) * rng.uniform(0.5, 1.5, bright.shape)
    x = np.where(bright, mu * BRIGHT_SHARE / BRIGHT_P, dim)
    batch_means = x.mean(1)
    y = batch_means.mean(0)
    var = batch_means.var(0, ddof=1) / BATCHES
    data = F.MaterialData(material="mc", pixels=np.arange(P), y=y, var=var, A=np.zeros(3), D=D,
                          spix=np.zeros(0, np.int64), h=np.zeros((0, 1)), w=np.zeros((0, 1, 3)), ambient_kind="none")
    return data, REL_VAR * mu ** 2 / (BATCHES * PER_BATCH)


def standard_error(data: F.MaterialData, var_used: np.ndarray, var_true: np.ndarray) -> np.ndarray:
    """The standard error of the weighted least-squares K = sum w D y / sum w D^2 with weights w = 1 / var_used
    (fixed), when the pixels' true variances are var_true: sqrt(sum w^2 D^2 var_true) / sum w D^2, per channel."""
    w = 1.0 / var_used
    return np.sqrt(np.sum(w ** 2 * data.D ** 2 * var_true, 0)) / np.sum(w * data.D ** 2, 0)


def test_measured_weights_bias_k_low_and_model_weights_do_not():
    z_measured, z_model, chi2 = [], [], []
    for seed in SEEDS:
        data, var_true = monte_carlo_pixels(seed)
        # the premise: a pixel's batch variance rises with its batch mean (their rank correlation, green)
        rank = lambda a: np.argsort(np.argsort(a))
        mu = K_TRUE[1] * data.D[:, 1]
        assert np.corrcoef(rank(data.y[:, 1] / mu), rank(data.var[:, 1] / mu ** 2))[0, 1] > 0.5
        measured = F.fit_material(data, F.FitConfig(posterior=False))
        model = F.fit_material(data, F.FitConfig(posterior=False, weights="model"))
        assert measured.model == model.model == "D"
        assert model.diagnostics["weights"]["variance"] == "model", model.diagnostics["weights"]
        se = standard_error(data, model_variance(K_TRUE * data.D, data.var), var_true)
        z_measured.append((np.array(measured.params.k_d) - K_TRUE) / se)
        z_model.append((np.array(model.params.k_d) - K_TRUE) / se)
        chi2.append(model.chi2["reduced_chi2_noise_only"])
    z_measured, z_model = np.array(z_measured), np.array(z_model)
    assert np.all(z_measured < -Z_BIASED), z_measured
    assert np.all(np.abs(z_model) < Z_EACH), z_model
    assert abs(z_model.mean()) < Z_MEAN, z_model
    # the noise-only chi-square with the predicted variances stays honest: its expectation is 1 (the regression's
    # mean ratio, test below); over 3P = 9000 terms its spread is a few percent
    np.testing.assert_allclose(chi2, 1.0, atol=CHI2_TOL)


def test_variances_independent_of_the_realisation_are_kept():
    """Gaussian pixels whose variances scatter independently of their values (a footprint's spread, say): the
    rank correlation is ~0 (its null spread is 1 / sqrt(3P) ~ 0.02), so the measured variances stay the weights and
    the fit is the measured-weight one."""
    rng = np.random.default_rng(2)
    D = np.repeat(rng.uniform(0.2, 1.0, (P, 1)), 3, 1)
    var = (0.05 * K_TRUE * D) ** 2 * rng.uniform(0.2, 5.0, (P, 3))
    y = K_TRUE * D + np.sqrt(var) * rng.standard_normal((P, 3))
    data = F.MaterialData(material="g", pixels=np.arange(P), y=y, var=var, A=np.zeros(3), D=D,
                          spix=np.zeros(0, np.int64), h=np.zeros((0, 1)), w=np.zeros((0, 1, 3)), ambient_kind="none")
    kept = F.fit_material(data, F.FitConfig(posterior=False, weights="model"))
    assert kept.diagnostics["weights"]["variance"] == "measured", kept.diagnostics["weights"]
    assert abs(kept.diagnostics["weights"]["own_realisation_correlation"]) < 0.1
    plain = F.fit_material(data, F.FitConfig(posterior=False))
    assert np.array_equal(kept.params.k_d, plain.params.k_d)


def test_model_variance_is_the_regression_of_the_measured_on_the_model():
    """Measured variances that are exactly c0 + a m + b m^2 are returned (plus the float32 floors), and for
    scattered ones the prediction is right on average: mean(measured / predicted) = 1 (the gamma regression's
    score equation for the intercept)."""
    rng = np.random.default_rng(1)
    m = rng.uniform(0.05, 2.0, (500, 3))
    exact = 1e-6 + 2e-5 * m + np.array([1e-4, 3e-4, 0.0]) * m ** 2
    np.testing.assert_allclose(model_variance(m, exact), exact, rtol=1e-6)
    scattered = exact * rng.chisquare(7, exact.shape) / 7
    pred = model_variance(m, scattered)
    np.testing.assert_allclose(np.mean(scattered / pred, 0), 1.0, rtol=1e-6)
