"""Fitting: the O(1) statistics against direct pixel sums, recovery of known parameters, variable projection
against a plain all-parameter fit, interval coverage, and fits of Mitsuba references."""

import json
import math
import os

import numpy as np
import pytest
from pixel_sums import numpy_neg_loglike, numpy_specular, numpy_weights

from phongval import fitting as F
from phongval.caster import compute_basis
from phongval.errors import PhongvalError
from phongval.reference import Reference, ReferenceCache, render_reference
from phongval.scene import PhongParams, load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "reference_scenes")
STATS_TOL = 1e-9  # issue 4: the tabulated statistics equal the direct pixel sum to 1e-9 relative
RECOVER_TOL = 1e-6  # issue 4: noiseless synthetic data recover the parameters to 1e-6 relative
MITSUBA_F32 = 1e-4  # Mitsuba's float32 direct lighting on diffuse_sphere_point.xml: 4e-5..9e-5 below the closed form


_NOISELESS: dict = {}


def _noiseless(name, material, truth, res, k):
    """(scene, basis, image) of the scene with `truth` on `material`, made once per process (the coverage test's
    replicates differ only in their noise)."""
    key = (name, material, repr(truth), res, k)
    if key not in _NOISELESS:
        scene = load_scene(os.path.join(SCENES, name), resolution=res)
        basis = compute_basis(scene, supersample=k)
        params = [m.phong for m in scene.materials]
        params[scene.material_index(material)] = truth
        _NOISELESS.clear()  # one at a time: a basis can be large
        _NOISELESS[key] = scene, basis, basis.radiance(params)
    return _NOISELESS[key]


def synthetic(name, material, truth, sigma, seed=None, res=(48, 36), k=2, integrator="direct"):
    """A Phong image of the scene with `truth` on `material` (the caster's own basis), plus Gaussian noise."""
    scene, basis, img = _noiseless(name, material, truth, tuple(res), k)
    noisy = img if seed is None else img + sigma * np.random.default_rng(seed).standard_normal(img.shape)
    ref = Reference(mean=noisy, variance=np.full_like(img, sigma ** 2))
    return F.material_data(scene, basis, ref, material, integrator)


GOLD = PhongParams(k_a=[0.05, 0.04, 0.02], k_d=[0.1, 0.08, 0.03], k_s=[1.5, 1.2, 0.5], shininess=25.0)
PLASTIC = PhongParams(k_d=[0.08, 0.11, 0.2], k_s=[0.3, 0.3, 0.3], shininess=30.0)


def direct_neg_loglike(data, theta, n, s2):
    """-log L summed pixel by pixel in plain NumPy (tests/pixel_sums.py, independent of fitting.py's helpers)."""
    return numpy_neg_loglike(data, theta, n, s2)


def assert_statistics_equal_pixel_sum(stats, data, rng, label=""):
    """-log L of A+D+S from `stats` (LogPosterior) equals the NumPy pixel sum over `data` (its var the likelihood's)
    to STATS_TOL, at random K and sigma_model and at n across the range."""
    lp = F.LogPosterior(F.ProfileLikelihood(stats, ("A", "D", "S"), (1e-5, 1.0)))
    for n in (0.3, 4.0, 25.0, 311.0, 7.7e3, 2e5):
        theta = np.abs(rng.normal(0.5, 0.3, (3, 3)))
        s2 = 10 ** rng.uniform(-8, -4)
        x = np.concatenate([theta[:, 0], theta[:, 1], theta[:, 2], [math.log10(n), 0.5 * math.log10(s2)]])
        tab = -lp(x[None])[0]
        ref = direct_neg_loglike(data, theta, n, s2)
        assert abs(tab - ref) <= STATS_TOL * abs(ref), (label, n, tab, ref)


def test_statistics_equal_the_direct_pixel_sum():
    data = synthetic("roughconductor_directional.xml", "gold", GOLD, 1e-3, seed=1)
    stats = F.sufficient_stats(data)
    rng = np.random.default_rng(0)
    assert_statistics_equal_pixel_sum(stats, data, rng)
    # the profile's linear solution equals scipy's NNLS on the weighted design matrix
    from scipy.optimize import nnls

    prob = F.ProfileLikelihood(stats, ("A", "D", "S"), (1e-5, 1.0))
    n, s2 = 25.0, 1e-7
    th, _, _ = prob.linear(math.log10(n), 0.5 * math.log10(s2))
    w = np.sqrt(numpy_weights(data, s2))
    S = numpy_specular(data, n)
    for c in range(3):
        X = np.stack([np.full(data.n_pixels, data.A[c]), data.D[:, c], S[:, c]], 1) * w[:, c:c + 1]
        ref, _ = nnls(X, data.y[:, c] * w[:, c])
        np.testing.assert_allclose(th[c], ref, rtol=1e-8, atol=1e-12)


def test_one_table_serves_every_weighting_at_the_direct_pixel_sum():
    """fitting.table: the per-pixel sums taken once over fine bins, then merged per weighting (the Gram sums added,
    the n-dependent ones added node by node in the log domain). Pixels of three noise levels and a footprint term
    on a tenth of them: the measured weighting keeps ~3 levels, the unlimited one (footprint + one pooled level)
    merges them; each weighting's -log L equals the pixel sum in plain NumPy (tests/pixel_sums.py, with that
    weighting's variances) to STATS_TOL at n across the range."""
    import dataclasses

    from phongval.fitting.table import statistics_table

    data = synthetic("roughconductor_directional.xml", "gold", GOLD, 1e-3, seed=1)
    rng = np.random.default_rng(4)
    var = data.var * rng.choice([1.0, 4.0, 16.0], size=data.var.shape)
    caster = np.where(rng.random(data.var.shape[:1])[:, None] < 0.1, 3e-6, 0.0) * np.ones(3)
    data = dataclasses.replace(data, var=var + caster, caster_var=caster)
    unlimited = caster + np.exp(0.1 * np.ceil(np.log(np.mean(var)) / 0.1))
    table = statistics_table(data, {"measured": data.var, "unlimited": unlimited})
    assert len(table.levels) > len(np.unique(table.levels[:, 1]))  # the unlimited weighting merges fine bins
    for name, lik in (("measured", data.var), ("unlimited", unlimited)):
        assert_statistics_equal_pixel_sum(table.stats(name), dataclasses.replace(data, var=lik), rng, name)


def test_noiseless_data_recover_the_parameters():
    data = synthetic("roughconductor_directional.xml", "gold", GOLD, 1e-6)
    r = F.fit_material(data, F.FitConfig(posterior=False))
    assert r.model == "A+D+S"
    for key in ("k_a", "k_d", "k_s"):
        np.testing.assert_allclose(getattr(r.params, key), getattr(GOLD, key), rtol=RECOVER_TOL)
    assert r.params.n == pytest.approx(GOLD.shininess, rel=RECOVER_TOL)


def test_variable_projection_reaches_the_plain_all_parameter_optimum():
    import nlopt

    data = synthetic("roughplastic_sphere_spot.xml", "blue_plastic", PLASTIC, 2e-3, seed=5)
    # measured weights: the likelihood's variance is data.var, the one direct_neg_loglike sums with
    r = F.fit_material(data, F.FitConfig(posterior=False, weights="measured"))
    assert r.model == "D+S"
    # a plain nlopt fit of all 8 parameters (K_D, K_S per channel, log10 n, log10 sigma_model) on the pixel sums,
    # started from the BSDF-derived values, with no knowledge of the structure
    start = np.concatenate([np.full(3, 0.1), np.full(3, 0.15), [1.3], [-4.0]])
    s_lo, s_hi = math.log10(2e-5), 0.0

    def f(x, grad):
        theta = np.zeros((3, 3))
        theta[:, 1], theta[:, 2] = x[:3], x[3:6]
        return direct_neg_loglike(data, theta, 10 ** x[6], 10 ** (2 * x[7]))

    opt = nlopt.opt(nlopt.LN_BOBYQA, 8)
    opt.set_lower_bounds([0] * 6 + [-1, s_lo])
    opt.set_upper_bounds([10] * 6 + [6, s_hi])
    opt.set_min_objective(f)
    opt.set_ftol_rel(1e-14)
    opt.set_maxeval(20000)
    x = opt.optimize(start)
    plain = opt.last_optimum_value()
    varpro = r.chi2["neg_loglike"]
    assert varpro <= plain + 1e-6 * abs(plain)  # never worse than the plain fit
    np.testing.assert_allclose(r.params.k_d, x[:3], rtol=1e-4)
    np.testing.assert_allclose(r.params.k_s, x[3:6], rtol=1e-4)
    assert math.log10(r.params.n) == pytest.approx(x[6], abs=1e-4)


def _one_thread():
    import numba

    numba.set_num_threads(1)  # two worker processes on two cores: no oversubscription


COVERAGE_SEEDS = 2000  # for a power of 0.8 against 63% and 73% coverage (test_coverage_band_false_alarm_and_power)
COVERAGE_FALSE_ALARM = 1e-3  # issue 23 item 2: the chance that a calibrated posterior fails any of the checks
COVERAGE_CHECKS = 6  # the 68% and 95% intervals of k_d.g, k_s.g and log10_n


def coverage_band(n: int, level: float, checks: int = COVERAGE_CHECKS, false_alarm: float = COVERAGE_FALSE_ALARM
                  ) -> tuple[int, int]:
    """[lo, hi]: the counts of n independent draws covering the truth that a calibrated `level` interval passes.
    Each check is an exact two-sided binomial test at the Sidak level 1 - (1 - false_alarm)^(1/checks), split
    evenly between the tails, so all `checks` together fail a calibrated posterior with probability at most
    false_alarm (the binomial is discrete: a little less)."""
    from scipy.stats import binom

    tail = (1 - (1 - false_alarm) ** (1 / checks)) / 2
    lo = int(binom.ppf(tail, n, level))
    while lo > 0 and binom.cdf(lo - 1, n, level) > tail:
        lo -= 1
    while binom.cdf(lo, n, level) <= tail:
        lo += 1
    hi = int(binom.isf(tail, n, level))
    while binom.sf(hi, n, level) > tail:
        hi += 1
    while hi > 0 and binom.sf(hi - 1, n, level) <= tail:
        hi -= 1
    return lo, hi


def coverage_power(n: int, level: float, true: float) -> float:
    """The probability that coverage_band(n, level) rejects an interval whose true coverage is `true`."""
    from scipy.stats import binom

    lo, hi = coverage_band(n, level)
    return float(binom.cdf(lo - 1, n, true) + binom.sf(hi, n, true))


def test_coverage_band_false_alarm_and_power():
    """The coverage test's operating figures, from scipy's binomial (an exact sum, not the normal approximation):
    at COVERAGE_SEEDS = 2000 the band of the 68% interval is [1281, 1438] draws and of the 95% interval [1861,
    1935]; a calibrated posterior fails one of the six checks with probability at most 1e-3 (7.95e-4: each tail at
    most 8.3e-5); a 68% interval whose true coverage is 63% or 73% is caught with probability 0.83 and 0.86 (at
    1000 draws it was 0.33 and 0.35; 1900 draws would give 0.80 and 0.83)."""
    from scipy.stats import binom

    lo, hi = coverage_band(COVERAGE_SEEDS, 0.68)
    assert (lo, hi) == (1281, 1438)
    assert coverage_band(COVERAGE_SEEDS, 0.95) == (1861, 1935)
    each = [binom.cdf(lo - 1, COVERAGE_SEEDS, p) + binom.sf(h, COVERAGE_SEEDS, p)
            for p, (lo, h) in ((0.68, (lo, hi)), (0.95, coverage_band(COVERAGE_SEEDS, 0.95)))]
    assert 1 - np.prod([(1 - e) ** 3 for e in each]) <= COVERAGE_FALSE_ALARM  # the six checks together
    assert coverage_power(COVERAGE_SEEDS, 0.68, 0.63) == pytest.approx(0.829, abs=5e-3)
    assert coverage_power(COVERAGE_SEEDS, 0.68, 0.73) == pytest.approx(0.860, abs=5e-3)
    assert coverage_power(COVERAGE_SEEDS, 0.68, 0.63) >= 0.8 and coverage_power(COVERAGE_SEEDS, 0.68, 0.73) >= 0.8
    assert coverage_power(1000, 0.68, 0.63) == pytest.approx(0.334, abs=5e-3)  # the 1000 draws before


def _coverage_one(seed):
    data = synthetic("roughplastic_sphere_spot.xml", "blue_plastic", PLASTIC, 4e-3, seed=seed, res=(32, 24), k=1)
    # chains run to convergence (50 tau and R-hat < 1.01, the default cap): the intervals the default fit reports.
    # (Issue 12 quoted 62.5-65.2% for 68% from another setup; here 400 seeds at a fixed 800 steps, not converged,
    # give 68-70% with the code before and after issue 12.)
    r = F.fit_material(data, F.FitConfig(walkers=32, seed=seed))
    truth = {"k_d.g": PLASTIC.k_d[1], "k_s.g": PLASTIC.k_s[1], "log10_n": math.log10(PLASTIC.shininess)}
    out = {}
    for key, t in truth.items():
        p = r.posterior[key]
        out[key] = (p["ci68"][0] <= t <= p["ci68"][1], p["ci95"][0] <= t <= p["ci95"][1])
    return r.model, out, r.diagnostics["converged"]


@pytest.mark.slow
def test_posterior_intervals_cover_the_truth():
    """COVERAGE_SEEDS independent noise draws, each chain run to convergence (the intervals the default fit
    reports): the number of draws whose 68% and 95% credible intervals cover the truth must lie in the exact
    binomial band of a calibrated interval (coverage_band: Sidak over the six checks, so a calibrated posterior
    fails this test with probability at most 1e-3 on any machine, whatever its seeds give; the power against a
    68% interval covering 63% or 73% is 0.83 and 0.86 at 2000 draws, test_coverage_band_false_alarm_and_power).
    Both cores; each worker makes the scene, its basis and the noiseless image once (`_noiseless`)."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2, initializer=_one_thread) as pool:
        results = list(pool.map(_coverage_one, range(COVERAGE_SEEDS), chunksize=10))
    assert all(model == "D+S" for model, _, _ in results)
    assert np.mean([conv for _, _, conv in results]) >= 0.99
    bands = {level: coverage_band(COVERAGE_SEEDS, level) for level in (0.68, 0.95)}
    for key in ("k_d.g", "k_s.g", "log10_n"):
        for j, level in enumerate((0.68, 0.95)):
            k = sum(out[key][j] for _, out, _ in results)
            lo, hi = bands[level]
            print(f"coverage {key}: {100 * level:.0f}% interval covers the truth in {k} of {COVERAGE_SEEDS} draws "
                  f"({100 * k / COVERAGE_SEEDS:.1f}%; a calibrated interval passes {lo}..{hi})")
            assert lo <= k <= hi, (key, level, k, (lo, hi))


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return ReferenceCache(str(tmp_path_factory.mktemp("refcache")))


def test_diffuse_mitsuba_reference_gives_rho_over_pi(cache):
    # phongval fit's default reference (256 spp, 16 batches). Mitsuba's float32 direct lighting sits 4e-5..9e-5
    # below the closed form on this sphere (more at grazing incidence): a systematic far below 0.5%, but not below
    # 3 sigma: with the default weights (every pixel alike, sigma(K_D) ~ 5e-6) the grazing pixels count as much
    # as the others and K_D reads ~9e-5 low, so the 3-sigma check allows MITSUBA_F32 of the value besides
    scene = load_scene(os.path.join(SCENES, "diffuse_sphere_point.xml"))
    ref = render_reference(scene, "direct", spp=256, batches=16, cache=cache)
    data = F.material_data(scene, compute_basis(scene, supersample=4), ref, "clay", "direct")
    r = F.fit_material(data)
    rho = np.array(scene.materials[scene.material_index("clay")].bsdf_params["reflectance"])
    assert r.model == "D" and "k_s, n" in r.left_out and "k_a" in r.left_out
    for c, ch in enumerate("rgb"):
        post = r.posterior[f"k_d.{ch}"]
        assert abs(post["median"] / (rho[c] / math.pi) - 1) < 0.005  # within 0.5%
        # and within 3 sigma of it, beyond Mitsuba's own float32 systematic
        assert abs(post["median"] - rho[c] / math.pi) < 3 * post["std"] + MITSUBA_F32 * rho[c] / math.pi
    assert r.diagnostics["converged"] and r.diagnostics["ess"] >= 1000


def test_rough_conductor_exponent_follows_roughness(cache):
    # The mirror-vector Phong exponent is roughly a quarter of the Blinn-Phong one, 2/alpha^2 - 2 (Walter 2007):
    # n ~ (2/alpha^2 - 2)/4. The band [0.5, 2] x that relation is where the fitted n must lie (measured: 1.38 for
    # GGX alpha 0.2 gold, 0.91 for Beckmann alpha 0.15 plastic; README).
    scene = load_scene(os.path.join(SCENES, "roughconductor_directional.xml"))
    ref = render_reference(scene, "direct", spp=1024, batches=16, cache=cache)
    data = F.material_data(scene, compute_basis(scene, supersample=4), ref, "gold", "direct")
    r = F.fit_material(data, F.FitConfig(posterior=False))
    alpha = scene.materials[scene.material_index("gold")].bsdf_params["alpha"]
    assert "S" in r.model
    assert 0.5 <= r.params.n / ((2 / alpha ** 2 - 2) / 4) <= 2.0


def test_ks_and_n_are_correlated_in_the_posterior():
    data = synthetic("roughplastic_sphere_spot.xml", "blue_plastic", PLASTIC, 2e-3, seed=3)
    r = F.fit_material(data)
    names = r.correlations["names"]
    corr = np.array(r.correlations["matrix"])
    c = corr[names.index("k_s.g"), names.index("log10_n")]
    assert abs(c) > 0.3, c  # the K_S-n coupling must show (and be reported)


def test_fit_cli_writes_json_usable_as_params(tmp_path):
    # the command line's entry point in this process (cli_here): what is tested is what fit writes and render reads
    from cli_here import run_here

    out = tmp_path / "fit.json"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    scene = os.path.join(SCENES, "roughplastic_sphere_spot.xml")
    r = run_here(["fit", scene, "--resolution", "64x48", "--spp", "64", "--batches", "8", "--material",
                  "blue_plastic", "--out", str(out)], tmp_path, env)
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    m = doc["materials"]["blue_plastic"]
    for key in ("model", "model_reason", "left_out", "models", "optimum", "posterior", "correlations", "chi2",
                "diagnostics", "pixels", "timings"):
        assert key in m
    assert doc["reference"]["spp"] == 64 and "blue_plastic" in r.stdout
    # the posterior draws beside it (fit.json schema 3): posterior_samples.npz for a file named fit.json
    from phongval.pipeline.fit_json import read_samples
    assert m["correlations"]["samples"]["file"] == "posterior_samples.npz" and "samples_thinned" not in m["correlations"]
    draws = read_samples(str(out), doc)["blue_plastic"]
    assert draws.shape == (m["correlations"]["samples"]["rows"], len(m["correlations"]["names"]))
    png = tmp_path / "fit.png"
    r2 = run_here(["render", scene, "--params", str(out), "--resolution", "64x48", "--out", str(png)], tmp_path, env)
    assert r2.returncode == 0 and png.exists(), r2.stderr
    bad = run_here(["fit", scene, "--material", "nosuch", "--out", str(tmp_path / "x.json")], tmp_path, env)
    assert bad.returncode == 2 and "nosuch" in bad.stderr and not (tmp_path / "x.json").exists()


def test_a_material_with_fewer_pixels_than_the_full_model_needs_is_refused():
    # the full model A+D+S has 11 parameters (3 x K_A, K_D, K_S, n, sigma_model) and a pixel gives 3 values: a
    # material of 3 or fewer fully covered pixels was fitted with about as many parameters as values. Counted here
    # from the basis itself (pure and fully covered pixels), at two sizes of the same scene.
    scene_path = os.path.join(SCENES, "diffuse_sphere_point.xml")
    seen = {}
    for res in ((3, 2), (4, 3), (6, 4), (48, 36)):  # 1, 2, 4 and 344 pixels of clay (measured)
        scene = load_scene(scene_path, resolution=res)
        basis = compute_basis(scene, supersample=2)
        m = scene.material_index("clay")
        count = int((basis.pure[m] & (basis.coverage[m] >= 1.0 - 1e-12)).sum())
        ref = Reference(mean=basis.radiance([mt.phong for mt in scene.materials]),
                        variance=np.full((res[1], res[0], 3), 1e-6))
        if 0 < count < 4:
            with pytest.raises(PhongvalError, match=rf"'clay': only {count} fully covered pixel\(s\), {3 * count} "
                                                    r"values; expected at least 4 pixels"):
                F.material_data(scene, basis, ref, "clay", "direct")
            seen["refused"] = count
        elif count >= 4:
            assert F.material_data(scene, basis, ref, "clay", "direct").n_pixels == count
            seen["fitted"] = count
    assert set(seen) == {"refused", "fitted"}, seen  # both sides of the bound were exercised


def test_unique_rows_is_numpys_row_wise_unique():
    """fitting.table.unique_rows against np.unique(axis=0) itself (the independent computation), on rows of mixed
    signs and ranges, one and three columns."""
    from phongval.fitting.table import unique_rows

    rng = np.random.default_rng(5)
    for keys in (rng.integers(-300, -200, (5000, 2)), rng.integers(-7, 9, (4000, 3)), rng.integers(0, 3, (100, 1))):
        fine, idx = unique_rows(keys)
        want, inv = np.unique(keys, axis=0, return_inverse=True)
        np.testing.assert_array_equal(fine, want)
        np.testing.assert_array_equal(idx, inv.reshape(-1))
