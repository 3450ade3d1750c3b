"""The model objects: likelihood terms, their derivatives and bounds, the motion model, and
input validation (src/smcmc/models/base.py and src/smcmc/kernels/likelihoods/uniform.py).

The ``model`` / ``likelihood`` fixtures (conftest.py) run each test over 4 measurement
covariances x 4 rate settings, including ``lambda_clutter = 0``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy import stats

from smcmc import ConstantVelocity, PoissonClutterLikelihood, TrackingModel

# ---------------------------------------------------------------------------------------------
# helpers


def _offsets(likelihood, mahalanobis_radius: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Offsets ``z - Hx`` at the given Mahalanobis radii and angles (in whitened coordinates)."""
    chol = np.linalg.cholesky(likelihood.meas_cov)
    u = np.column_stack([mahalanobis_radius * np.cos(angle), mahalanobis_radius * np.sin(angle)])
    return u @ chol.T


def _random_points(likelihood, rng, n=300, max_radius=9.0):
    """A random position and ``n`` points around it out to ``max_radius`` Mahalanobis units,
    which covers the whole transition of the target weight w from ~1 to ~0 for every rate
    setting in conftest.RATES."""
    pos = rng.uniform(-50.0, 50.0, 2)
    state = np.concatenate([pos, rng.normal(size=2)])
    r = rng.uniform(0.0, max_radius, n)
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    return pos + _offsets(likelihood, r, a), state


def _sigma_min(likelihood) -> float:
    return math.sqrt(float(np.linalg.eigvalsh(likelihood.meas_cov)[0]))


def _spectral_norm_2x2(h: np.ndarray) -> np.ndarray:
    """``max |eig|`` of a stack of symmetric 2x2 matrices, in closed form."""
    a, b, d = h[..., 0, 0], h[..., 0, 1], h[..., 1, 1]
    return np.abs(0.5 * (a + d)) + np.sqrt(0.25 * (a - d) ** 2 + b**2)


def _reference_log_terms(likelihood, points, pos):
    """Independent reference: ``log(lambda_X N(z; Hx, Sigma) + lambda_C / A_C)`` via scipy."""
    pdf = stats.multivariate_normal(mean=pos, cov=likelihood.meas_cov).pdf(points)
    c = likelihood.lambda_clutter / likelihood.clutter_area
    return np.log(likelihood.lambda_target * pdf + c)


# ---------------------------------------------------------------------------------------------
# log-terms


def test_log_terms_match_scipy_reference(model, rng):
    z, state = _random_points(model.measurement, rng)
    got = model.log_terms(z, state)
    want = _reference_log_terms(model.measurement, z, state[:2])
    # Out to 9 Mahalanobis units the pdf is >= e^-40.5, far from underflow, so the direct
    # formula is accurate to a few ulps of its O(1..50) magnitude.
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_log_likelihood_is_sum_of_terms_and_ignores_velocity(model, rng):
    z, state = _random_points(model.measurement, rng)
    terms = model.log_terms(z, state)
    np.testing.assert_array_equal(model.log_terms(z, state[:2]), terms)
    other_velocity = state.copy()
    other_velocity[2:] += 100.0
    np.testing.assert_array_equal(model.log_terms(z, other_velocity), terms)
    # loglik_sum uses reassociating fast-math: equal to the sum up to rounding.
    assert model.log_likelihood(z, state) == pytest.approx(terms.sum(), rel=1e-12, abs=1e-9)


def test_empty_scan_has_zero_log_likelihood(model):
    empty = np.empty((0, 2))
    assert model.log_terms(empty, np.zeros(4)).shape == (0,)
    assert model.gradients(empty, np.zeros(4)).shape == (0, 2)
    assert model.hessians(empty, np.zeros(4)).shape == (0, 2, 2)
    assert model.log_likelihood(empty, np.zeros(4)) == 0.0


def test_far_points_are_exact(model):
    """1e3 sigma away: exactly log c with clutter, the exact quadratic without; never -inf/NaN."""
    meas = model.measurement
    pos = np.array([3.0, -7.0])
    angles = np.linspace(0.0, 2.0 * np.pi, 13)
    for radius in (38.0, 40.0, 1.0e3):  # exp(-q/2) subnormal, underflowed, far underflowed
        z = pos + _offsets(meas, np.full(angles.size, radius), angles)
        terms = model.log_terms(z, pos)
        grads = model.gradients(z, pos)
        hess = model.hessians(z, pos)
        assert (
            np.all(np.isfinite(terms)) and np.all(np.isfinite(grads)) and np.all(np.isfinite(hess))
        )
        if meas.lambda_clutter > 0:
            log_c = math.log(meas.lambda_clutter / meas.clutter_area)
            if radius == 1.0e3:
                assert np.all(terms == log_c)
                assert np.all(grads == 0.0) and np.all(hess == 0.0)
            else:
                np.testing.assert_allclose(terms, log_c, rtol=1e-15, atol=0)
        else:
            d = z - pos
            q = np.einsum("ni,ij,nj->n", d, meas.precision, d)
            quadratic = math.log(meas.lambda_target) + stats.multivariate_normal(
                mean=pos, cov=meas.meas_cov
            ).logpdf(z)
            np.testing.assert_allclose(terms, meas.log_peak - 0.5 * q, rtol=1e-13)
            np.testing.assert_allclose(terms, quadratic, rtol=1e-12)
            # w = 1 everywhere: gradient Sigma^-1 (z - Hx) and Hessian -Sigma^-1 exactly.
            want = d @ meas.precision
            scale = np.abs(want).max()
            np.testing.assert_allclose(grads, want, rtol=1e-12, atol=1e-13 * scale)
            np.testing.assert_allclose(hess, np.broadcast_to(-meas.precision, hess.shape))


@njit
def _plain_terms(zx, zy, px, py, rec):
    """The term formula with no shortcut, compiled alike (same libm ``exp`` and ``log``)."""
    out = np.empty(zx.shape[0])
    a = np.exp(rec.log_a)
    for i in range(zx.shape[0]):
        dx, dy = zx[i] - px, zy[i] - py
        q = rec.p00 * dx * dx + 2.0 * rec.p01 * dx * dy + rec.p11 * dy * dy
        out[i] = np.log(a * np.exp(-0.5 * q) + rec.c)
    return out


@pytest.mark.parametrize(
    "meas",
    [PoissonClutterLikelihood(), PoissonClutterLikelihood(meas_cov=[[2.0, 0.6], [0.6, 0.5]]),
     PoissonClutterLikelihood(lambda_target=1e6, lambda_clutter=1e-3, clutter_area=1e6)],
)
def test_far_point_shortcut_changes_no_bit(meas):
    """Beyond the cut the full formula rounds to log c: the shortcut returns that very value."""
    from smcmc.kernels.likelihoods import terms
    from smcmc.kernels.likelihoods import uniform as lk

    theta = meas.kernel_record
    assert theta.log_c == lk.log_of(theta.c)  # log c exactly as the kernels compute it
    cut = theta.log_a - theta.log_c + lk.FAR_EXPONENT
    # Whitened radii straddling the cut densely, then far out.
    r = np.concatenate([np.sqrt(2 * cut) + np.linspace(-3, 3, 20001), [50.0, 1e3, 1e5]])
    ang = np.linspace(0, 2 * np.pi, r.size)
    z = _offsets(meas, r, ang)
    zx, zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
    want = _plain_terms(zx, zy, 0.0, 0.0, theta)
    np.testing.assert_array_equal(terms.log_terms(theta, zx, zy, 0.0, 0.0), want)
    # The loop adds in order, like a left fold of the plain terms: the same bits.
    acc = 0.0
    for t in want:
        acc += t
    assert lk.loglik_sum(theta, zx, zy, 0.0, 0.0) == acc


def test_weight_shortcut_changes_no_bit():
    """Where exp overflows, w is 0 by the formula too: gradients and Hessians keep every bit."""
    from smcmc.kernels.likelihoods import uniform as lk

    meas = PoissonClutterLikelihood()
    theta = meas.kernel_record
    edge = np.sqrt(2 * (lk.EXP_OVERFLOW - theta.log_c + theta.log_a))  # whitened radius of the cut
    r = edge + np.linspace(-0.05, 0.05, 4001)
    z = _offsets(meas, r, np.linspace(0, 2 * np.pi, r.size))
    q = np.einsum("ni,ij,nj->n", z, meas.precision, z)
    with np.errstate(over="ignore"):
        w = 1.0 / (1.0 + np.exp(theta.log_c - theta.log_a + 0.5 * q))  # overflows to inf, w = 0
    assert np.any(w == 0.0) and np.any(w > 0.0)  # the grid straddles the cut
    want = w[:, None] * (z @ meas.precision)
    np.testing.assert_array_equal(TrackingModel(measurement=meas).gradients(z, [0, 0]) == 0.0,
                                  want == 0.0)


# ---------------------------------------------------------------------------------------------
# derivatives against finite differences of log_terms


def test_gradients_match_central_differences(model, rng):
    meas = model.measurement
    z, state = _random_points(meas, rng)
    pos = state[:2]
    h = 1e-5 * _sigma_min(meas)
    fd = np.empty((z.shape[0], 2))
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        # d l / d(Hx) by central differences in the position.
        fd[:, i] = (model.log_terms(z, pos + e) - model.log_terms(z, pos - e)) / (2 * h)
    got = model.gradients(z, state)
    # Central-difference error ~ h^2 |l'''| / 6 + eps |l| / h; measured <= 5e-9 * Y * sigma over
    # all 16 models, so atol 1e-7 * Y * sigma (plus rtol 1e-6 for the large no-clutter
    # gradients) leaves a 20x margin; a wrong formula errs by O(Y * sigma).
    scale = meas.hessian_bound * _sigma_min(meas)
    np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-7 * scale)


def test_hessians_match_second_differences(model, rng):
    meas = model.measurement
    z, state = _random_points(meas, rng)
    pos = state[:2]
    h = 1e-3 * _sigma_min(meas)
    eye = np.eye(2) * h

    def f(shift):
        return model.log_terms(z, pos + shift)

    fd = np.empty((z.shape[0], 2, 2))
    for i in range(2):
        for j in range(2):
            fd[:, i, j] = (
                f(eye[i] + eye[j]) - f(eye[i] - eye[j]) - f(-eye[i] + eye[j]) + f(-eye[i] - eye[j])
            ) / (4 * h * h)
    got = model.hessians(z, state)
    np.testing.assert_array_equal(got[:, 0, 1], got[:, 1, 0])
    # Second-difference error ~ h^2 |l''''| / 6 + eps |l| / h^2; measured <= 6.4e-6 * Y over
    # all 16 models with h = 1e-3 sigma, so atol 1e-4 * Y (15x margin); a wrong Hessian
    # (missing w(1-w) term, wrong sign, Sigma instead of Sigma^-1) errs by O(Y).
    np.testing.assert_allclose(got, fd, rtol=0, atol=1e-4 * meas.hessian_bound)


def test_hessians_match_differences_of_gradients(model, rng):
    """A tighter second opinion: central differences of the analytic gradients."""
    meas = model.measurement
    z, state = _random_points(meas, rng)
    pos = state[:2]
    h = 1e-5 * _sigma_min(meas)
    fd = np.empty((z.shape[0], 2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd[:, :, j] = (model.gradients(z, pos + e) - model.gradients(z, pos - e)) / (2 * h)
    # Same error budget as for the gradients one derivative up: <= 1e-7 * Y.
    np.testing.assert_allclose(
        model.hessians(z, state), fd, rtol=1e-6, atol=1e-6 * meas.hessian_bound
    )


# ---------------------------------------------------------------------------------------------
# the data-free bounds


def _bound_grids(likelihood):
    """A 400 x 400 Cartesian grid of whitened offsets out to 12 sigma (plus the origin) and a
    fine polar grid (4001 radii in [0, 12] x 360 angles), mapped to measurement offsets."""
    g = np.linspace(-12.0, 12.0, 400)
    u = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    chol = np.linalg.cholesky(likelihood.meas_cov)
    cart = np.concatenate([u, np.zeros((1, 2))]) @ chol.T
    r, a = np.meshgrid(np.linspace(0.0, 12.0, 4001), np.linspace(0.0, 2 * np.pi, 361)[:-1])
    polar = _offsets(likelihood, r.ravel(), a.ravel())
    return cart, polar


def test_hessian_bound_holds_and_is_tight(model):
    """The paper's Y is never exceeded and is attained on the grid within 1%.

    The bound is lambda_max(Sigma^-1) * sup_t max(w, |w((1-w)t - 1)|). It is attained for every
    Sigma, not only isotropic ones: along the eigenvector e of Sigma^-1 with the largest
    eigenvalue, the Hessian's eigenvalue in direction e is exactly lambda_max * w((1-w)t - 1),
    and at t = 0 its norm is lambda_max * w. So a grossly loose Y fails here for every Sigma.
    """
    meas = model.measurement
    y = meas.hessian_bound
    pos = np.array([12.5, -40.0])
    cart, polar = _bound_grids(meas)
    best = {}
    for name, offsets in (("cartesian", cart), ("polar", polar)):
        norms = _spectral_norm_2x2(model.hessians(pos + offsets, pos))
        assert np.all(np.isfinite(norms))
        assert norms.max() <= y, f"Y = {y} exceeded on the {name} grid by {norms.max()}"
        best[name] = norms.max()
    # Polar grid resolution: 0.003 in radius and 1 degree in angle; the profile's sup is smooth,
    # so the grid maximum is within well under 1% of the sup (measured >= 0.99998 * Y).
    assert best["polar"] >= 0.99 * y


def test_hessian_bound_no_clutter_is_largest_precision_eigenvalue(meas_cov):
    meas = PoissonClutterLikelihood(20.0, 0.0, 4.0e4, meas_cov)
    lam_max = float(np.linalg.eigvalsh(np.linalg.inv(meas_cov))[-1])
    # Without clutter the Hessian is -Sigma^-1 everywhere; the bound is inflated by 1e-9 only.
    assert lam_max <= meas.hessian_bound <= lam_max * (1 + 1e-8)


def test_term_bounds_contain_every_term(model):
    meas = model.measurement
    lo, hi = meas.term_bounds
    c = meas.lambda_clutter / meas.clutter_area
    a = meas.lambda_target / (2 * np.pi * math.sqrt(np.linalg.det(meas.meas_cov)))
    assert hi == pytest.approx(math.log(a + c), rel=1e-14)
    assert lo == (math.log(c) if c > 0 else -math.inf)
    pos = np.array([-3.0, 8.0])
    for offsets in _bound_grids(meas):
        terms = model.log_terms(pos + offsets, pos)
        assert np.all(terms >= lo)
        assert np.all(terms <= hi)
    # The upper bound is attained at zero offset (so it is not loose).
    assert model.log_terms(pos[None, :], pos)[0] == pytest.approx(hi, rel=1e-14, abs=1e-14)


def test_kernel_record_fields():
    meas = PoissonClutterLikelihood(meas_cov=[[2.0, 0.6], [0.6, 0.5]])
    rec = meas.kernel_record
    prec = np.linalg.inv(meas.meas_cov)
    np.testing.assert_allclose(rec[:3], [prec[0, 0], prec[0, 1], prec[1, 1]], rtol=1e-14)
    assert rec.c == 2000.0 / 4.0e4
    assert rec.log_c == math.log(2000.0 / 4.0e4)
    assert meas.scan_record(np.zeros(3), np.zeros(3)) is rec  # uniform: one record for all
    assert PoissonClutterLikelihood(lambda_clutter=0.0).kernel_record.log_c == -math.inf


# ---------------------------------------------------------------------------------------------
# motion model


@pytest.mark.parametrize("dt", [0.1, 1.0, 2.5])
@pytest.mark.parametrize("sigma_x", [0.1, 0.5, 3.0])
def test_constant_velocity_matches_paper(dt, sigma_x):
    """A = [[I, T_s I], [0, I]], Q = sigma_x^2 [[T_s^3/3 I, T_s^2/2 I], [T_s^2/2 I, T_s I]]."""
    cv = ConstantVelocity(dt=dt, sigma_x=sigma_x)
    a_want = np.array(
        [
            [1.0, 0.0, dt, 0.0],
            [0.0, 1.0, 0.0, dt],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    s2 = sigma_x**2
    q3, q2, q1 = s2 * dt**3 / 3.0, s2 * dt**2 / 2.0, s2 * dt
    q_want = np.array(
        [
            [q3, 0.0, q2, 0.0],
            [0.0, q3, 0.0, q2],
            [q2, 0.0, q1, 0.0],
            [0.0, q2, 0.0, q1],
        ]
    )
    np.testing.assert_array_equal(cv.transition_matrix(), a_want)
    np.testing.assert_allclose(cv.noise_covariance(), q_want, rtol=1e-15)
    # An explicit interval overrides the default one.
    other = ConstantVelocity(dt=1.0, sigma_x=sigma_x)
    np.testing.assert_array_equal(other.transition_matrix(dt), a_want)
    np.testing.assert_allclose(other.noise_covariance(dt), q_want, rtol=1e-15)
    np.linalg.cholesky(cv.noise_covariance())  # positive definite


# ---------------------------------------------------------------------------------------------
# validation


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"lambda_target": -1.0}, "lambda_target"),
        ({"lambda_target": 0.0}, "lambda_target"),
        ({"lambda_target": math.nan}, "lambda_target"),
        ({"lambda_target": math.inf}, "lambda_target"),
        ({"lambda_target": "many"}, "lambda_target"),
        ({"lambda_clutter": -1.0}, "lambda_clutter"),
        ({"lambda_clutter": math.nan}, "lambda_clutter"),
        ({"lambda_clutter": math.inf}, "lambda_clutter"),
        ({"clutter_area": 0.0}, "clutter_area"),
        ({"clutter_area": -4.0e4}, "clutter_area"),
        ({"clutter_area": math.inf}, "clutter_area"),
        ({"meas_cov": [[1.0, 0.5], [0.0, 1.0]]}, "meas_cov"),  # not symmetric
        ({"meas_cov": [[1.0, 2.0], [2.0, 1.0]]}, "meas_cov"),  # indefinite
        ({"meas_cov": [[0.0, 0.0], [0.0, 1.0]]}, "meas_cov"),  # singular
        ({"meas_cov": -np.eye(2)}, "meas_cov"),  # negative definite
        ({"meas_cov": np.eye(3)}, "meas_cov"),  # wrong shape
        ({"meas_cov": [1.0, 1.0]}, "meas_cov"),  # wrong shape
        ({"meas_cov": [[1.0, math.nan], [math.nan, 1.0]]}, "meas_cov"),
    ],
)
def test_likelihood_rejects_bad_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        PoissonClutterLikelihood(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -1.0}, "dt"),
        ({"dt": math.nan}, "dt"),
        ({"sigma_x": 0.0}, "sigma_x"),
        ({"sigma_x": -0.5}, "sigma_x"),
        ({"sigma_x": math.inf}, "sigma_x"),
    ],
)
def test_constant_velocity_rejects_bad_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ConstantVelocity(**kwargs)


def test_constant_velocity_rejects_bad_interval_override():
    with pytest.raises(ValueError, match="dt"):
        ConstantVelocity().transition_matrix(-1.0)
    with pytest.raises(ValueError, match="dt"):
        ConstantVelocity().noise_covariance(0.0)


def test_tracking_model_rejects_wrong_types():
    with pytest.raises(ValueError, match="motion"):
        TrackingModel(motion="cv")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="measurement"):
        TrackingModel(measurement=np.eye(2))  # type: ignore[arg-type]


def test_tracking_model_rejects_bad_points():
    m = TrackingModel()
    with pytest.raises(ValueError, match="points"):
        m.log_terms(np.array([[0.0, math.nan]]), np.zeros(4))
    with pytest.raises(ValueError, match="points"):
        m.log_terms(np.zeros((3, 3)), np.zeros(4))
    with pytest.raises(ValueError, match="state"):
        m.log_terms(np.zeros((3, 2)), np.array([math.inf, 0.0, 0.0, 0.0]))


def test_parameters_are_immutable_and_compare_by_value():
    meas = PoissonClutterLikelihood(meas_cov=[[2.0, 0.6], [0.6, 0.5]])
    assert not meas.meas_cov.flags.writeable
    with pytest.raises(AttributeError):
        meas.lambda_target = 1.0  # type: ignore[misc]
    assert meas == PoissonClutterLikelihood(meas_cov=np.array([[2.0, 0.6], [0.6, 0.5]]))
    assert meas != PoissonClutterLikelihood()
