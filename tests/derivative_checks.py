"""Checks of third-derivative bounds shared by the tests of every measurement model."""

from __future__ import annotations

import numpy as np

from smcmc.kernels import proxy as kp


def directions(n: int) -> np.ndarray:
    """``n`` unit directions over a half circle (``u`` and ``-u`` give opposite signs only)."""
    a = np.linspace(0.0, np.pi, n, endpoint=False)
    return np.column_stack([np.cos(a), np.sin(a)])


def cubic(tensors: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``|T_i[u, u, u]|`` for every tensor and direction: (M, n_directions)."""
    return np.abs(np.einsum("iabc,ka,kb,kc->ik", tensors, u, u, u, optimize=True))


def point_bounds_within_the_ball(model, rec, pts, z, e, radius: float, lam_max: float):
    """The per-point bounds ``T_i`` of :func:`smcmc.kernels.proxy.point_bounds` at ``e``, after
    asserting that they cover the third derivatives at 25 seeded positions inside the ball."""
    tb = np.empty(len(z))
    kp.point_bounds(rec, pts, e[0], e[1], lam_max, radius, tb)
    rng = np.random.default_rng(2)
    u = directions(60)
    for _ in range(25):
        ang, rad = rng.uniform(0, 2 * np.pi), radius * np.sqrt(rng.uniform())
        xi = e + rad * np.array([np.cos(ang), np.sin(ang)])
        assert np.all(cubic(model.third_derivatives(z, xi), u).max(axis=1) <= tb)
    return tb
