"""Every K-target method with the label exchange (``exchange=True``) against the exact one-scan
posterior of two targets on a grid (:mod:`two_target_grid`): separations 1-6 sd of the
measurement noise, 20 and 500 points a target, the paper's broad prior and a narrow one, 16
data sets. With the broad prior and the targets 1-2 sd apart the posterior holds both
labellings: only a chain that exchanges labels gets it right (the negative control: the
default, ``exchange=False``)."""

from __future__ import annotations

import numpy as np
import pytest

from smcmc.filters import registry
from smcmc.filters.common import ScanInput
from smcmc.models import TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood
from smcmc.tracking.problem import _motion_matrices
from smcmc.tracking.streaming import make_setup
from two_target_grid import gaussian_log_prior, mixture_log_prior, posterior

BROAD = np.diag([1.0, 1.0, 0.1, 0.1])  # the paper's first-scan prior
NARROW = np.diag([0.05, 0.05, 0.01, 0.01])
CLUTTER = 0.05  # the default model's intensity, lambda_C / A = 2000 / 4e4
HALF = 15.0
#: Every coordinate's posterior mean within 0.3 posterior sd (the bound asked of every method
#: on every data set). Its margin is Monte Carlo error: on the hardest cell (broad prior,
#: lambda 20, 2 sd apart: both labellings hold mass) six seeds a method gave largest misses of
#: 0.03-0.38 sd over the four coordinates at 4000 iterations, 0.06-0.29 at 2000.
TOLERANCE = 0.3
N_ITER, N_BURN = 4000, 1000
CELLS = [(p, lam, sep) for p in ("broad", "narrow") for lam in (20.0, 500.0)
         for sep in (1.0, 2.0, 3.0, 6.0)]


def _case(prior: str, lam: float, sep: float, n_prev: int = 2000):
    """One scan of two targets ``sep`` apart, the prior means drawn about the truths'
    predecessors, and ``n_prev`` stored particles drawn from the prior."""
    cov = BROAD if prior == "broad" else NARROW
    rng = np.random.default_rng(int(sep * 10 + lam) + (0 if prior == "broad" else 7))
    area = (2 * HALF) ** 2
    model = TrackingModel(measurement=MultiTargetLikelihood(
        [lam, lam], lambda_clutter=CLUTTER * area, clutter_area=area))
    truth = np.array([[0.0, 0.0], [sep, 0.0]])
    chol = np.linalg.cholesky(cov)
    means = np.array([[p[0] - 1.0, p[1], 1.0, 0.0] for p in truth])
    means = means + (chol @ rng.standard_normal((4, 2))).T
    pts = [p + rng.standard_normal((rng.poisson(lam), 2)) for p in truth]
    pts.append(rng.uniform(-HALF, HALF, (rng.poisson(CLUTTER * area), 2)))
    z = np.concatenate(pts)
    rng.shuffle(z)
    prev = np.stack([m + rng.standard_normal((n_prev, 4)) @ chol.T for m in means], axis=1)
    return model, means, cov, z, prev, truth


def _exact(model, z, prev, lam, truth):
    """The chain's own target: the superposition likelihood times each target's predictive
    from its stored particles, ``(1/N) sum_j N(p; H A x_j, H Q H^T)``."""
    motion = _motion_matrices(model, 1.0)
    qpp = (motion.chol_q @ motion.chol_q.T)[:2, :2]
    priors = [mixture_log_prior((prev[:, t] @ motion.a.T)[:, :2], qpp) for t in range(2)]
    return posterior(z, np.full(z.shape[0], CLUTTER), [lam, lam], [np.eye(2)] * 2, priors,
                     truth, sd=1.0 / np.sqrt(lam))


def _run(method, model, means, cov, z, prev, seed, **options):
    options.setdefault("exchange", True)
    setup = make_setup(model, means, cov)
    opts = registry.resolve_options(method, options, setup)
    stepper = registry.method(method).stepper(setup, N_ITER, N_BURN, opts)
    zx, zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
    scan = ScanInput(zx, zy, model.measurement.scan_record(zx, zy), 1.0)
    _, out = stepper.step({"particles": prev.copy()}, scan, np.random.default_rng(seed))
    return out.samples[:, :, :2]


@pytest.fixture(scope="module")
def cases():
    out = []
    for prior, lam, sep in CELLS:
        model, means, cov, z, prev, truth = _case(prior, lam, sep)
        out.append(((prior, lam, sep), model, means, cov, z, prev, _exact(model, z, prev, lam,
                                                                           truth)))
    return out


def _miss(samples, exact) -> float:
    return float((np.abs(samples.mean(axis=0) - exact.mean) / exact.sd).max())


def test_the_grid_is_two_kalman_updates_where_the_targets_are_apart():
    # Far apart, with next to no clutter, each target's posterior is the Kalman update of its
    # Gaussian prior by the mean of its own points (R / n): the grid's sums must give it to
    # the rounding of the midpoint rule, far below the samplers' tolerance.
    rng = np.random.default_rng(0)
    truth = np.array([[0.0, 0.0], [12.0, 0.0]])
    lam, prior_var = 40, 0.3
    pts = [p + rng.standard_normal((lam, 2)) for p in truth]
    z = np.concatenate(pts)
    means = truth + np.array([[0.4, -0.2], [-0.3, 0.5]])
    priors = [gaussian_log_prior(m, prior_var * np.eye(2)) for m in means]
    got = posterior(z, np.full(z.shape[0], 1e-30), [1.0, 1.0], [np.eye(2)] * 2, priors, truth,
                    sd=0.3)
    for t in range(2):
        post_var = 1.0 / (1.0 / prior_var + lam)
        mean = post_var * (means[t] / prior_var + pts[t].sum(axis=0))
        np.testing.assert_allclose(got.mean[t], mean, atol=1e-4 * np.sqrt(post_var))
        np.testing.assert_allclose(got.sd[t], np.sqrt(post_var), rtol=1e-4)


def test_every_method_matches_the_exact_two_target_posterior(cases):
    misses = []
    for (prior, lam, sep), model, means, cov, z, prev, exact in cases:
        for s, method in enumerate(("standard", "delayed", "subsampled")):
            miss = _miss(_run(method, model, means, cov, z, prev, 10 + s), exact)
            if miss > TOLERANCE:
                misses.append(f"{method} {prior} lambda={lam:g} s={sep:g}: {miss:.2f} sd")
    assert not misses, "; ".join(misses)


def test_without_the_exchange_a_chain_keeps_the_wrong_labelling(cases):
    # The negative control: at 2 sd with the broad prior about 30 % of the mass lies in the
    # exchanged labelling (the exact sd of a position is 1 against 0.06 within a labelling),
    # and a chain that never exchanges misses it by more than twice the tolerance.
    _, model, means, cov, z, prev, exact = cases[CELLS.index(("broad", 500.0, 2.0))]
    assert exact.sd.max() > 10 * exact.sd.min()
    for method in ("delayed", "subsampled"):
        assert _miss(_run(method, model, means, cov, z, prev, 3, exchange=False), exact) > \
            2 * TOLERANCE
        assert _miss(_run(method, model, means, cov, z, prev, 3), exact) < TOLERANCE
