"""The problem a filter solves: validated scans, model and prior as kernel-ready arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from smcmc import _validation as v
from smcmc import seeds
from smcmc.data.scenario import Scenario
from smcmc.kernels.chain.moves import Motion
from smcmc.models.base import STATE_DIM, TrackingModel


@dataclass(frozen=True)
class Problem:
    """Validated inputs of a tracking run: what every method needs, as kernel-ready arrays."""

    model: TrackingModel
    zx: tuple[np.ndarray, ...]
    zy: tuple[np.ndarray, ...]
    prior_mean: np.ndarray
    prior_cov: np.ndarray
    dts: np.ndarray
    truth: np.ndarray | None
    #: The measurement model's kernel record of every scan
    #: (:mod:`smcmc.kernels.likelihoods.measurement`), built when the scans are loaded so that a
    #: per-point constant (a clutter map's ``c_i``) is evaluated once and outside the timed run.
    records: tuple

    @property
    def n_steps(self) -> int:
        return len(self.zx)

    @property
    def n_points(self) -> np.ndarray:
        return np.array([z.shape[0] for z in self.zx], dtype=np.int64)

    @property
    def n_targets(self) -> int:
        """``K``: 1, or the multi-target model's number of targets."""
        return n_targets_of(self.model)

    def motion_matrices(self, k: int) -> Motion:
        """The kernels' :class:`~smcmc.kernels.chain.moves.Motion` record of the interval before
        scan ``k`` (0-based): ``A``, ``chol(Q)``, ``Q^{-1}`` and the observation matrix ``H``."""
        return _motion_matrices(self.model, float(self.dts[k]))

    def points(self, k: int) -> np.ndarray:
        return np.column_stack([self.zx[k], self.zy[k]])


#: ``H = [I 0]``: a target block ``[x, y, v_x, v_y]`` is seen at its position.
OBSERVATION = np.eye(2, STATE_DIM)
OBSERVATION.setflags(write=False)


def _motion_matrices(model: TrackingModel, dt: float) -> Motion:
    a = model.motion.transition_matrix(dt)
    q = model.motion.noise_covariance(dt)
    return Motion(a, np.linalg.cholesky(q), np.linalg.inv(q), OBSERVATION)


def n_targets_of(model: TrackingModel) -> int:
    """``K`` of a model: its measurement model's ``n_targets`` (1 for the one-target ones)."""
    return int(getattr(model.measurement, "n_targets", 1))


def is_k_target_model(model: TrackingModel) -> bool:
    """Whether ``model``'s measurement model is a K-target one (any ``K``, one included), whose
    prior and particles are per target; the paper's variant has no kernel for it."""
    return hasattr(model.measurement, "n_targets")


def _prior(mean, cov, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The prior of ``x_0``: ``(4,)`` and ``(4, 4)`` for one target, ``(K, 4)`` and
    ``(K, 4, 4)`` (one covariance for all targets allowed) for ``K``."""
    if k == 1 and np.ndim(mean) == 1:
        m = v.bounded_array("prior_mean", v.finite_array("prior_mean", mean, (STATE_DIM,)))
        c = v.bounded_array("prior_cov", v.spd_matrix("prior_cov", cov, STATE_DIM))
        return m, c
    m = v.bounded_array("prior_mean", v.finite_array("prior_mean", mean, (k, STATE_DIM)))
    c = np.asarray(cov, dtype=float)
    if c.shape == (STATE_DIM, STATE_DIM):
        c = np.broadcast_to(c, (k, STATE_DIM, STATE_DIM))
    if c.shape != (k, STATE_DIM, STATE_DIM):
        raise ValueError(
            f"prior_cov must be (4, 4) or one per target, ({k}, 4, 4), got shape {c.shape}"
        )
    c = np.stack(
        [v.bounded_array("prior_cov", v.spd_matrix(f"prior_cov[{t}]", c[t], STATE_DIM))
         for t in range(k)]
    )
    return m, c


def make_problem(scenario, scans, model, prior_mean, prior_cov, truth, times) -> Problem:
    """Validate a scenario or user data into a :class:`Problem`."""
    if scenario is not None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
        given = [
            n
            for n, x in (
                ("scans", scans),
                ("model", model),
                ("prior_mean", prior_mean),
                ("prior_cov", prior_cov),
            )
            if x is not None
        ]
        if given:
            raise ValueError(f"{given[0]}: pass either a scenario or your own data, not both")
        scans, model = scenario.scans, scenario.model
        prior_mean, prior_cov = scenario.prior_mean, scenario.prior_cov
        truth = scenario.truth if truth is None else truth
        times = scenario.times if times is None else times
    for name, x in (
        ("scans", scans),
        ("model", model),
        ("prior_mean", prior_mean),
        ("prior_cov", prior_cov),
    ):
        if x is None:
            raise ValueError(f"{name} is required when no scenario is given")
    if not isinstance(model, TrackingModel):
        raise ValueError(f"model must be a TrackingModel, got {type(model).__name__}")
    if isinstance(scans, np.ndarray) and scans.ndim == 2:
        raise ValueError("scans must be a sequence of (M_k, 2) arrays, one per scan, not one array")
    try:
        scans = list(scans)
    except TypeError:
        raise ValueError("scans must be a sequence of (M_k, 2) arrays") from None
    if not scans:
        raise ValueError("scans must hold at least one scan")
    zx, zy = [], []
    for k, s in enumerate(scans):
        pts = v.points_array(f"scans[{k}]", s)
        zx.append(np.ascontiguousarray(pts[:, 0]))
        zy.append(np.ascontiguousarray(pts[:, 1]))
    n = len(scans)
    k = n_targets_of(model)
    mean, cov = _prior(prior_mean, prior_cov, k)
    if truth is not None:
        # The truth's layout is the prior's: (T, 4) with a (4,) prior, (T, K, 4) with (K, 4).
        shape = (n, STATE_DIM) if mean.ndim == 1 else (n, k, STATE_DIM)
        truth = v.finite_array("truth", truth, shape)
    dts = np.full(n, model.motion.dt)
    if times is not None:
        t = v.finite_array("times", times, (n,))
        steps = np.diff(t)
        if np.any(steps <= 0):
            raise ValueError("times must be strictly increasing")
        model.motion.check_intervals(steps, "times")
        dts[1:] = steps
    dts.setflags(write=False)
    # The model's constants and bounds are cached on first use and cost a scipy search: derive
    # them here, so that a run's seconds are the filtering's alone.
    meas = model.measurement
    if hasattr(meas, "hessian_bound"):
        _ = meas.hessian_bound, meas.third_derivative_bound
    records = []
    for k, (x, y) in enumerate(zip(zx, zy, strict=True)):
        try:
            records.append(meas.scan_record(x, y))
        except ValueError as exc:
            # A clutter map that does not cover a scan's points: say which scan.
            raise ValueError(f"{exc} (scans[{k}])") from None
    return Problem(model, tuple(zx), tuple(zy), mean, cov, dts, truth, tuple(records))


def initial_particles(problem: Problem, base: np.random.SeedSequence, n: int) -> np.ndarray:
    """``n`` draws from the prior of ``x_0``, on their own seed stream: ``(n, 4)``, one target
    (:func:`target_blocks` gives the kernels' layout)."""
    rng = seeds.generator(base, seeds.INIT)
    if problem.prior_mean.ndim == 1:
        return rng.multivariate_normal(
            problem.prior_mean, problem.prior_cov, size=n, method="cholesky"
        )
    # K targets, independent a priori: (n, K, 4), target by target from the same stream.
    return np.stack(
        [rng.multivariate_normal(m, c, size=n, method="cholesky")
         for m, c in zip(problem.prior_mean, problem.prior_cov, strict=True)],
        axis=1,
    )



def target_blocks(particles: np.ndarray) -> np.ndarray:
    """The kernels' layout of the particles: one target's ``(n, 4)`` as an ``(n, 1, 4)`` view;
    ``(n, K, 4)`` as it is."""
    return particles.reshape(particles.shape[0], -1, STATE_DIM)
