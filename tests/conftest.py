"""Shared small fixtures for the core test battery.

Everything here is cheap to build (a few milliseconds) and session-scoped where it is
immutable, so that the expensive part of the battery is only the filter runs themselves.
"""

from __future__ import annotations

import numpy as np
import pytest

from smcmc import (
    ConstantVelocity,
    PoissonClutterLikelihood,
    ScenarioConfig,
    TrackingModel,
    simulate,
)

#: Measurement covariances Sigma exercised by the model tests: isotropic, isotropic but small,
#: anisotropic (axis-aligned) and correlated.
MEAS_COVS = {
    "identity": np.eye(2),
    "small_iso": 0.25 * np.eye(2),
    "anisotropic": np.diag([4.0, 0.3]),
    "correlated": np.array([[2.0, 0.6], [0.6, 0.5]]),
}

#: (lambda_target, lambda_clutter, clutter_area): the paper's rates, no clutter at all, clutter
#: much denser than the target peak (w(0) << 1) and a very bright target in sparse clutter.
RATES = {
    "paper": (500.0, 2000.0, 4.0e4),
    "no_clutter": (20.0, 0.0, 4.0e4),
    "heavy_clutter": (5.0, 5000.0, 100.0),
    "sparse_clutter": (1.0e4, 1.0, 4.0e4),
}


@pytest.fixture(params=sorted(MEAS_COVS), scope="session")
def meas_cov(request) -> np.ndarray:
    """Each measurement covariance of :data:`MEAS_COVS` in turn."""
    return MEAS_COVS[request.param]


@pytest.fixture(params=sorted(RATES), scope="session")
def rates(request) -> tuple[float, float, float]:
    """Each rate setting of :data:`RATES` in turn."""
    return RATES[request.param]


@pytest.fixture(scope="session")
def likelihood(meas_cov, rates) -> PoissonClutterLikelihood:
    """The likelihood for every (meas_cov, rates) combination: 16 models."""
    lam_x, lam_c, area = rates
    return PoissonClutterLikelihood(lam_x, lam_c, area, meas_cov)


@pytest.fixture(scope="session")
def model(likelihood) -> TrackingModel:
    return TrackingModel(ConstantVelocity(), likelihood)


@pytest.fixture
def rng() -> np.random.Generator:
    """A fixed-seed generator for test data (fresh per test, so tests do not interact)."""
    return np.random.default_rng(20150706)


@pytest.fixture(scope="session")
def small_config() -> ScenarioConfig:
    """A cheap cluttered scenario: 6 scans of about 40 target + 160 clutter points."""
    return ScenarioConfig(n_steps=6, lambda_target=40.0, lambda_clutter=160.0)


@pytest.fixture(scope="session")
def small_scenario(small_config):
    return simulate(small_config, seed=7)


@pytest.fixture(scope="session")
def clutter_free_config() -> ScenarioConfig:
    """No clutter and 20 target points per scan: the Kalman filter is the exact posterior."""
    return ScenarioConfig(lambda_clutter=0.0, lambda_target=20.0)


@pytest.fixture(scope="session")
def clutter_free_scenario(clutter_free_config):
    """The seed-11 scenario on which the MCMC-vs-Kalman tolerances were measured."""
    return simulate(clutter_free_config, seed=11)
