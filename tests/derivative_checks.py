"""Checks of third-derivative bounds shared by the tests of every measurement model."""

from __future__ import annotations

import numpy as np

from smcmc.kernels.likelihoods import measurement


def directions(n: int) -> np.ndarray:
    """``n`` unit directions over a half circle (``u`` and ``-u`` give opposite signs only)."""
    a = np.linspace(0.0, np.pi, n, endpoint=False)
    return np.column_stack([np.cos(a), np.sin(a)])


def cubic(tensors: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``|T_i[u, u, u]|`` for every tensor and direction: (M, n_directions)."""
    return np.abs(np.einsum("iabc,ka,kb,kc->ik", tensors, u, u, u, optimize=True))


def point_bounds_within_the_ball(model, rec, pts, z, e, radius: float, lam_max: float):
    """The per-point bounds ``T_i`` of the model's ``point_bound`` (:mod:`smcmc.kernels.
    measurement`) valid within ``radius`` of ``e``, after asserting that they cover the third
    derivatives at 25 seeded positions inside the ball. The whitened distance ``d_i`` of ``e``
    and the ball's whitened radius ``radius sqrt(lam_max)`` are what the fast sampler's strata
    give it."""
    p00, p01, p11 = measurement.precision(rec)
    rho, scale = radius * np.sqrt(lam_max), lam_max**1.5
    dx, dy = z[:, 0] - e[0], z[:, 1] - e[1]
    d = np.sqrt(p00 * dx * dx + 2.0 * p01 * dx * dy + p11 * dy * dy)
    tb = np.array([measurement.point_bound(rec, pts[i], d[i], rho, scale) for i in range(len(z))])
    rng = np.random.default_rng(2)
    u = directions(60)
    for _ in range(25):
        ang, rad = rng.uniform(0, 2 * np.pi), radius * np.sqrt(rng.uniform())
        xi = e + rad * np.array([np.cos(ang), np.sin(ang)])
        assert np.all(cubic(model.third_derivatives(z, xi), u).max(axis=1) <= tb)
    return tb
