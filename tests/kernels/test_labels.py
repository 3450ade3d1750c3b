"""The label exchange (:mod:`smcmc.kernels.chain.labels`): the labelling drawn from its exact
conditional given the positions, the positions kept, the pairs chosen, and a guide re-weighed
on a slot's new stored particles as if built on them."""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.special import logsumexp

from smcmc.kernels.chain import guided as gd
from smcmc.kernels.chain import labels as lb
from smcmc.kernels.chain.labels import exchange_pairs
from smcmc.kernels.chain.moves import new_walk
from smcmc.models import TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood
from smcmc.tracking.problem import _motion_matrices

MOTION = _motion_matrices(TrackingModel(), 1.0)


def _prev(rng, means, n=60):
    return np.stack([m + rng.standard_normal((n, 4)) * [0.6, 0.6, 0.3, 0.3] for m in means],
                    axis=1)


def _record(lams=(10.0, 10.0)):
    z = np.zeros(3)
    return MultiTargetLikelihood(list(lams)).scan_record(z, z)


def _log_f(prev, t, p):
    """log of target t's predictive density of position at p, up to the shared constant."""
    pred = (prev[:, t] @ MOTION.a.T) @ MOTION.h.T
    y = MOTION.h @ MOTION.chol_q @ MOTION.chol_q.T @ MOTION.h.T
    d = p - pred
    return logsumexp(-0.5 * np.einsum("ja,ab,jb->j", d, np.linalg.inv(y), d))


@njit(cache=True)
def _exchanges(lab, walk, n, rng):
    """``n`` exchanges from one state: how many left the identity labelling, the largest move
    of a position and how many times a slot's column was not its label's."""
    prev0 = lab.prev.copy()
    pos = walk.x[:, :2].copy()
    identity, moved, wrong = 0, 0.0, 0
    for _ in range(n):
        exchange_pairs(lab, 0, walk, MOTION, rng)
        identity += lab.labels[0] == 0
        for s in range(2):
            for d in range(2):
                moved = max(moved, abs(walk.x[s, d] - pos[s, d]))
        for j in range(prev0.shape[0]):
            for r in range(4):
                wrong += lab.prev[j, 0, r] != prev0[j, lab.labels[0], r]
    return identity, moved, wrong


def test_the_labelling_is_drawn_from_its_conditional_given_the_positions():
    rng = np.random.default_rng(4)
    prev = _prev(rng, np.array([[0.0, 0.0, 1.0, 0.0], [0.6, 0.0, 1.0, 0.0]]))
    lab = lb.new_labelled(prev, MOTION, _record(), True)
    assert lab.pairs.tolist() == [[0, 1]]
    walk = new_walk(2)
    walk.x[:] = [[1.2, 0.1, 1.0, 0.0], [1.5, -0.1, 0.9, 0.1]]
    pos = walk.x @ MOTION.h.T
    keep = _log_f(prev, 0, pos[0]) + _log_f(prev, 1, pos[1])
    swap = _log_f(prev, 1, pos[0]) + _log_f(prev, 0, pos[1])
    p_identity = 1.0 / (1.0 + np.exp(swap - keep))
    n = 20_000
    identity, moved, wrong_columns = _exchanges(lab, walk, n, np.random.default_rng(9))
    # The positions stay (the likelihood is not evaluated), to the rounding of H x, and the
    # slots' columns of the stored particles follow their labels.
    assert moved < 1e-12 and wrong_columns == 0
    se = np.sqrt(p_identity * (1 - p_identity) / n)
    # A Gibbs step draws the labelling afresh each time: the fraction is binomial (4 se).
    assert 0.2 < p_identity < 0.8
    assert abs(identity / n - p_identity) < 4 * se


def test_pairs_need_equal_rates_close_predictions_and_the_product_of_the_marginals():
    rng = np.random.default_rng(1)
    means = np.array([[0.0, 0.0, 1.0, 0.0], [0.6, 0.0, 1.0, 0.0], [40.0, 0.0, 1.0, 0.0]])
    prev = _prev(rng, means)
    assert lb.label_pairs(prev, MOTION, _record((10.0, 10.0, 10.0)), True).tolist() == [[0, 1]]
    assert lb.label_pairs(prev, MOTION, _record((10.0, 12.0, 10.0)), True).shape == (0, 2)
    assert lb.label_pairs(prev, MOTION, _record((10.0, 10.0, 10.0)), False).shape == (0, 2)
    assert lb.label_pairs(prev[:, :1], MOTION, _record((10.0,)), True).shape == (0, 2)


def test_a_reweighed_guide_is_the_guide_built_on_the_new_particles():
    rng = np.random.default_rng(2)
    prev = _prev(rng, np.array([[0.0, 0.0, 1.0, 0.0], [0.6, 0.0, 1.0, 0.0]]))
    pos = np.array([[1.0, 0.1], [1.6, -0.1]])
    g = np.array([[0.3, -0.2], [0.1, 0.4]])
    hess = -np.diag([40.0, 50.0, 45.0, 35.0])
    guide = gd.build_guide(prev, MOTION, pos, g, hess, np.zeros(2, dtype=np.int64))
    swapped = np.ascontiguousarray(prev[:, ::-1])
    want = gd.build_guide(swapped, MOTION, pos, g, hess, np.zeros(2, dtype=np.int64))
    for t in range(2):
        gd.reweigh(guide, swapped, MOTION, t)
    np.testing.assert_allclose(guide.cdf, want.cdf, rtol=1e-12)
    np.testing.assert_allclose(guide.log_norm, want.log_norm, rtol=1e-12)
