"""The likelihood's weights: from a variance that does not follow each pixel's own Monte Carlo realisation
(issues 16 and 22). Synthetic Monte Carlo pixels of known mean, whose rare bright samples make a pixel's batch
variance grow with its batch mean: weights from the measured variances fit K many standard errors low; the
default weights, the variance at unlimited samples (one noise level per channel, FitConfig(weights="unlimited")),
and the model's predicted variance (noise.model_variance, weights="model") recover it, and the default's
intervals, widened by the reference's noise (fitting.summary.interval_factors), are the estimate's own spread."""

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
        measured = F.fit_material(data, F.FitConfig(posterior=False, weights="measured"))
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
    plain = F.fit_material(data, F.FitConfig(posterior=False, weights="measured"))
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


POSTERIOR_SD_RTOL = 0.06  # a posterior sd from ESS > 1000 draws against its analytic value: 3 x 1 / sqrt(2 ESS)
SD_RTOL = 0.1  # the widened Laplace sd against the analytic standard error: the batch variances' own scatter
# (sqrt(2 / 7) per pixel for 8 batches, the bright samples' heavy tail) averages down over the 3000 pixels to a few %


def test_unlimited_weights_recover_k_and_their_widths_are_the_estimates_spread():
    """weights="unlimited" (the default): the pixels weighted equally (their variance is one level, the mean
    measured noise over pixels and channels, rounded up to the likelihood's 10% grid), so K = sum D y / sum D^2,
    unbiased whatever the pixels' own realisations: every K within Z_EACH standard errors (standard_error with equal weights and the
    true variances: the analytic spread of that estimate). Its Laplace sd, scaled by the interval factor (the
    sandwich sum w^2 var D^2 / (sum w D^2)^2 over the likelihood's 1 / sum w D^2), is that standard error within
    SD_RTOL, in the channel noisier than the pooled level and in the quieter one alike."""
    from phongval.fitting.posterior import laplace_widths

    z, ratio = [], []
    for seed in SEEDS:
        data, var_true = monte_carlo_pixels(seed)
        fit = F.fit_material(data, F.FitConfig(posterior=False))
        assert fit.diagnostics["weights"]["variance"] == "unlimited" and fit.model == "D"
        se = standard_error(data, np.ones_like(var_true), var_true)
        z.append((np.array(fit.params.k_d) - K_TRUE) / se)
        lap = laplace_widths(fit)
        sd = dict(zip(lap["names"], lap["sd"]))
        ratio.append([sd[f"k_d.{c}"] / se[i] for i, c in enumerate("rgb")])
        # the level is one for all channels (its mean noise): green, the brightest, is noisier than it, blue quieter,
        # and each channel's factor is its own D^2-weighted noise over the level (sigma_model at its floor)
        level = fit.diagnostics["weights"]["reference_noise_level"][0]
        factor = np.sum(data.D ** 2 * data.var, 0) / (level * np.sum(data.D ** 2, 0))
        np.testing.assert_allclose([fit.chi2["interval_factor"][f"k_d.{c}"] for c in "rgb"], factor, rtol=0.01)
        assert factor[1] > 1.5 > 0.7 > factor[2]
    z = np.array(z)
    assert np.all(np.abs(z) < Z_EACH), z
    assert abs(z.mean()) < Z_MEAN, z
    np.testing.assert_allclose(ratio, 1.0, rtol=SD_RTOL)


def test_interval_factor_widens_where_the_pixels_that_fix_a_parameter_are_noisier():
    """Half the pixels carry all of K_D's information (D = 1 against D = 0.05) and 9x the noise of the others: the
    pooled level (the mean variance, 5x the quiet one) understates their noise, and the interval factor is the
    analytic sandwich ratio sum D^2 (var + s2) / ((level + s2) sum D^2), s2 = sigma_model^2 (the model is exact:
    sigma_model sits at its floor)."""
    rng = np.random.default_rng(3)
    n = 4000
    D = np.repeat(np.where(np.arange(n) < n // 2, 1.0, 0.05)[:, None], 3, 1)
    var = np.where(D > 0.5, 9e-4, 1e-4)
    y = K_TRUE * D + np.sqrt(var) * rng.standard_normal((n, 3))
    data = F.MaterialData(material="h", pixels=np.arange(n), y=y, var=var, A=np.zeros(3), D=D,
                          spix=np.zeros(0, np.int64), h=np.zeros((0, 1)), w=np.zeros((0, 1, 3)), ambient_kind="none")
    fit = F.fit_material(data, F.FitConfig(walkers=16))
    level = np.array(fit.diagnostics["weights"]["reference_noise_level"])
    s2 = fit.params.sigma_model ** 2  # at its floor, a few thousandths of the level
    expect = np.sum(D ** 2 * (var + s2), 0) / ((level + s2) * np.sum(D ** 2, 0))  # ~ 9 / 5 = 1.8
    got = [fit.chi2["interval_factor"][f"k_d.{c}"] for c in "rgb"]
    np.testing.assert_allclose(got, expect, rtol=1e-3)
    assert min(got) > 1.5
    # the widened Laplace sd is the sandwich standard error of the equally weighted estimate, sqrt(sum D^2 (var +
    # s2)) / sum D^2 (the likelihood alone states sqrt((level + s2) / sum D^2), 1 / sqrt(1.8) of it); the numerical
    # Hessian's coupling with sigma_model adds well under a percent
    from phongval.fitting.posterior import laplace_widths

    lap = laplace_widths(fit)
    sd = dict(zip(lap["names"], lap["sd"]))
    sandwich = np.sqrt(np.sum(D ** 2 * (var + s2), 0)) / np.sum(D ** 2, 0)
    np.testing.assert_allclose([sd[f"k_d.{c}"] for c in "rgb"], sandwich, rtol=0.01)
    # and so is the posterior's: its draws are widened about the median by the same sqrt(factor); the draws' own
    # sd is uncertain by ~1 / sqrt(2 ESS), ESS in the thousands
    assert fit.diagnostics["converged"] and fit.diagnostics["ess"] > 1000, fit.diagnostics
    np.testing.assert_allclose([fit.posterior[f"k_d.{c}"]["std"] for c in "rgb"], sandwich, rtol=POSTERIOR_SD_RTOL)
