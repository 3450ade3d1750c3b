"""The guided joint draw (``smcmc.kernels.chain.guided``): its ratio leaves the extended-space
target invariant (enumerated exactly), its guide is the Kalman update it claims, and its draws
follow the proposal whose ratio the kernels decide."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from smcmc.kernels.chain import guided as gd
from smcmc.kernels.chain.moves import Motion, new_walk

EPS = gd.DEFENSIVE


# --- the ratio, on a discretised state space --------------------------------------------------


def _guided_kernel(lik, trans, gfun, eps, correct=True):
    """The transition matrix on ``(j, x)`` of the guided independence sampler on a finite state
    space: ``N`` stored particles ``j``, states ``x``, ``trans[j, x] = p(x | x^j)``, the
    likelihood ``lik[x]`` and the pseudo-measurement's density ``gfun[x]`` (any positive
    function: the product rule's Gaussian identity becomes the definition of the guided
    proposal, ``q_G(j, x) = p(x | x^j) gfun(x) / Z``). ``correct=False`` drops the ``D``
    correction from the ratio: a deliberately wrong kernel."""
    n = trans.shape[0]
    z = float((trans * gfun[None, :]).sum())
    q = (1.0 - eps) * trans * gfun[None, :] / z + eps * trans / n  # q(j, x)
    d = (1.0 - eps) * n * gfun / z + eps  # D(x): q = p(x | x^j) D(x) / N
    w = lik / d if correct else lik  # pi / q up to a constant, a function of x alone
    qf = q.ravel()
    wf = np.repeat(w[None, :], n, axis=0).ravel()
    acc = np.minimum(1.0, wf[None, :] / wf[:, None])  # from state a (row) to b (column)
    kern = qf[None, :] * acc
    kern[np.diag_indices_from(kern)] += 1.0 - kern.sum(axis=1)
    return kern


@pytest.fixture(scope="module")
def discrete():
    """4 stored particles and 7 states, random positive numbers: the transition ``p(x | x^j)``,
    the likelihood, the pseudo-measurement's density and the target ``pi(j, x) ∝ L(x) p(x |
    x^j)`` (flattened)."""
    rng = np.random.default_rng(5)
    n, m = 4, 7
    trans = rng.random((n, m)) + 0.05
    trans /= trans.sum(axis=1, keepdims=True)
    lik, gfun = rng.random(m) + 0.01, rng.random(m) + 0.01
    pi = (lik[None, :] * trans).ravel()
    return trans, lik, gfun, pi / pi.sum()


@pytest.mark.parametrize("eps", [EPS, 0.0, 1.0])
def test_the_guided_ratio_leaves_the_extended_target_invariant(discrete, eps):
    """``pi K = pi`` to rounding, whatever the defensive share (0: the guided proposal alone,
    1: the paper's joint draw)."""
    trans, lik, gfun, pi = discrete
    kern = _guided_kernel(lik, trans, gfun, eps)
    assert np.allclose(kern.sum(axis=1), 1.0) and kern.min() >= 0.0
    assert np.abs(pi @ kern - pi).max() < 1e-14


def test_a_ratio_without_the_correction_does_not(discrete):
    """The negative control: the same proposal decided on the likelihood ratio alone moves
    ``pi`` (by far more than rounding)."""
    trans, lik, gfun, pi = discrete
    kern = _guided_kernel(lik, trans, gfun, EPS, correct=False)
    assert np.abs(pi @ kern - pi).max() > 1e-3


# --- the guide: the Kalman update of each stored particle by the pseudo-measurement -----------


def _motion(dt: float = 1.0, sigma: float = 0.5) -> Motion:
    a = np.eye(4)
    a[0, 2] = a[1, 3] = dt
    i2 = np.eye(2)
    q = sigma**2 * np.block([[dt**3 / 3 * i2, dt**2 / 2 * i2], [dt**2 / 2 * i2, dt * i2]])
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    return Motion(a, np.linalg.cholesky(q), np.linalg.inv(q), h)


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(11)
    motion = _motion()
    prev = np.empty((300, 2, 4))
    spread = rng.normal(scale=[0.2, 0.2, 0.3, 0.3], size=(300, 4))
    prev[:, 0] = np.array([0.0, 0.0, 1.0, 0.5]) + spread
    prev[:, 1] = np.array([30.0, -5.0, -1.0, 0.0]) + rng.normal(scale=0.3, size=(300, 4))
    pos = np.array([[1.1, 0.4], [29.2, -5.1]])
    g = np.array([[3.0, -2.0], [0.5, 0.1]])
    hess = np.zeros((4, 4))
    hess[0:2, 0:2] = [[-40.0, 5.0], [5.0, -25.0]]
    hess[2:4, 2:4] = [[-30.0, 0.0], [0.0, -30.0]]
    return prev, motion, pos, g, hess


def test_the_guide_is_the_kalman_update_by_the_pseudo_measurement(scene):
    prev, motion, pos, g, hess = scene
    guide = gd.build_guide(prev, motion, pos, g, hess, np.zeros(2, dtype=np.int64))
    assert guide.active.all()
    q = motion.chol_q @ motion.chol_q.T
    h = motion.h
    for t in range(2):
        s = np.linalg.inv(-hess[2 * t : 2 * t + 2, 2 * t : 2 * t + 2])
        m = pos[t] + s @ g[t]  # the maximiser of the quadratic: the pseudo-measurement
        np.testing.assert_allclose(guide.m[t], m, rtol=1e-12)
        sy = h @ q @ h.T + s
        gain = q @ h.T @ np.linalg.inv(sy)
        np.testing.assert_allclose(guide.gain[t], gain, rtol=1e-12)
        p = q - gain @ h @ q
        np.testing.assert_allclose(guide.chol_p[t] @ guide.chol_p[t].T, p, atol=1e-14)
        pred = prev[:, t] @ motion.a.T
        dens = stats.multivariate_normal(mean=np.zeros(2), cov=sy).pdf(m - pred @ h.T)
        np.testing.assert_allclose(np.diff(guide.cdf[t], prepend=0.0), dens / dens.sum(),
                                   rtol=1e-9, atol=1e-15)
        # log D at a position: log((1 - eps) N N(m; p, S) / Z + eps), Z = sum of the dens.
        p_at = pos[t] + [0.05, -0.02]
        want = math.log((1 - EPS) * len(prev) * stats.multivariate_normal(p_at, s).pdf(m)
                        / dens.sum() + EPS)
        assert gd.log_defensive(guide, t, *p_at) == pytest.approx(want, rel=1e-10)


def test_a_guarded_or_non_concave_target_gets_no_guide(scene):
    prev, motion, pos, g, hess = scene
    guide = gd.build_guide(prev, motion, pos, g, hess, np.array([0, 3]))
    assert list(guide.active) == [True, False]
    flat = hess.copy()
    flat[0, 0] = 1.0  # not concave along x
    assert list(gd.build_guide(prev, motion, pos, g, flat, np.zeros(2, dtype=np.int64)).active) \
        == [False, True]


def test_draws_follow_the_mixture_and_thresholds_carry_log_d(scene):
    """20,000 draws of target 0: their mean is the mixture's, ``(1 - eps) E_G + eps E_prior``
    (4 standard errors), and every threshold is ``log u + log D(x*) - log D(x)``."""
    prev, motion, pos, g, hess = scene
    guide = gd.build_guide(prev, motion, pos, g, hess, np.zeros(2, dtype=np.int64))
    walk = new_walk(2)
    walk.x[:] = prev[0] @ motion.a.T
    walk.xs[:] = walk.x
    rng = np.random.default_rng(2)
    n = 20_000
    draws = np.empty((n, 4))
    resid = np.empty(n)
    for i in range(n):
        thr = gd.propose_guided(guide, 0, prev, motion, walk, rng)
        draws[i] = walk.xs[0]
        resid[i] = thr - gd.log_defensive(guide, 0, *walk.xs[0, :2]) + gd.log_defensive(
            guide, 0, *walk.x[0, :2])
    pred = prev[:, 0] @ motion.a.T
    w = np.diff(guide.cdf[0], prepend=0.0)
    mu = pred + (guide.m[0] - pred[:, :2]) @ guide.gain[0].T
    want = (1 - EPS) * (w @ mu) + EPS * pred.mean(axis=0)
    se = draws.std(axis=0) / math.sqrt(n)
    assert np.all(np.abs(draws.mean(axis=0) - want) < 4 * se)
    # What is left of the threshold is log u: uniform on (-inf, 0], so u = e^resid ~ U(0, 1).
    assert stats.kstest(np.exp(resid), "uniform").pvalue > 1e-3


def test_the_all_target_guide_weighs_each_particle_by_every_target(scene):
    """The joint draw's ancestor weights are the product of the targets' (normalised), and its
    log D is the product's mixture with the defensive share."""
    prev, motion, pos, g, hess = scene
    guide = gd.build_guide(prev, motion, pos, g, hess, np.zeros(2, dtype=np.int64))
    w = [np.diff(guide.cdf[t], prepend=0.0) for t in range(2)]
    prod = w[0] * w[1]
    np.testing.assert_allclose(np.diff(guide.joint_cdf, prepend=0.0), prod / prod.sum(),
                               rtol=1e-9, atol=1e-15)
    x = np.zeros((2, 4))
    x[:, :2] = pos + np.array([[0.02, 0.01], [-0.03, 0.0]])
    log_g = [guide.log_norm[t] - 0.5 * (guide.m[t] - x[t, :2]) @ np.array(
        [[guide.s_prec[t, 0], guide.s_prec[t, 1]], [guide.s_prec[t, 1], guide.s_prec[t, 2]]]
    ) @ (guide.m[t] - x[t, :2]) for t in range(2)]
    # N/Z of the product: exp(sum log_norm) carries prod_t (N / Z_t); correct it to N / Z.
    n = len(prev)
    z_ratio = math.log(np.mean(np.exp(np.log(w[0] * n) + np.log(w[1] * n))))
    want = math.log((1 - EPS) * math.exp(sum(log_g) - z_ratio) + EPS)
    assert gd.log_defensive_joint(guide, motion.h, x) == pytest.approx(want, rel=1e-9)


def test_joint_draws_share_one_ancestor_and_carry_log_d(scene):
    prev, motion, pos, g, hess = scene
    guide = gd.build_guide(prev, motion, pos, g, hess, np.zeros(2, dtype=np.int64))
    walk = new_walk(2)
    walk.x[:] = prev[0] @ motion.a.T
    rng = np.random.default_rng(8)
    resid = []
    for _ in range(2000):
        thr = gd.propose_guided_joint(guide, prev, motion, walk, rng)
        j = np.flatnonzero((prev[:, 0] == walk.xprev_s[0]).all(axis=1))
        assert j.size == 1 and np.array_equal(prev[j[0], 1], walk.xprev_s[1])
        resid.append(thr - gd.log_defensive_joint(guide, motion.h, walk.xs)
                     + gd.log_defensive_joint(guide, motion.h, walk.x))
    assert stats.kstest(np.exp(resid), "uniform").pvalue > 1e-3
