"""The superposition likelihood of several targets (src/smcmc/models/superposition_terms.py):
terms and derivatives against the one-target model and finite differences, cross blocks, and the
bounds of a one-target move."""

from __future__ import annotations

import numpy as np
import pytest

from smcmc.kernels.likelihoods import terms as kterms
from smcmc.kernels.likelihoods.clutter_map import MappedClutter, log_of_each
from smcmc.models import PoissonClutterLikelihood, TrackingModel
from smcmc.models.superposition_terms import one_target_bounds, superposition_terms

COVS = np.array([[[1.0, 0.3], [0.3, 0.6]], [[0.5, 0.0], [0.0, 2.0]], [[1.5, -0.4], [-0.4, 0.8]]])
LAMS = np.array([40.0, 15.0, 80.0])


def test_one_target_is_the_uniform_model():
    meas = PoissonClutterLikelihood(40.0, 2000.0, 4.0e4, COVS[0])
    model = TrackingModel(measurement=meas)
    rng = np.random.default_rng(1)
    z = rng.normal(0, 3, (400, 2))
    pos = np.array([0.3, -0.2])
    got = superposition_terms(z, pos[None], 40.0, COVS[0], meas.clutter_density)
    # Same formula, computed through logsumexp instead of log(a e^-q/2 + c): equal to rounding.
    np.testing.assert_allclose(got.terms, model.log_terms(z, pos), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(got.gradients[:, 0], model.gradients(z, pos), rtol=1e-11,
                               atol=1e-13)
    np.testing.assert_allclose(got.hessians, model.hessians(z, pos), rtol=1e-11, atol=1e-13)


def _overlapping():
    rng = np.random.default_rng(2)
    positions = np.array([[0.0, 0.0], [1.2, 0.4], [-0.5, 1.5]])
    z = np.vstack([rng.normal(0, 1.5, (300, 2)), rng.uniform(-8, 8, (100, 2))])
    clutter = 0.05 * (1.0 + 10.0 * np.exp(-(z**2).sum(axis=1) / 8.0))  # a hot spot, per point
    return z, positions, clutter


def test_gradients_and_every_hessian_block_match_finite_differences():
    """Central differences with step 1e-5 on the summed terms' gradient: truncation O(h^2) and
    rounding O(eps / h) put the error near 1e-9 of the entries' scale."""
    z, positions, clutter = _overlapping()
    base = superposition_terms(z, positions, LAMS, COVS, clutter)
    flat = positions.ravel()
    h = 1e-5

    def total(p):
        return superposition_terms(z, p.reshape(3, 2), LAMS, COVS, clutter).terms.sum()

    def grad(p):
        return superposition_terms(z, p.reshape(3, 2), LAMS, COVS, clutter).gradients.sum(
            axis=0).ravel()

    fd_grad = np.array([(total(flat + h * e) - total(flat - h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(base.gradients.sum(axis=0).ravel(), fd_grad, rtol=1e-7, atol=1e-7)
    fd_hess = np.array([(grad(flat + h * e) - grad(flat - h * e)) / (2 * h) for e in np.eye(6)])
    hess = base.hessians.sum(axis=0)
    scale = np.abs(hess).max()
    np.testing.assert_allclose(hess, fd_hess.T, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(hess, hess.T, rtol=0, atol=1e-12 * scale)
    # The targets overlap here: the cross blocks carry weight.
    assert np.abs(hess[0:2, 2:4]).max() > 1e-2 * scale


def test_cross_blocks_vanish_for_targets_far_apart():
    rng = np.random.default_rng(3)
    positions = np.array([[0.0, 0.0], [40.0, 0.0]])
    z = np.vstack([rng.normal(0, 1, (200, 2)), rng.normal(0, 1, (200, 2)) + np.array([40.0, 0.0])])
    got = superposition_terms(z, positions, LAMS[:2], COVS[:2], 0.05)
    cross = np.abs(got.hessians[:, 0:2, 2:4]).max()
    diag = np.abs(got.hessians[:, 0:2, 0:2]).max()
    assert cross < 1e-12 * diag  # w_it w_is <= e^-(40^2 / 4) for every point, as good as 0


def test_a_one_target_move_sees_the_others_as_clutter():
    """Target t's block is the one-target model's Hessian with the intensity c_i + sum_{s != t}
    u_is per point (a clutter map's record, through the kernels' per-point arrays)."""
    z, positions, clutter = _overlapping()
    got = superposition_terms(z, positions, LAMS, COVS, clutter)
    t = 1
    others = [s for s in range(3) if s != t]
    rest = superposition_terms(z, positions[others], LAMS[others], COVS[others], clutter)
    c_eff = np.exp(rest.terms)  # S_i without target t
    meas = PoissonClutterLikelihood(LAMS[t], 1.0, 1.0, COVS[t])
    p = meas.precision
    rec = MappedClutter(float(p[0, 0]), float(p[0, 1]), float(p[1, 1]), meas.log_peak, c_eff,
                        log_of_each(c_eff))
    zx, zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
    want = kterms.hessians(rec, zx, zy, positions[t, 0], positions[t, 1])
    np.testing.assert_allclose(got.hessians[:, 2:4, 2:4], want, rtol=1e-9, atol=1e-12)


def test_one_target_bounds_hold_wherever_the_others_are():
    """Dense grid of points, the moved target at many positions, the others at random places
    (seeded): the spectral norm of target t's Hessian block never exceeds its Y."""
    rng = np.random.default_rng(4)
    c_min, c_max = 0.05, 0.5
    y_bound, t_bound = one_target_bounds(LAMS, COVS, c_min, c_max, target=0)
    assert t_bound > 0.0
    g = np.linspace(-6, 6, 61)
    z = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    clutter = rng.uniform(c_min, c_max, z.shape[0])
    worst = 0.0
    for _ in range(40):
        positions = rng.uniform(-4, 4, (3, 2))
        block = superposition_terms(z, positions, LAMS, COVS, clutter).hessians[:, 0:2, 0:2]
        worst = max(worst, float(np.abs(np.linalg.eigvalsh(block)).max()))
    assert worst <= y_bound
    assert worst > 0.3 * y_bound  # and not a loose bound on this grid


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"c_min": 0.0}, "c_min must be > 0"),
        ({"c_max": 0.01}, "c_max must be >= c_min"),
        ({"target": 3}, "target must be an integer in 0 .. 2"),
        ({"lambda_targets": [1.0, -1.0, 2.0]}, r"lambda_targets\[1\]"),
    ],
)
def test_bad_bounds_input_is_refused_by_name(kwargs, match):
    args = {"lambda_targets": LAMS, "meas_covs": COVS, "c_min": 0.05, "c_max": 0.5, "target": 0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        one_target_bounds(**args)


def test_bad_terms_input_is_refused_by_name():
    with pytest.raises(ValueError, match="clutter must be finite and >= 0"):
        superposition_terms(np.zeros((2, 2)), np.zeros((1, 2)), 1.0, np.eye(2), -1.0)
    with pytest.raises(ValueError, match="lambda_targets must be one rate or 2"):
        superposition_terms(np.zeros((2, 2)), np.zeros((2, 2)), [1.0, 2.0, 3.0], np.eye(2), 1.0)
    with pytest.raises(ValueError, match="meas_covs must be"):
        superposition_terms(np.zeros((2, 2)), np.zeros((2, 2)), 1.0, np.eye(3), 1.0)
