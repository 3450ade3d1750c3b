"""Calibration metrics (src/smcmc/metrics/accuracy.py: nees, position_coverage, lost_track).

Two layers. On synthetic Gaussian draws whose covariance is exact, the metrics must say
"calibrated" within a Monte Carlo bound, and the same check must reject an overconfident
estimator (covariance shrunk 4x): the negative control that shows the check has power. End to
end, the standard sampler on small cluttered scenarios passes the same kind of check, and its
own result with the covariances divided by 9 fails it.

Every tolerance is a Monte Carlo bound with its origin beside it; the seeds are fixed, so the
outcome is deterministic, and the bounds say how unlikely a failure of a correct
implementation would be on a fresh seed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from smcmc import ScenarioConfig, lost_track, nees, position_coverage, simulate, track

LEVELS = (0.5, 0.9)
#: z for the draw-level checks: P(|Z| > 4) = 6.3e-5 for one normal statistic, so the handful
#: of statistics below fail by chance with probability < 1e-3 together (union bound).
Z_DRAWS = 4.0
#: Bound for the run-level checks, |mean - expected| <= 3 se with se = sd(ddof=1)/sqrt(R) over
#: R = 16 independent runs: the statistic is t with 15 degrees of freedom, P(|t_15| > 3) = 0.009.
T_RUNS = 3.0


def _random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` random 4x4 covariances with correlations and scales from 0.1 to 10."""
    a = rng.standard_normal((n, 4, 4))
    scale = np.exp(rng.uniform(np.log(0.1), np.log(10.0), (n, 4)))
    c = a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(4)
    return c * scale[:, :, None] * scale[:, None, :]


def _gaussian_problem(n: int = 4000, seed: int = 2015):
    """Means, exact covariances and truths drawn from N(mean, covariance)."""
    rng = np.random.default_rng(seed)
    cov = _random_spd(rng, n)
    mean = rng.normal(0.0, 5.0, (n, 4))
    truth = mean + np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.standard_normal((n, 4)))
    return mean, cov, truth


def _draws_calibrated(mean, cov, truth) -> bool:
    """Independent draws: mean NEES within 4 +- Z sqrt(8/n) (chi^2_4 has variance 8; CLT) and
    coverage at each level within level +- Z sqrt(level (1 - level) / n) (binomial; CLT)."""
    e = nees(mean, cov, truth)
    n = e.size
    ok = abs(e.mean() - 4.0) <= Z_DRAWS * math.sqrt(8.0 / n)
    covered = position_coverage(mean, cov, truth, LEVELS)
    for level, c in zip(LEVELS, covered, strict=True):
        ok &= abs(c.mean() - level) <= Z_DRAWS * math.sqrt(level * (1.0 - level) / n)
    return bool(ok)


# --- the metrics on synthetic Gaussian data --------------------------------------------------


def test_exact_gaussian_draws_are_calibrated():
    mean, cov, truth = _gaussian_problem()
    assert _draws_calibrated(mean, cov, truth)
    # Beyond the mean: NEES of exact Gaussian draws is chi^2_4, whose variance is 8. The sample
    # variance of n draws has sd sqrt((mu4 - sigma^4) / n), mu4 = 12 k (k + 4) = 384 for k = 4:
    # sqrt(320 / 4000) = 0.28, and the bound is Z_DRAWS of those.
    sd = math.sqrt((384.0 - 64.0) / mean.shape[0])
    assert np.var(nees(mean, cov, truth), ddof=1) == pytest.approx(8.0, abs=Z_DRAWS * sd)


def test_overconfident_estimator_is_rejected():
    """Covariance shrunk 4x: NEES 16 and coverage chi2_2.cdf(q / 4), far outside the bounds."""
    mean, cov, truth = _gaussian_problem()
    assert not _draws_calibrated(mean, cov / 4.0, truth)
    e = nees(mean, cov / 4.0, truth)
    assert e.mean() == pytest.approx(16.0, abs=Z_DRAWS * 4.0 * math.sqrt(8.0 / e.size))
    covered = position_coverage(mean, cov / 4.0, truth, LEVELS)
    for level, c in zip(LEVELS, covered, strict=True):
        want = chi2(2).cdf(chi2(2).ppf(level) / 4.0)
        assert c.mean() == pytest.approx(want, abs=Z_DRAWS * math.sqrt(want * (1 - want) / c.size))
    # An underconfident one (4x too wide) fails too, in the other direction.
    assert not _draws_calibrated(mean, cov * 4.0, truth)
    assert nees(mean, cov * 4.0, truth).mean() < 4.0


def test_nees_and_coverage_by_hand():
    mean = np.zeros((1, 4))
    cov = np.diag([4.0, 1.0, 0.25, 1.0])[None]
    truth = np.array([[2.0, 1.0, 0.5, -1.0]])  # one sd in every component
    np.testing.assert_allclose(nees(mean, cov, truth), [4.0])
    # Position part: d^2 = 2, between chi2_2 quantiles 0.5 (1.386) and 0.9 (4.605).
    np.testing.assert_array_equal(position_coverage(mean, cov, truth), [[False], [True]])
    np.testing.assert_array_equal(position_coverage(mean, cov, truth, levels=0.7), [[True]])
    # Correlated covariance against the explicit formula.
    rng = np.random.default_rng(3)
    c = _random_spd(rng, 5)
    m, x = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))
    want = [(x[i] - m[i]) @ np.linalg.inv(c[i]) @ (x[i] - m[i]) for i in range(5)]
    np.testing.assert_allclose(nees(m, c, x), want, rtol=1e-10)


def test_leading_run_axes():
    mean, cov, truth = _gaussian_problem(n=24)
    runs = (mean.reshape(3, 8, 4), cov.reshape(3, 8, 4, 4), truth.reshape(3, 8, 4))
    np.testing.assert_array_equal(nees(*runs), nees(mean, cov, truth).reshape(3, 8))
    assert position_coverage(*runs).shape == (2, 3, 8)
    assert lost_track(runs[0], runs[2], np.eye(2)).shape == (3,)


def test_singular_covariance_gives_nan_nees_and_no_coverage():
    """A chain that never moved has a zero sample covariance: the most overconfident posterior
    there is, so NEES is nan (not the pseudo-inverse's 0) and no ellipse covers the truth."""
    mean = np.zeros((3, 4))
    truth = np.full((3, 4), 0.1)
    cov = np.stack([np.zeros((4, 4)), np.diag([1.0, 1.0, 1.0, 0.0]), np.eye(4)])
    e = nees(mean, cov, truth)
    assert np.isnan(e[0]) and np.isnan(e[1]) and e[2] == pytest.approx(0.04)
    covered = position_coverage(mean, cov, truth)
    np.testing.assert_array_equal(covered[:, 0], [False, False])
    np.testing.assert_array_equal(covered[:, 1:], True)  # position block of cov[1] is fine


def test_lost_track_definition():
    truth = np.zeros((6, 4))
    est = np.zeros((6, 4))
    sigma = np.diag([4.0, 1.0])  # largest sd 2: threshold 5 * 2 = 10
    est[1, 0] = 50.0  # before scan index 3: still converging, not counted
    assert lost_track(est, truth, sigma) is False
    est[3, :2] = [6.0, 7.9]  # |error| = 9.91 < 10
    assert lost_track(est, truth, sigma) is False
    est[5, 1] = 10.01
    assert lost_track(est, truth, sigma) is True
    assert lost_track(est, truth, sigma, multiple=6.0) is False
    assert lost_track(est, truth, sigma, skip=0, multiple=6.0) is True  # scan 1 now counts
    assert lost_track(est, truth, sigma, skip=10) is False  # no scan checked
    assert lost_track(est[:, :2], truth[:, :2], sigma) is True  # positions only


@pytest.mark.parametrize(
    ("call", "needle"),
    [
        (lambda m, c, x: nees(m[:, :3], c, x), "estimates"),
        (lambda m, c, x: nees(m, c, x[:-1]), "truth"),
        (lambda m, c, x: nees(m, c[:, :2, :2], x), "covariances"),
        (lambda m, c, x: nees(m, np.full_like(c, np.nan), x), "covariances"),
        (lambda m, c, x: nees(m, c, np.full_like(x, np.inf)), "truth"),
        (lambda m, c, x: position_coverage(m, c, x, levels=(0.5, 1.0)), "levels"),
        (lambda m, c, x: position_coverage(m, c, x, levels=()), "levels"),
        (lambda m, c, x: lost_track(m, x, np.eye(3)), "meas_cov"),
        (lambda m, c, x: lost_track(m, x, -np.eye(2)), "meas_cov"),
        (lambda m, c, x: lost_track(m, x, np.eye(2), multiple=0.0), "multiple"),
        (lambda m, c, x: lost_track(m, x, np.eye(2), skip=-1), "skip"),
        (lambda m, c, x: lost_track(m, x[:, :2], np.eye(2)), "truth"),
    ],
)
def test_bad_input_names_the_parameter(call, needle):
    mean, cov, truth = _gaussian_problem(n=5)
    with pytest.raises(ValueError, match=needle):
        call(mean, cov, truth)


# --- end to end: the standard sampler ----------------------------------------------------------

#: Runs per cell (R in T_RUNS's bound).
RUNS = 16
#: N of the end-to-end check. At the paper's N = 500 the standard sampler's joint draws are
#: accepted ~10 % of the time in these scenes, so its sample covariance rests on ~20 effective
#: samples, and the inverse of such an estimate is biased up (an inverse-Wishart mean is
#: n / (n - p - 1) times the truth): NEES ~7, 2-D position ~2.8 instead of 2. At N = 4000 that
#: bias is below the run-level noise (measured: NEES 4.16 +- 0.29 and 4.26 +- 0.33).
N_ITER = 4000


def _runs_calibrated(e_runs: np.ndarray, cov_runs: np.ndarray) -> bool:
    """Run-level check (runs are independent; scans within a run are not): the mean over runs
    of each run's mean NEES within 4 +- T_RUNS se, and of each run's coverage within
    level +- T_RUNS se, se = sd(ddof=1) / sqrt(R) over runs."""
    r = e_runs.size

    def close(x: np.ndarray, want: float) -> bool:
        return abs(x.mean() - want) <= T_RUNS * x.std(ddof=1) / math.sqrt(r)

    return close(e_runs, 4.0) and all(
        close(cov_runs[:, j], level) for j, level in enumerate(LEVELS)
    )


@pytest.fixture(scope="module", params=[20.0, 100.0], ids=["target=20", "target=100"])
def standard_runs(request):
    """RUNS standard-sampler results on lambda_X = 20 or 100, lambda_C = 200, 10 scans."""
    config = ScenarioConfig(n_steps=10, lambda_target=request.param, lambda_clutter=200.0)
    out = []
    for r in range(RUNS):
        scenario = simulate(config, seed=1000 + r)
        res = track(scenario, method="standard", seed=r, n_iter=N_ITER, n_burn=N_ITER // 4)
        out.append((res.estimates, res.covariances, scenario.truth))
    return out


def _run_metrics(runs, shrink: float = 1.0):
    e = np.array([nees(m, c / shrink, x).mean() for m, c, x in runs])
    cov = np.array([position_coverage(m, c / shrink, x, LEVELS).mean(axis=1) for m, c, x in runs])
    return e, cov


def test_standard_sampler_is_calibrated(standard_runs):
    e, cov = _run_metrics(standard_runs)
    assert _runs_calibrated(e, cov), (e.mean(), cov.mean(axis=0))
    assert not any(lost_track(m, x, np.eye(2)) for m, _, x in standard_runs)


def test_overconfident_sampler_fails_the_same_check(standard_runs):
    """The standard sampler's own estimates with covariances divided by 9 (ellipses 3x too
    small): NEES ~36, 90 % coverage ~chi2_2.cdf(4.6 / 9) = 0.23."""
    e, cov = _run_metrics(standard_runs, shrink=9.0)
    assert not _runs_calibrated(e, cov)
    assert e.mean() > 20.0 and cov[:, 1].mean() < 0.5


# --- end to end: the fast default at the paper's N ----------------------------------------------

#: The paper's N and N_burn: the guided joint draw mixes in a few iterations, so the default
#: must be calibrated there, not only at N_ITER.
PAPER_N, PAPER_BURN = 500, 125


@pytest.fixture(scope="module", params=[20.0, 100.0], ids=["target=20", "target=100"])
def fast_runs(request):
    """RUNS results of the fast default and of the fast sampler with the paper's joint draw
    (``draw="prior"``), at the paper's N, on the scenes of :func:`standard_runs`."""
    config = ScenarioConfig(n_steps=10, lambda_target=request.param, lambda_clutter=200.0)
    out: dict[str, list] = {"guided": [], "prior": []}
    for r in range(RUNS):
        scenario = simulate(config, seed=1000 + r)
        for draw in out:
            res = track(scenario, method="subsampled", seed=r, n_iter=PAPER_N,
                        n_burn=PAPER_BURN, draw=draw)
            out[draw].append((res.estimates, res.covariances, scenario.truth))
    return out


def test_the_fast_default_is_calibrated_at_the_papers_n(fast_runs):
    e, cov = _run_metrics(fast_runs["guided"])
    assert _runs_calibrated(e, cov), (e.mean(), cov.mean(axis=0))
    assert not any(lost_track(m, x, np.eye(2)) for m, _, x in fast_runs["guided"])


def test_the_papers_joint_draw_at_the_papers_n_fails_the_same_check(fast_runs):
    """The negative control: the same sampler with the paper's joint draw keeps a few dozen
    effective samples of 375 (its ancestor hardly changes), and its covariances are too small
    (NEES ~6-7 on these scenes)."""
    e, cov = _run_metrics(fast_runs["prior"])
    assert not _runs_calibrated(e, cov)
    assert e.mean() > 5.0
