"""Shared small fixtures for the core test battery.

Everything here is cheap to build (a few milliseconds) and session-scoped where it is
immutable, so that the expensive part of the battery is only the filter runs themselves.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Where the test workers keep their numba caches, one folder each (``make clean-cache``
#: empties it, as it does the cache beside the sources).
NUMBA_TEST_CACHE = Path(__file__).resolve().parents[1] / "build" / "numba-cache"

# Under pytest-xdist each worker, and every process it starts, compiles into a numba cache of
# its own. numba reads a function's cache index, adds an entry and writes it back without a
# lock: two processes saving two signatures of one kernel at once can leave an index entry
# that names the other's data file (numba issue 4807), which the next process loads as the
# wrong compiled function. numba reads its environment when first imported, which pytest did
# for the warning filter of pyproject.toml: read again here, before any kernel is defined.
if _worker := os.environ.get("PYTEST_XDIST_WORKER"):
    import numba.core.config

    os.environ["NUMBA_CACHE_DIR"] = str(
        Path(os.environ.get("NUMBA_CACHE_DIR") or NUMBA_TEST_CACHE) / _worker
    )
    numba.core.config.reload_config()
    # One worker a core: a worker's OpenMP threads (scikit-learn's k-means) would only contend
    # with the other worker, and OpenMP's waits spin: k-means took three times as long on a busy
    # machine.
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from smcmc import (  # noqa: E402
    ConstantVelocity,
    PoissonClutterLikelihood,
    ScenarioConfig,
    TrackingModel,
    simulate,
    track,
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


#: The paired comparisons' scenarios: seeds 100-109 of the paper's default scene, sampler
#: seeds 0-9.
TEN_SEEDS = range(10)


@pytest.fixture(scope="session")
def ten_seed_scenarios() -> list:
    """The paper's default scene on scenario seeds 100 + s, s in :data:`TEN_SEEDS`."""
    return [simulate(ScenarioConfig(), seed=100 + s) for s in TEN_SEEDS]


@pytest.fixture(scope="session")
def ten_seed_standard_rmse(ten_seed_scenarios) -> list[float]:
    """The standard sampler's mean RMSE on each of :func:`ten_seed_scenarios` with sampler seed
    s: the reference of every method compared with it over ten seeds, computed once."""
    return [track(sc, method="standard", seed=s).mean_rmse
            for s, sc in zip(TEN_SEEDS, ten_seed_scenarios, strict=True)]


@pytest.fixture(scope="session")
def numba_test_cache() -> Path:
    """:data:`NUMBA_TEST_CACHE`, for the tests whose processes need a numba cache apart."""
    return NUMBA_TEST_CACHE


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
