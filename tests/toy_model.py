"""A toy measurement model, written as a contributor writes a new one: a record, the eight
functions of :mod:`smcmc.kernels.likelihoods.measurement`, a Python object, and their registration.

Every term is doubled (each point counted twice). It is imported only by the subprocess of
``tests/kernels/test_measurement.py``, which gives it its own numba cache.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

from numba import njit

from smcmc.kernels.likelihoods import measurement
from smcmc.kernels.likelihoods import uniform as lk
from smcmc.models import PoissonClutterLikelihood, register_measurement_model


class Doubled(NamedTuple):
    """The uniform model's constants; the terms are doubled."""

    p00: float
    p01: float
    p11: float
    log_a: float
    c: float
    log_c: float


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


@njit(cache=True)
def loglik_sum(rec, zx, zy, px, py):
    return 2.0 * lk.loglik_sum(rec, zx, zy, px, py)


@njit(cache=True)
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


@register_measurement_model
@dataclass(frozen=True, eq=False)
class DoubledLikelihood(PoissonClutterLikelihood):
    """The Python object: the uniform model's record and bounds, doubled."""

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


measurement.register(Doubled, sys.modules[__name__])
