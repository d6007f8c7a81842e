"""Fits you can trust (issue 12): the n-dependent Gram entries of a material the highlight misses, checked entry by
entry against plain-NumPy pixel sums; the fit of a Phong-exact floor."""

import dataclasses
import math
import os

import numpy as np
import pytest
from pixel_sums import numpy_chi2_at_optimum, numpy_profile, numpy_specular

from phongval import fitting as F
from phongval.caster import compute_basis
from phongval.fitting import fit as fit_module
from phongval.fitting import optimum as optimum_module
from phongval.fitting.posterior import chain_correlations
from phongval.reference import Reference
from phongval.scene import PhongParams, load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
CHI2_TOL = 1e-9  # issue 12 item 2: the profile chi-square from the statistics equals the pixel sum to 1e-9 relative
GRAM_TOL = 1e-9  # each n-dependent Gram entry against its pixel sum, relative to its terms' magnitudes
K_TOL = 1e-7  # the profile's K against scipy's NNLS of the weighted design matrix (NNLS's own tolerance ~1e-10)
FLOOR_RHO = 0.5  # floor_white's reflectance in diffuse_mesh_two_lights.xml: Phong-exact K_D = rho / pi


def floor_data(sigma_rel=1e-4, seed=7, res=(64, 48), k=2):
    """floor_white of diffuse_mesh_two_lights.xml rendered by the caster with K_D = rho/pi, K_S = 0, plus Gaussian
    noise of sigma_rel times the rms signal: the data of issue 12's floor, without Mitsuba. Its highlight misses the
    floor (V.R <= 0.45 on every sample), so the S(n) entries fall by hundreds of decades over n."""
    scene = load_scene(os.path.join(SCENES, "diffuse_mesh_two_lights.xml"), resolution=res)
    basis = compute_basis(scene, supersample=k)
    params = [m.phong for m in scene.materials]
    params[scene.material_index("floor_white")] = PhongParams(k_d=[FLOOR_RHO / math.pi] * 3)
    img = basis.radiance(params)
    sigma = sigma_rel * float(np.sqrt(np.mean(img ** 2)))
    noisy = img + sigma * np.random.default_rng(seed).standard_normal(img.shape)
    ref = Reference(mean=noisy, variance=np.full_like(img, sigma ** 2))
    return F.material_data(scene, basis, ref, "floor_white", "direct")


def floor_data_sigma(sigma, seed=11):
    """floor_data with Gaussian noise of absolute sigma and reference variance sigma^2 exactly (the fit's float32
    floor bypassed)."""
    data = floor_data(sigma_rel=0.0)
    y = data.y + sigma * np.random.default_rng(seed).standard_normal(data.y.shape)
    return dataclasses.replace(data, y=y, var=np.full_like(data.var, sigma ** 2))


# n at segment edges of the interpolation in log10 n (half a decade each, from 0.1) and inside them, up to where
# S^2 at the floor's brightest highlight sample (V.R = 0.45) still exceeds the float64 range (0.45^800 = 1e-278)
EDGE_AND_INSIDE_N = (0.1, 0.3162, 1.0, 3.7, 10.0, 31.62, 36.15, 60.0, 100.0, 200.0, 316.2, 400.0)


def test_floor_profile_equals_the_pixel_sum_at_every_n():
    # issue 12: at n = 36.15 the tabulated sum w S^2 was 2.25e-17 against 3.46e-16, and the profile's K_S exploded
    data = floor_data()
    stats = F.sufficient_stats(data)
    s2 = float(np.median(data.var)) * 1e-4
    prob = F.ProfileLikelihood(stats, ("D", "S"), (math.sqrt(s2), 1.0))
    for n in EDGE_AND_INSIDE_N:
        th, chi2, _ = prob.linear(math.log10(n), 0.5 * math.log10(s2))
        ks, chi2_ref = numpy_profile(data, n, s2)
        assert abs(chi2 - chi2_ref) <= CHI2_TOL * chi2_ref, (n, chi2, chi2_ref)
        np.testing.assert_allclose(th[:, 1], ks[:, 0], rtol=K_TOL)
        # K_S: equal to NNLS's where the pixel sums give one the data can resolve (S at least 1e-12 of the signal)
        S = numpy_specular(data, n)
        np.testing.assert_allclose(th[:, 2] * S.max(axis=0), ks[:, 1] * S.max(axis=0),
                                   atol=K_TOL * float(np.max(data.y)))


# ------------------------------------------------------------------------------------- invariants (item 2)
RECOVER_RTOL = 1e-6  # noiseless synthetic data: the parameters come back to 1e-6 relative (issue 4)
SEGMENT_EDGES = (10 ** 0.5, 100.0)  # edges of the half-decade Chebyshev segments (from log10 0.1 = -1)


def plastic_data(n_truth, sigma, res=(48, 36), k=2, seed=None):
    """blue_plastic of roughplastic_sphere_spot.xml rendered by the caster with K_D, K_S and shininess n_truth,
    with reference variance sigma^2 exactly (the fit's float32 floor bypassed, so sigma can be 1e-12); Gaussian
    noise of that sigma when seed is given."""
    scene = load_scene(os.path.join(SCENES, "roughplastic_sphere_spot.xml"), resolution=res)
    basis = compute_basis(scene, supersample=k)
    truth = PhongParams(k_d=[0.08, 0.11, 0.2], k_s=[0.3, 0.3, 0.3], shininess=n_truth)
    params = [m.phong for m in scene.materials]
    params[scene.material_index("blue_plastic")] = truth
    img = basis.radiance(params)
    if seed is not None:
        img = img + sigma * np.random.default_rng(seed).standard_normal(img.shape)
    data = F.material_data(scene, basis, Reference(mean=img, variance=np.full_like(img, sigma ** 2)),
                           "blue_plastic", "direct")
    return dataclasses.replace(data, var=np.full_like(data.var, sigma ** 2)), truth


def assert_invariants_hold(r, data, allow=()):
    """No flag but those in allow; the statistics' chi-square equals the pixel sum to CHI2_TOL relative (or to
    the rounding the fit reports for a specular fit far below its signal), both the fit's own pixel sum and one
    formed independently in plain NumPy (pixel_sums) at the reported optimum; -log L no worse than the start."""
    inv = r.diagnostics["invariants"]
    assert set(r.diagnostics["flags"]) <= set(allow), r.diagnostics["flags"]
    assert inv["gram_relative_error"] <= GRAM_TOL, inv
    independent = numpy_chi2_at_optimum(data, r.params.to_dict(), r.diagnostics["weights"]["variance"])
    for pixels in (inv["chi2_pixels"], independent):
        assert abs(inv["chi2_statistics"] - pixels) <= CHI2_TOL * max(pixels, 1.0) + inv["chi2_precision"], (
            pixels, inv)
    diff = abs(inv["chi2_statistics"] - independent)
    # the rounding allowance is flagged whenever it could matter to the likelihood (more than 0.1 in chi-square)
    assert ("statistics_precision" in r.diagnostics["flags"]) == (inv["chi2_precision"] > 0.1), inv
    if "S" not in r.model:  # no allowance without the specular sums (a chi-square below 1 is compared absolutely)
        assert diff <= CHI2_TOL * max(independent, 1.0), (independent, inv)
    assert inv["neg_loglike_start"] is None or inv["neg_loglike_optimum"] <= inv["neg_loglike_start"], inv


@pytest.mark.parametrize("n_truth", (0.1, *SEGMENT_EDGES, 36.15, 1e6))
def test_noiseless_fit_at_prior_and_segment_edges(n_truth):
    data, truth = plastic_data(n_truth, 1e-4)
    r = F.fit_material(data, F.FitConfig(posterior=False))
    assert_invariants_hold(r, data)
    if n_truth == 1e6:
        # (V.R)^1e6 is 1/e at V.R = 1 - 1e-6: no caster sample of this sphere comes that close, so the highlight is
        # invisible and the fit must say so rather than invent K_S and n
        assert r.model == "D" and "k_s, n" in r.left_out, (r.model, r.left_out)
        np.testing.assert_allclose(r.params.k_d, truth.k_d, rtol=RECOVER_RTOL)
        return
    assert r.model == "D+S", (r.model, r.reason)
    for key in ("k_d", "k_s"):
        np.testing.assert_allclose(getattr(r.params, key), getattr(truth, key), rtol=RECOVER_RTOL)
    assert r.params.n == pytest.approx(n_truth, rel=RECOVER_RTOL)
    assert ("n" in r.diagnostics["at_bound"]) == (n_truth == F.N_MIN)  # the prior's lower edge is reported


SIGMAS = (1e-12, 1e-9, 1e-6, 1e-4, 1e-2, 1.0)


@pytest.mark.parametrize("sigma", SIGMAS)
def test_diffuse_fit_invariants_hold_for_reference_sigmas_from_1e_12_to_1(sigma):
    # the floor's signal is ~0.2; sigma = 1 buries it, 1e-12 is below float64's view of it (the fit's sigma_model
    # floor, 1e-6 of the rms signal, takes over): the statistics must equal the pixel sums all the way
    data = floor_data_sigma(sigma)
    r = F.fit_material(data, F.FitConfig(posterior=False))
    assert_invariants_hold(r, data)
    assert r.model == "D" or sigma >= 1.0, (r.model, r.reason)


@pytest.mark.parametrize("sigma", SIGMAS)
def test_specular_fit_invariants_hold_for_reference_sigmas_from_1e_12_to_1(sigma):
    data, truth = plastic_data(30.0, sigma, seed=3)
    r = F.fit_material(data, F.FitConfig(posterior=False))
    # below sigma ~ 1e-5 a perfect specular fit is a chi-square of ~1e3 formed from sums of ~1e13: the fit must
    # say that its statistics are rounding-limited there (measured: +-0.4..40 in chi-square at 1e-6..1e-12)
    assert_invariants_hold(r, data, allow=("statistics_precision",) if sigma <= 1e-6 else ())
    if sigma <= 1e-4:
        # independent truth: each K_D within 10 sigma(K_D) of the truth; sigma(K_D) < sigma / sqrt(sum w D^2 /
        # w) = sigma / |D| < sigma here (|D| > 1 over the sphere's pixels), and sigma_model >= 1e-6 of the rms
        np.testing.assert_allclose(r.params.k_d, truth.k_d, atol=10 * max(sigma, 1e-6), rtol=0)
        assert r.model == "D+S"


def test_a_wrong_statistic_is_flagged_and_logged(monkeypatch, caplog):
    data, _ = plastic_data(30.0, 1e-3, seed=1)
    real = fit_module.statistics_table

    class OffBy1e6:  # sum w r^2 one part in a million too large: the chi-square no longer matches the pixels
        def __init__(self, table):
            self.table = table

        def stats(self, name):
            st = self.table.stats(name)
            fixed = st.fixed.copy()
            fixed[..., 5] *= 1 + 1e-6
            return dataclasses.replace(st, fixed=fixed)

    monkeypatch.setattr(fit_module, "statistics_table", lambda d, v: OffBy1e6(real(d, v)))  # as fit_material calls it
    with caplog.at_level("WARNING", logger="phongval.fitting"):
        r = F.fit_material(data, F.FitConfig(posterior=False))
    assert "chi2_statistics_vs_pixels" in r.diagnostics["flags"]
    assert any("chi2_statistics_vs_pixels" in rec.getMessage() for rec in caplog.records)
    # the noise level stays a number: this data's variance (sigma^2 everywhere) is below the footprint terms the
    # basis gives its edge pixels, and their difference is clipped at 0, not square-rooted negative (issue 23)
    assert 0.0 < r.chi2["noise_rms"] <= 1e-3, r.chi2["noise_rms"]


CHI2_FLAGGED, CHI2_UNFLAGGED = 1e-7, 1e-11  # issue 23: relative shifts of the statistics' chi-square either side
# of the invariant's tolerance (CHI2_INVARIANT_TOL, 1e-9): the first must be flagged, the second not


def test_the_chi2_invariant_flags_a_shift_of_1e7_and_not_of_1e11(monkeypatch):
    """One (bin, channel) entry's sum r^2 shifted so that the statistics' chi-square at the optimum moves by
    CHI2_FLAGGED relative (flagged) and by CHI2_UNFLAGGED (not flagged, a shift far below the tolerance and near
    the rounding the check allows, 1e-14 of sum w r^2 ~ 1e-10 of the chi-square here). The tolerance multiplied by
    1e6 (the surviving mutant of issue 23) lets the first through and fails this test. The shift delta is exact in
    the chi-square: the entry's sum r^2 enters it as delta / (var_b + sigma_model^2), whatever K and n (the optimum
    does not move for it)."""
    data, _ = plastic_data(30.0, 1e-3, seed=1)
    r0 = F.fit_material(data, F.FitConfig(posterior=False))
    assert "chi2_statistics_vs_pixels" not in r0.diagnostics["flags"]
    chi2 = r0.diagnostics["invariants"]["chi2_pixels"]
    assert r0.diagnostics["invariants"]["chi2_precision"] < 0.1 * CHI2_FLAGGED * chi2  # rounding cannot hide it
    s2 = r0.params.sigma_model ** 2
    real = fit_module.statistics_table

    def shifted(rel):
        class Shifted:
            def __init__(self, table):
                self.table = table

            def stats(self, name):
                st = self.table.stats(name)
                b, c = np.argwhere(st.count > 0)[0]
                fixed = st.fixed.copy()
                fixed[b, c, 5] += rel * chi2 * (st.var_b[b, c] + s2)
                return dataclasses.replace(st, fixed=fixed)

        monkeypatch.setattr(fit_module, "statistics_table", lambda d, v: Shifted(real(d, v)))
        return F.fit_material(data, F.FitConfig(posterior=False))

    big = shifted(CHI2_FLAGGED)
    assert "chi2_statistics_vs_pixels" in big.diagnostics["flags"]
    assert big.diagnostics["invariants"]["chi2_relative_difference"] == pytest.approx(CHI2_FLAGGED, rel=0.2)
    small = shifted(CHI2_UNFLAGGED)
    assert "chi2_statistics_vs_pixels" not in small.diagnostics["flags"], small.diagnostics["flags"]


def test_a_failed_optimizer_stage_and_a_bad_optimum_are_flagged(monkeypatch, caplog):
    # truth = the scene's own BSDF-derived starting values, so -log L there is the noise minimum
    scene = load_scene(os.path.join(SCENES, "roughplastic_sphere_spot.xml"), resolution=(48, 36))
    basis = compute_basis(scene, supersample=2)
    img = basis.radiance([m.phong for m in scene.materials])
    sigma = 1e-4
    img = img + sigma * np.random.default_rng(2).standard_normal(img.shape)
    data = F.material_data(scene, basis, Reference(mean=img, variance=np.full_like(img, sigma ** 2)),
                           "blue_plastic", "direct")
    r = F.fit_material(data, F.FitConfig(posterior=False))
    assert not r.diagnostics["flags"], r.diagnostics["flags"]  # the unbroken fit
    real = F.ProfileLikelihood.neg_loglike
    calls = {"n": 0}

    def fails_once(self, u, v):  # the 5th evaluation (inside the global stage) raises
        calls["n"] += 1
        if calls["n"] == 5:
            raise RuntimeError("broken objective")
        return real(self, u, v)

    monkeypatch.setattr(F.ProfileLikelihood, "neg_loglike", fails_once)
    with caplog.at_level("WARNING", logger="phongval.fitting"):
        r = F.fit_material(data, F.FitConfig(posterior=False))
    flags = r.diagnostics["flags"]
    assert "optimizer" in flags and "global GN_DIRECT_L: RuntimeError: broken objective" in flags["optimizer"], flags
    assert any("optimizer" in rec.getMessage() for rec in caplog.records)
    # an optimiser that cannot move (one global evaluation, polishes of 1 evaluation) stops at n = 10^2.5 against
    # the truth 21.7: -log L there is worse than at the starting values (the truth)
    monkeypatch.setattr(F.ProfileLikelihood, "neg_loglike", real)
    monkeypatch.setattr(optimum_module, "POLISH_EVALS", 1)
    caplog.clear()
    with caplog.at_level("WARNING", logger="phongval.fitting"):
        r = F.fit_material(data, F.FitConfig(posterior=False, global_evals=1, starts=1))
    flags = r.diagnostics["flags"]
    assert "worse_than_start" in flags, (flags, r.diagnostics["invariants"], r.params)
    assert any("worse_than_start" in rec.getMessage() for rec in caplog.records)


# ---------------------------------------------------------------------------- steps and convergence (item 4)
def test_steps_cap_is_honoured_exactly_and_the_diagnosis_is_real():
    data = floor_data(sigma_rel=1e-3)
    # 610: not a multiple of the 250-step chunk, and below the default minimum of 1000 steps
    short = F.fit_material(data, F.FitConfig(max_steps=610))
    d = short.diagnostics
    assert d["steps"] == 610 and d["burn_in"] < 610
    # the criterion, recomputed from the reported numbers: converged means 50 tau (emcee) and R-hat < 1.01 (ArviZ)
    assert d["converged"] == (610 >= 50 * d["tau_max"] and d["rhat_max"] < 1.01), d
    assert d["converged"] or "cap of 610 steps" in d["reason"]
    long = F.fit_material(data, F.FitConfig(max_steps=20000))
    d = long.diagnostics
    summary = {k: d[k] for k in ("rhat_max", "ess", "tau_max", "steps")}
    assert d["converged"] and d["steps"] < 20000 and d["steps"] >= 50 * d["tau_max"], summary
    assert d["steps"] % F.CHUNK == 0  # stopped at a check
    assert d["rhat_max"] < 1.01 and d["ess"] >= 1000, summary  # ArviZ: split R-hat and bulk ESS of a converged chain
    # the short chain's spread of K_D agrees with the long one's only roughly; the long one's median is within 3
    # sigma of the truth rho / pi (an independent value)
    post = long.posterior["k_d.g"]
    assert abs(post["median"] - FLOOR_RHO / math.pi) < 3 * post["std"]


def test_a_chain_that_cannot_converge_within_the_cap_is_stopped_at_the_first_check_that_shows_it():
    # a narrow curved ridge, y = exp(a) to 1% over 0 < a < 12 (the shape of a K_S lobe narrowing onto a few pixels,
    # K_S growing as exp(n)): the ensemble's linear moves creep along it, its estimated tau grows with the chain
    # (about steps / 10 here), and 50 tau passes 2x the 1000-step cap at the 500-step check; a chain that mixes (the
    # test above) is unaffected
    import emcee

    from phongval.fitting import posterior as P

    def ridge(x):
        a, y = x[:, 0], x[:, 1]
        inside = (a > 0) & (a < 12) & (y > 0)
        return np.where(inside, -0.5 * ((y - np.exp(a)) / (1e-2 * np.exp(a))) ** 2, -np.inf)

    sampler = emcee.EnsembleSampler(8, 2, ridge, vectorize=True, moves=[(emcee.moves.DEMove(), 1.0)])
    sampler.random_state = np.random.RandomState(0).get_state()
    start = np.array([1.0, math.e]) + 1e-3 * np.random.default_rng(0).standard_normal((8, 2))
    config = F.FitConfig(min_steps=250, max_steps=1000)
    steps, converged, tau = P._run_chain(sampler, start, config, None)
    assert not converged and steps < config.max_steps and steps % F.CHUNK == 0, (steps, tau)
    assert np.max(P.AUTOCORR_TOL * tau) > P.HOPELESS * config.max_steps  # the rule that stopped it, recomputed
    assert "stopped at" in P._not_converged_reason(steps, config.max_steps, float(np.max(tau)), 1.5)


def test_tau_from_the_chain_thinned_by_a_quarter_of_tau_is_the_whole_chains():
    # posterior._run_chain estimates tau on the chain thinned by a quarter of the last check's tau (emcee's
    # get_autocorr_time(thin=...)): on a correlated 4-d Gaussian sampled by emcee's stretch move (tau ~ 30-60), the
    # thinned estimate is within 10% of the whole chain's and, for tau's use as a stopping rule, not shorter by more
    # than 5% (5 seeds read 0.99-1.06 of it)
    import emcee

    from phongval.fitting import posterior as P

    cov = np.array([[1.0, 0.9, 0, 0], [0.9, 1.0, 0, 0], [0, 0, 1.0, -0.5], [0, 0, -0.5, 1.0]])
    prec = np.linalg.inv(cov)

    def gauss(x):
        return -0.5 * np.einsum("ij,jk,ik->i", x, prec, x)

    sampler = emcee.EnsembleSampler(16, 4, gauss, vectorize=True)
    sampler.random_state = np.random.RandomState(3).get_state()
    sampler.run_mcmc(np.random.default_rng(3).standard_normal((16, 4)), 6000, progress=False)
    whole = sampler.get_autocorr_time(tol=0, discard=1000)
    k = P.check_thin(whole)
    thinned = sampler.get_autocorr_time(tol=0, discard=1000, thin=k)
    assert k >= 4, whole
    np.testing.assert_allclose(thinned, whole, rtol=0.10)
    assert np.all(thinned >= 0.95 * whole), (thinned, whole)


def test_the_ambient_diffuse_cosine_is_the_weighted_pixel_sum_and_names_a_degeneracy():
    """fitting.degeneracy: the cosine from the statistics' binned sums equals the one summed over the pixels directly
    (numpy, below); where D is proportional to A (every pixel alike: a constant unoccluded light) it is 1, and the
    degeneracy is named with the factor 1 / sqrt(1 - c^2) and the terms the model kept."""
    from phongval.fitting.degeneracy import AD_DEGENERATE, ambient_diffuse_cosine, ambient_diffuse_degeneracy

    data = dataclasses.replace(floor_data(sigma_rel=1e-3), A=np.array([0.2, 0.3, 0.4]), ambient_kind="unit")
    stats = F.sufficient_stats(data)
    a = np.broadcast_to(data.A, data.y.shape)
    w = 1.0 / data.lik_var
    direct = np.sum(w * a * data.D, 0) / np.sqrt(np.sum(w * a * a, 0) * np.sum(w * data.D * data.D, 0))
    # the statistics quantize the variance in 10% bins (VARIANCE_BIN): the weights differ by up to 5% per pixel
    np.testing.assert_allclose(ambient_diffuse_cosine(stats), direct, rtol=1e-2)
    named = ambient_diffuse_degeneracy(stats, ["D", "A"], "A+D") is not None
    assert named == (float(np.max(direct)) > AD_DEGENERATE)
    flat = dataclasses.replace(data, D=3.0 * a)  # D = 3 A on every pixel: the two terms predict the same image
    stats = F.sufficient_stats(flat)
    np.testing.assert_allclose(ambient_diffuse_cosine(stats), 1.0, rtol=1e-12)
    deg = ambient_diffuse_degeneracy(stats, ["D", "A"], "A")
    assert deg["model_keeps"] == ["A"] and deg["uncertainty_factor"] > 1e6
    assert ambient_diffuse_degeneracy(stats, ["D"], "D") is None  # no ambient term offered: nothing to confuse


def test_an_undefined_correlation_is_null_and_flagged():
    flat = np.random.default_rng(0).standard_normal((500, 3))
    flat[:, 1] = 0.25  # a parameter the walkers do not move
    corr, flags = chain_correlations(flat, ["a", "b", "c"], 10.0)
    assert corr["matrix"][0][1] is None and corr["matrix"][1][1] is None and corr["matrix"][0][2] is not None
    assert "correlations_undefined" in flags and "b" in flags["correlations_undefined"]


# ----------------------------------------------------------------------------------- shadow edges in a pixel
def test_footprint_variance_of_a_pixel_one_sixteenth_shadowed():
    # 16 caster samples, one shadowed (d = 0), 15 lit (d = L): the integrand's spread over the pixel is the
    # Bernoulli variance p (1 - p) L^2 with p = 1/16 (independent of the code: the textbook formula)
    from phongval.reference.noise import footprint_variance

    L, p, k_d, spp = 2.5, 1 / 16, np.array([0.1, 0.2, 0.3]), 64
    d = np.array([[(1 - p) * L] * 3, [L] * 3])
    d_sq = np.array([[(1 - p) * L ** 2] * 3, [L ** 2] * 3])
    caster, floor = footprint_variance(k_d, d, d_sq, np.array([16, 16]), np.array([True, False]), spp)
    spread = p * (1 - p) * L ** 2 * k_d ** 2
    np.testing.assert_allclose(caster[0], spread / 16, rtol=1e-12)
    np.testing.assert_allclose(floor[0], spread / spp, rtol=1e-12)
    assert not caster[1].any() and not floor[1].any()  # a pixel whose samples see the same lights adds nothing
    assert not footprint_variance(k_d, d, d_sq, np.array([16, 16]), np.array([True, True]), None)[1].any()
    # the floor lifts a measured variance below it (batches that all missed the shadow) and leaves a larger one;
    # the caster's share adds to either (float32 rounding aside: a mean of 0 and an rms of 1 give 1e-12)
    from phongval.reference.noise import noise_variance

    measured = np.array([[0.0] * 3, [1.0] * 3])
    got = noise_variance(np.zeros((2, 3)), measured, (caster[[0, 0]], floor[[0, 0]]))
    np.testing.assert_allclose(got[0], floor[0] + caster[0] + 1e-12, rtol=1e-9)
    np.testing.assert_allclose(got[1], 1.0 + caster[0] + 1e-12, rtol=1e-9)


def test_a_shadow_edge_inside_a_pixel_is_seen_by_the_basis():
    # conductor_copper_directional.xml at its 160x120: the copper sphere's shadow on the floor crosses pixel
    # (x 95, y 91) so that 1 of the 16 samples of a 4 x 4 supersampling is shadowed (measured: the k = 4 diffuse term
    # is exactly 15/16 of the centre ray's); the basis must flag the pixel and hold the samples' second moment
    scene = load_scene(os.path.join(SCENES, "conductor_copper_directional.xml"))
    m = scene.material_index("floor_white")
    centre = compute_basis(scene, supersample=1).diffuse[m][91, 95]
    b = compute_basis(scene, supersample=4)
    np.testing.assert_allclose(b.diffuse[m][91, 95], 15 / 16 * centre, rtol=1e-9)
    assert b.light_set_varies[91, 95] and not b.light_set_varies[60, 20]  # a fully lit floor pixel far from it
    p = 1 / 16
    np.testing.assert_allclose(b.diffuse_sq[m][91, 95] - b.diffuse[m][91, 95] ** 2, p * (1 - p) * centre ** 2,
                               rtol=1e-9)


def test_a_reference_that_missed_a_small_shadow_does_not_blow_up_the_floor(tmp_path):
    # The same floor at 64 spp (direct, 8 batches, seed 0: --spp auto's first stage; with the batch seeds before
    # reference format 2): all 64 samples of pixel (95, 91) are lit, so its batches agree (variance ~0) while 5.5%
    # of the pixel is in shadow. Without the footprint floor the pixel alone sits 45,000 sigma off and the
    # Phong-exact floor's noise-only reduced chi-square read 2.2e5; with it, the floor reads like the noise
    # (FLOOR_CHI2_MAX) and K_D = rho/pi within the Phong-exact tests' 0.5%.
    from phongval import pipeline
    from phongval.pipeline.options import FitOptions, ReferenceOptions, ValidateConfig

    FLOOR_CHI2_MAX = 3.0
    cfg = ValidateConfig(reference=ReferenceOptions(spp=64, batches=8, cache_dir=str(tmp_path / "cache")),
                         fit=FitOptions(posterior=False))
    out = pipeline.validate(os.path.join(SCENES, "conductor_copper_directional.xml"), str(tmp_path / "out"), cfg)
    floor = out.document["materials"]["floor_white"]
    assert floor["model"] == "D"
    np.testing.assert_allclose(floor["optimum"]["k_d"], FLOOR_RHO / math.pi, rtol=5e-3)
    print(f"floor_white at 64 spp: noise-only reduced chi-square {floor['chi2']['reduced_chi2_noise_only']:.3g}, "
          f"K_D {floor['optimum']['k_d'][1]:.5f} (rho/pi {FLOOR_RHO / math.pi:.5f})")
    assert floor["chi2"]["reduced_chi2_noise_only"] < FLOOR_CHI2_MAX
