"""The kernels' measurement-model interface (src/smcmc/kernels/measurement.py): registration,
dispatch by record type, and a new model as one module plus its registration."""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
import pytest

import smcmc
from smcmc.kernels import likelihood as lk
from smcmc.kernels import measurement
from smcmc.models import PoissonClutterLikelihood, TrackingModel, register_measurement_model


def test_a_module_missing_a_function_is_refused_by_name():
    module = types.ModuleType("half_a_model")
    for name in measurement.FUNCTIONS[:-1]:
        setattr(module, name, getattr(lk, name))
    with pytest.raises(TypeError, match="does not implement precision"):
        measurement.register(tuple, module)


def test_an_unregistered_record_is_refused_by_name():
    class Stranger(NamedTuple):
        p00: float

    with pytest.raises(TypeError, match="rec: Stranger is not a registered"):
        measurement.loglik_sum(Stranger(1.0), np.zeros(1), np.zeros(1), 0.0, 0.0)


def test_a_measurement_model_of_an_unknown_kind_is_refused_by_name():
    with pytest.raises(ValueError, match="measurement must be one of the registered"):
        TrackingModel(measurement=object())


def test_python_calls_dispatch_to_the_registered_module():
    rec = PoissonClutterLikelihood().kernel_record
    zx, zy = np.array([0.3, 40.0]), np.array([-0.2, 7.0])
    assert measurement.loglik_sum(rec, zx, zy, 0.0, 0.0) == lk.loglik_sum(rec, zx, zy, 0.0, 0.0)
    assert measurement.precision(rec) == (1.0, 0.0, 1.0)


# --- a new model is one module and its registration -------------------------------------------


class Doubled(NamedTuple):
    """A toy model's record: the uniform model's constants, its terms doubled (a likelihood
    raised to the power 2, i.e. every point counted twice)."""

    p00: float
    p01: float
    p11: float
    log_a: float
    c: float
    log_c: float


def _toy_module() -> types.ModuleType:
    """The toy model's kernel module, as a contributor would write it (in a real model, a file)."""
    from numba import njit

    mod = types.ModuleType("toy_doubled")

    @njit(inline="always")
    def log_term(rec, i, dx, dy):
        return 2.0 * lk.log_term(rec, i, dx, dy)

    @njit(inline="always")
    def row_log_term(rec, row, dx, dy):
        return 2.0 * lk.row_log_term(rec, row, dx, dy)

    @njit(inline="always")
    def grad_term(rec, i, dx, dy):
        w, g0, g1 = lk.grad_term(rec, i, dx, dy)
        return w, 2.0 * g0, 2.0 * g1

    @njit
    def loglik_sum(rec, zx, zy, px, py):
        return 2.0 * lk.loglik_sum(rec, zx, zy, px, py)

    @njit
    def pack_points(rec, zx, zy):
        return lk.pack_points(rec, zx, zy)

    @njit(inline="always")
    def expansion_row(rec, row, dx, dy):
        near, li, w, g0, g1, h00, h01, h11 = lk.expansion_row(rec, row, dx, dy)
        return near, 2.0 * li, w, 2.0 * g0, 2.0 * g1, 2.0 * h00, 2.0 * h01, 2.0 * h11

    @njit(inline="always")
    def point_bound(rec, row, d, rho, scale):
        return 2.0 * lk.point_bound(rec, row, d, rho, scale)

    @njit(inline="always")
    def precision(rec):
        return lk.precision(rec)

    for f in (log_term, row_log_term, grad_term, loglik_sum, pack_points, expansion_row,
              point_bound, precision):
        setattr(mod, f.py_func.__name__, f)
    return mod


@dataclass(frozen=True, eq=False)
class DoubledLikelihood(PoissonClutterLikelihood):
    """The toy model's Python object: the uniform model's bounds, doubled."""

    @cached_property
    def kernel_record(self) -> Doubled:  # type: ignore[override]
        return Doubled(*super().kernel_record)

    @cached_property
    def hessian_bound(self) -> float:
        return 2.0 * super().hessian_bound

    @cached_property
    def third_derivative_bound(self) -> float:
        return 2.0 * super().third_derivative_bound

    @property
    def term_bounds(self) -> tuple[float, float]:
        lo, hi = super().term_bounds
        return 2.0 * lo, 2.0 * hi


@pytest.fixture(scope="module")
def toy():
    module = _toy_module()
    sys.modules[module.__name__] = module
    measurement.register(Doubled, module)
    register_measurement_model(DoubledLikelihood)
    return DoubledLikelihood(lambda_target=20.0, lambda_clutter=80.0)


def test_a_new_model_reaches_every_kernel_it_is_run_with(toy):
    """Counting every point twice is the same posterior as a scan with every point given twice:
    the standard sampler must see identical log-likelihood ratios, hence identical numbers."""
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=3, lambda_target=20.0,
                                             lambda_clutter=80.0), seed=4)
    model = TrackingModel(motion=sc.model.motion, measurement=toy)
    twice = TrackingModel(motion=sc.model.motion, measurement=PoissonClutterLikelihood(
        lambda_target=20.0, lambda_clutter=80.0))
    z = sc.scans[1]
    pos = sc.truth[1]
    np.testing.assert_array_equal(model.log_terms(z, pos), 2.0 * twice.log_terms(z, pos))
    np.testing.assert_array_equal(model.gradients(z, pos), 2.0 * twice.gradients(z, pos))
    assert model.log_likelihood(z, pos) == 2.0 * twice.log_likelihood(z, pos)
    kw = dict(prior_mean=sc.prior_mean, prior_cov=sc.prior_cov, method="standard", seed=1,
              n_iter=60, n_burn=10)
    a = smcmc.track(scans=sc.scans, model=model, **kw)
    b = smcmc.track(scans=[np.vstack([s, s]) for s in sc.scans], model=twice, **kw)
    # Same seed, same ratios up to the order of the additions: equal to rounding.
    np.testing.assert_allclose(a.estimates, b.estimates, rtol=0, atol=1e-9)
