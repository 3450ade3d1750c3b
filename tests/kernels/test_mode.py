"""The robust mode finder of one scan's position posterior (:mod:`smcmc.kernels.chain.mode`).

Every check compares the compiled kernel with an independent numpy computation of

    f(e) = sum_i l_i(e) - (e - m)^T C^{-1} (e - m) / 2

from the model's own ``log_terms`` (paper eq. (genlik)): its dense-grid argmax, its
finite-difference Hessian, its integral over each basin. Scans are synthetic (target points
around a known position plus uniform clutter) and drawn from fixed seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from smcmc import ConstantVelocity, PoissonClutterLikelihood, TrackingModel
from smcmc.kernels.chain.mode import find_mode
from smcmc.kernels.chain.moves import Motion
from smcmc.kernels.likelihoods.measurement import pack_points
from smcmc.kernels.subsampling.proxy import GX, HYY
from smcmc.tracking.problem import OBSERVATION

#: Rates of the synthetic scans: 50 target points, 500 clutter points over a 40 x 40 square
#: (``a / c = 50 / (2 pi sqrt|Sigma|) / 0.3125``: a target point well above the clutter floor).
LAMBDA_X, LAMBDA_C, SIDE = 50.0, 500.0, 40.0
#: Measurement covariances: isotropic, small, anisotropic (axis-aligned) and correlated, as in
#: ``conftest.MEAS_COVS``.
MEAS_COVS = {
    "identity": np.eye(2),
    "small_iso": 0.25 * np.eye(2),
    "anisotropic": np.diag([4.0, 0.3]),
    "correlated": np.array([[2.0, 0.6], [0.6, 0.5]]),
}
#: Decrement tolerance of the ascent: the mode to ``1e-5`` posterior sds.
TOL = 1e-10


def _model(meas_cov: np.ndarray, lam_x: float = LAMBDA_X, lam_c: float = LAMBDA_C,
           side: float = SIDE) -> TrackingModel:
    return TrackingModel(ConstantVelocity(), PoissonClutterLikelihood(lam_x, lam_c, side**2,
                                                                      meas_cov))


def _scan(rng: np.random.Generator, target: np.ndarray, meas_cov: np.ndarray, n_target: int,
          n_clutter: int, centre: np.ndarray, side: float = SIDE) -> np.ndarray:
    """Target points ``N(target, Sigma)`` and uniform clutter on the square around ``centre``."""
    tgt = rng.multivariate_normal(target, meas_cov, size=n_target)
    clutter = centre + rng.uniform(-side / 2, side / 2, size=(n_clutter, 2))
    return np.vstack([tgt, clutter])


def _pred(mean, cov) -> np.ndarray:
    return np.array([mean[0], mean[1], cov[0, 0], cov[0, 1], cov[1, 1]], dtype=float)


def _run(z: np.ndarray, model: TrackingModel, pred: np.ndarray, max_iter: int = 20):
    """``find_mode`` on ``z``: returns ``out``, the passes, the rewritten rows and the sums."""
    rec = model.measurement.kernel_record
    pts = pack_points(rec, np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1]))
    sums = np.zeros(5)
    out = np.empty(8)
    passes = find_mode(rec, pts, pred, max_iter, TOL, sums, out)
    return out, passes, pts, sums


def _f(model: TrackingModel, z: np.ndarray, pred: np.ndarray, e) -> float:
    """The log posterior of the position, in numpy from the model's ``log_terms``."""
    m = pred[:2]
    c = np.array([[pred[2], pred[3]], [pred[3], pred[4]]])
    d = np.asarray(e, dtype=float) - m
    return float(model.log_terms(z, d + m).sum() - 0.5 * d @ np.linalg.solve(c, d))


def _grid_argmax(model, z, pred, centre, half: float, h: float) -> tuple[np.ndarray, float]:
    xs = centre[0] + np.arange(-half, half + h / 2, h)
    ys = centre[1] + np.arange(-half, half + h / 2, h)
    vals = np.array([[_f(model, z, pred, (x, y)) for y in ys] for x in xs])
    i, j = np.unravel_index(np.argmax(vals), vals.shape)
    return np.array([xs[i], ys[j]]), float(vals[i, j])


# ----------------------------------------------------------------------------------------------
# the mode


@pytest.mark.parametrize("cov_name", sorted(MEAS_COVS))
def test_mode_is_the_dense_grid_argmax(cov_name, rng):
    meas_cov = MEAS_COVS[cov_name]
    model = _model(meas_cov)
    m = np.array([3.0, -2.0])
    pred = _pred(m, np.array([[4.0, 1.0], [1.0, 3.0]]))
    z = _scan(rng, m + np.array([1.5, 1.0]), meas_cov, 50, 500, m)
    out, _, _, _ = _run(z, model, pred)
    # Two grids: 0.1 over +-4 predictive sds (the gate: the mode is a global maximum, not a
    # local one), then 0.004 over +-0.2 around the coarse maximum. The mode must lie within one
    # fine cell of the fine argmax per coordinate, and be at least as high as every grid point
    # (1e-9: the rounding of a sum of ~550 terms of magnitude ~5, far below one cell's change).
    coarse, f_coarse = _grid_argmax(model, z, pred, m, 8.0, 0.1)
    fine, f_fine = _grid_argmax(model, z, pred, coarse, 0.2, 0.004)
    f_mode = _f(model, z, pred, out[:2])
    assert np.all(np.abs(out[:2] - fine) <= 0.004), (out[:2], fine)
    assert f_mode >= max(f_coarse, f_fine) - 1e-9
    # ``out[2]`` is f less the constant M log c.
    log_c = model.measurement.kernel_record.log_c
    assert out[2] + z.shape[0] * log_c == pytest.approx(f_mode, abs=1e-8)


def test_without_clutter_the_mode_is_the_closed_form():
    rng = np.random.default_rng(3)
    meas_cov = MEAS_COVS["correlated"]
    model = _model(meas_cov, lam_c=0.0)
    m, c = np.array([1.0, 2.0]), np.array([[2.0, 0.3], [0.3, 1.0]])
    z = rng.multivariate_normal(m + np.array([0.7, -0.4]), meas_cov, size=30)
    out, passes, _, _ = _run(z, model, _pred(m, c))
    # A Gaussian likelihood: the posterior precision and mean of the position in closed form.
    prec = np.linalg.inv(c) + z.shape[0] * np.linalg.inv(meas_cov)
    mode = np.linalg.solve(prec, np.linalg.solve(c, m) + np.linalg.solve(meas_cov, z.sum(0)))
    # 1e-10: one exact Newton step, then rounding of O(1) quantities.
    np.testing.assert_allclose(out[:2], mode, rtol=0, atol=1e-10)
    np.testing.assert_allclose(out[3:6], [prec[0, 0], prec[0, 1], prec[1, 1]], rtol=1e-12)
    assert out[7] == z.shape[0]  # every point is the target's
    assert passes <= 6  # start, one step, one check of the decrement; a second start at most


def _plain_newton(model, z, pred, steps: int = 50) -> np.ndarray:
    """Undamped Newton on f from the predicted mean: ``e <- e - (grad^2 f)^{-1} grad f``."""
    m = pred[:2]
    c_inv = np.linalg.inv(np.array([[pred[2], pred[3]], [pred[3], pred[4]]]))
    e = m.copy()
    for _ in range(steps):
        g = model.gradients(z, e).sum(axis=0) - c_inv @ (e - m)
        h = model.hessians(z, e).sum(axis=0) - c_inv
        step = np.linalg.solve(h, g)
        if not np.all(np.isfinite(step)):
            break
        e = e - step
    return e


def test_finds_a_target_four_predictive_sds_away(rng):
    meas_cov = MEAS_COVS["identity"]
    model = _model(meas_cov)
    m, sd = np.array([0.0, 0.0]), 3.0
    pred = _pred(m, sd**2 * np.eye(2))
    target = m + np.array([4.0 * sd, 0.0])
    z = _scan(rng, target, meas_cov, 50, 500, m)
    out, _, _, _ = _run(z, model, pred)
    # The posterior mode is the target's, pulled towards m by the prior by about
    # C^-1 / (C^-1 + 50 Sigma^-1) * 12 = 0.03; the grid check fixes it exactly.
    fine, _ = _grid_argmax(model, z, pred, target, 0.5, 0.01)
    assert np.all(np.abs(out[:2] - fine) <= 0.01), (out[:2], fine)
    assert out[6] > 6.9  # the empty predicted mean holds no comparable mass
    # At m every target point is 12 measurement sds away, its weight e^-72: plain Newton sees
    # only the prior and the clutter, whose non-concave terms throw it off (measured: it ends
    # near (18, -12)); it never gets within two predictive sds of the mode.
    plain = _plain_newton(model, z, pred)
    assert np.linalg.norm(plain - fine) > 2.0 * sd, plain


def test_curvature_is_the_finite_difference_hessian(rng):
    meas_cov = MEAS_COVS["correlated"]
    model = _model(meas_cov)
    m = np.array([0.0, 0.0])
    pred = _pred(m, np.array([[2.0, 0.5], [0.5, 1.5]]))
    z = _scan(rng, m + np.array([0.8, -0.6]), meas_cov, 50, 500, m)
    out, _, _, _ = _run(z, model, pred)
    e, h = out[:2], 1e-3
    hess = np.empty((2, 2))
    for a in range(2):
        for b in range(2):
            da, db = np.eye(2)[a] * h, np.eye(2)[b] * h
            hess[a, b] = (
                _f(model, z, pred, e + da + db) - _f(model, z, pred, e + da - db)
                - _f(model, z, pred, e - da + db) + _f(model, z, pred, e - da - db)
            ) / (4 * h * h)
    curvature = np.array([[out[3], out[4]], [out[4], out[5]]])
    # Central differences: truncation h^2 |f^(4)| / 6 with |f^(4)| up to ~50 points times
    # |Sigma^-1|^2 ~ 20, and rounding eps |f| / h^2 ~ 2e-16 * 5e2 / 1e-6 ~ 1e-7: measured 4e-5
    # on entries up to 116. 1e-4 of the largest entry (0.012) leaves a wide margin.
    np.testing.assert_allclose(-hess, curvature, rtol=0, atol=1e-4 * np.abs(curvature).max())
    assert np.all(np.linalg.eigvalsh(curvature) > 0)  # a maximum


def _log_mass_on_grid(model, z, pred, centre, half: float, h: float, ref: float) -> float:
    """``log int exp(f)`` over a square around one mode, by the midpoint rule."""
    xs = centre[0] + np.arange(-half, half + h / 2, h)
    ys = centre[1] + np.arange(-half, half + h / 2, h)
    vals = np.array([[_f(model, z, pred, (x, y)) - ref for y in ys] for x in xs])
    return float(ref + np.log(np.exp(vals).sum() * h * h))


def test_a_second_cluster_of_comparable_mass_gives_a_small_gap():
    rng = np.random.default_rng(11)
    meas_cov = MEAS_COVS["identity"]
    model = _model(meas_cov, lam_x=40.0, lam_c=200.0)
    m, sd = np.array([0.0, 0.0]), 3.0
    pred = _pred(m, sd**2 * np.eye(2))
    near = rng.multivariate_normal([0.5, 0.0], meas_cov, size=40)
    # The far cluster is the near one moved by 9 (a whole number of the search's unit cells,
    # so its densest block holds the same points) plus 3 more: its block is the densest, and
    # the 3 extra points roughly pay for the prior's penalty of the extra distance.
    far = np.vstack([near - [9.0, 0.0], rng.multivariate_normal([-8.5, 0.0], meas_cov, 3)])
    clutter = rng.uniform(-SIDE / 2, SIDE / 2, size=(200, 2))
    z = np.vstack([near, far, clutter])
    out, _, _, _ = _run(z, model, pred)
    assert out[6] < 6.9  # log 1000: the other mode holds more than 1/1000 of the mass
    # The gap is the Laplace approximation of the log mass ratio of the two basins; on a grid
    # (0.01 over +-1, i.e. +-6 posterior sds of a 43-point cluster) the ratio agrees to 0.3
    # nats, a bound on the Laplace error of near-Gaussian basins of ~40 points (measured 3e-4,
    # for a gap of 1.08).
    ref = _f(model, z, pred, out[:2])
    masses = [
        _log_mass_on_grid(model, z, pred, np.array(c), 1.0, 0.01, ref)
        for c in ([0.5, 0.0], [-8.5, 0.0])
    ]
    chosen = int(out[0] < -4.0)  # which basin find_mode returned
    assert masses[chosen] >= masses[1 - chosen]  # it kept the heavier one
    assert out[6] == pytest.approx(masses[chosen] - masses[1 - chosen], abs=0.3)


def test_a_lone_target_gives_a_large_gap(rng):
    meas_cov = MEAS_COVS["identity"]
    model = _model(meas_cov)
    m = np.array([0.0, 0.0])
    z = _scan(rng, m + np.array([1.0, 0.5]), meas_cov, 50, 500, m)
    out, _, _, _ = _run(z, model, _pred(m, 4.0 * np.eye(2)))
    assert out[6] > 6.9


# ----------------------------------------------------------------------------------------------
# no search, and the predictive


def test_max_iter_zero_expands_at_the_predicted_mean(rng):
    meas_cov = MEAS_COVS["anisotropic"]
    model = _model(meas_cov)
    m = np.array([1.0, 1.0])
    c = np.array([[2.0, 0.2], [0.2, 1.0]])
    pred = _pred(m, c)
    z = _scan(rng, m + np.array([2.0, 0.0]), meas_cov, 50, 500, m)
    out, passes, pts, sums = _run(z, model, pred, max_iter=0)
    assert passes == 1
    assert out[6] == np.inf
    np.testing.assert_array_equal(out[:2], m)
    # The rows and their sums are the paper's eqs. (gradient) and (Hessian) at m; 1e-12 and
    # 1e-10: the same formulas in a different order of operations, and sums of ~550 of them.
    grads, hess = model.gradients(z, m), model.hessians(z, m)
    np.testing.assert_allclose(pts[:, GX:GX + 2], grads, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pts[:, GX + 2:HYY + 1], hess.reshape(-1, 4)[:, [0, 1, 3]],
                               rtol=1e-12, atol=1e-12)
    total = hess.sum(axis=0)
    np.testing.assert_allclose(sums, [*grads.sum(0), total[0, 0], total[0, 1], total[1, 1]],
                               rtol=1e-10, atol=1e-10)
    c_inv = np.linalg.inv(c)
    np.testing.assert_allclose(out[3:6], [c_inv[0, 0] - total[0, 0], c_inv[0, 1] - total[0, 1],
                                          c_inv[1, 1] - total[1, 1]], rtol=1e-10, atol=1e-10)


def test_an_empty_scan_returns_the_predicted_mean():
    model = _model(np.eye(2))
    pred = _pred([2.0, -1.0], np.eye(2))
    out, _, _, _ = _run(np.empty((0, 2)), model, pred)
    np.testing.assert_allclose(out[:2], [2.0, -1.0], rtol=0, atol=0)
    np.testing.assert_allclose(out[3:6], [1.0, 0.0, 1.0])  # the predictive's precision
    assert out[7] == 0.0


def test_predictive_moments_match_numpy():
    """The screened samplers' predictive of a target's position
    (:func:`smcmc.kernels.chain.moves.predictive_position`: its mean and precision)."""
    from smcmc.kernels.chain.moves import predictive_position

    rng = np.random.default_rng(5)
    motion = ConstantVelocity(dt=1.5, sigma_x=0.7)
    a, q = motion.transition_matrix(), motion.noise_covariance()
    prev = rng.multivariate_normal([1.0, -2.0, 0.5, 1.0], np.diag([1.0, 2.0, 0.1, 0.3]), 400)
    interval = Motion(a, np.linalg.cholesky(q), np.linalg.inv(q), OBSERVATION)
    m0, m1, v00, v01, v11 = predictive_position(prev[:, None, :], interval, 0)
    c = np.linalg.inv([[v00, v01], [v01, v11]])
    out = np.array([m0, m1, c[0, 0], c[0, 1], c[1, 1]])
    # The moments of A x + v, v ~ N(0, Q) independent of the particles: mean A xbar, covariance
    # A S A^T + Q with S the particles' sample covariance (ddof 1). Rounding only: 1e-12.
    pushed = prev @ a.T
    cov = np.cov(pushed[:, :2], rowvar=False) + q[:2, :2]
    np.testing.assert_allclose(out[:2], pushed[:, :2].mean(axis=0), rtol=1e-12, atol=1e-12)
    # (The covariance through its precision and back: 1e-10.)
    np.testing.assert_allclose(out[2:], [cov[0, 0], cov[0, 1], cov[1, 1]], rtol=1e-10)
    # And by simulation, 200 noise draws per particle: the draws' mean differs from A xbar by
    # the mean of 80,000 noise draws (5 of its standard errors). Their covariance differs from
    # A S A^T + Q by the noise's sample covariance and its sample cross-covariance with the 400
    # particles, about 0.005 in units of sqrt(C_ii C_jj); 0.03 is 5 of those.
    noise = rng.multivariate_normal(np.zeros(4), q, (200, prev.shape[0]))[..., :2]
    draws = (pushed[None, :, :2] + noise).reshape(-1, 2)
    se_mean = np.sqrt(np.diag(q)[:2] / draws.shape[0])
    assert np.all(np.abs(draws.mean(axis=0) - out[:2]) < 5 * se_mean)
    scale = np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    assert np.all(np.abs(np.cov(draws, rowvar=False) - cov) / scale < 0.03)
