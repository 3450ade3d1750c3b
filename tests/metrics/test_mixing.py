"""The effective sample size (``smcmc.metrics.mixing``) against chains of known ESS."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import smcmc
from smcmc.metrics.mixing import chain_mixing, effective_sample_size

N_CHAINS, N = 200, 4000


def _ar1(phi: float, seed: int) -> np.ndarray:
    """``N_CHAINS`` stationary AR(1) chains ``x_t = phi x_{t-1} + e_t`` of ``N`` draws."""
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((N_CHAINS, N + 500))
    return lfilter([1.0], [1.0, -phi], e, axis=1)[:, 500:]  # 500 draws of burn-in: phi^500 ~ 0


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9, -0.5])
def test_the_ess_of_ar1_chains_is_their_known_ess(phi):
    """An AR(1) chain has tau = (1 + phi) / (1 - phi). Over 200 chains the mean estimate's
    Monte Carlo error is under 1 % of the truth (its sd over chains is 5-16 % of it); Geyer's
    truncation biases it by about 2 % at N = 4000 (measured: -2.0 % for phi = 0, +2.5 % for
    phi = 0.9): a tolerance of 5 %."""
    true = N * (1.0 - phi) / (1.0 + phi)
    est = effective_sample_size(_ar1(phi, seed=int(1000 * (phi + 1))))
    assert est.shape == (N_CHAINS,)
    assert abs(est.mean() / true - 1.0) < 0.05


def test_a_chain_that_repeats_each_draw_r_times_has_about_n_over_r():
    """Independent draws each held for r = 5 iterations (a chain that rejects four moves in
    five): tau = r exactly in the limit; 5 % as above."""
    rng = np.random.default_rng(3)
    chains = np.repeat(rng.standard_normal((N_CHAINS, N // 5)), 5, axis=1)
    assert abs(effective_sample_size(chains).mean() / (N / 5) - 1.0) < 0.05


def test_a_constant_chain_has_one_effective_sample_and_the_cap_holds():
    assert effective_sample_size(np.full(50, 2.5)) == 1.0
    # Perfectly antithetic: tau -> 0; the estimate stops at n log10 n.
    alt = np.tile([1.0, -1.0], 50)
    assert effective_sample_size(alt) == pytest.approx(100 * np.log10(100))


def test_chain_mixing_takes_the_worse_axis_per_target():
    rng = np.random.default_rng(4)
    kept = rng.standard_normal((400, 2, 4))
    kept[:, 1, 0] = np.repeat(rng.standard_normal(40), 10)  # target 1's x: ~40 draws
    out = chain_mixing(kept)
    assert out["ess_position"].shape == (2,) and out["ess_velocity"].shape == (2,)
    assert out["ess_position"][1] < 80 < out["ess_position"][0]
    assert np.all(out["ess_velocity"] > 200)


@pytest.mark.parametrize(("chains", "fragment"), [
    (np.zeros(3), "at least 4 draws"),
    (np.array([0.0, 1.0, np.nan, 2.0, 3.0]), "finite"),
])
def test_bad_chains_are_refused(chains, fragment):
    with pytest.raises(ValueError, match=fragment):
        effective_sample_size(chains)


# --- in the results --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_scene():
    return smcmc.simulate(smcmc.ScenarioConfig(n_steps=4, lambda_target=50.0,
                                               lambda_clutter=200.0), seed=6)


@pytest.mark.parametrize(("method", "opts"), [
    ("standard", {}), ("delayed", {}), ("subsampled", {}), ("subsampled", {"variant": "paper"}),
])
def test_every_chain_reports_its_mixing(small_scene, method, opts):
    res = smcmc.track(small_scene, method=method, seed=1, n_iter=120, n_burn=20, **opts)
    mix = res.diagnostics["mixing"]
    assert mix["kept"] == 100 and set(mix) == {"ess_position", "ess_velocity", "kept"}
    per_scan = res.diagnostics["ess_position_scans"]
    assert per_scan.shape == (4,) and mix["ess_position"] == float(np.median(per_scan))
    # The summary keeps the run's figures, not the per-scan arrays.
    assert res.summary()["mixing"] == mix and "ess_position_scans" not in res.summary()
    tracker = smcmc.Tracker(small_scene.model, small_scene.prior_mean, small_scene.prior_cov,
                            method=method, seed=1, n_iter=120, n_burn=20, **opts)
    d = tracker.update(small_scene.scans[0]).diagnostics
    assert d["ess_position"] == pytest.approx(per_scan[0]) and 1.0 <= d["ess_velocity"] <= 1000


@pytest.mark.parametrize("method", ["laplace", "bootstrap"])
def test_a_method_without_a_chain_reports_none(small_scene, method):
    res = smcmc.track(small_scene, method=method, seed=1)
    assert "mixing" not in res.diagnostics
