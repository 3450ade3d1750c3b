r"""Conversions between smcmc's arrays and Stone Soup's types, both ways.

Conventions (each function below keeps to them):

State order and units
    smcmc's state is ``[x, y, vx, vy]`` with time in *units*; Stone Soup's is
    ``[x, vx, y, vy]`` with time in seconds. A :class:`Clock` says how many seconds a unit
    is, so that a velocity ``v`` (length per unit) becomes ``v / seconds_per_unit`` (length per
    second). The map is linear, ``s = M x`` with ``M`` = :func:`state_map`; a covariance maps as
    :math:`M P M^T`. Positions are not rescaled.
Times
    smcmc's time ``t`` (a float, in units) is the datetime
    ``clock.start + t * clock.seconds_per_unit`` seconds. The default clock starts at
    2000-01-01 00:00 (a naive datetime, as Stone Soup's simulators use) with one second per
    unit. Datetimes have microsecond resolution, so a round trip of times is exact to
    0.5 µs. When smcmc's scan times are ``None`` (scans ``dt`` apart), scan ``k`` (0-based) is
    at ``(k + 1) dt``: the prior of ``x_0`` is one interval before the first scan, at time 0,
    the clock's start.
Detections
    A point ``[x, y]`` is a detection whose measurement model observes the position linearly
    and nothing else: :func:`position_measurement_model` gives Stone Soup's
    ``LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=Sigma)``. Any linear model of
    two rows selecting state indices 0 and 2 (in either order) is read correctly.
Order of points
    A scan of Stone Soup detections is a set, whose order of iteration changes from one process
    to the next. :func:`detections_to_points` sorts the points by ``(x, y)`` (``sort=True``),
    so that a run of a sampler on the same detections is the same whatever that order.
"""

from __future__ import annotations

import datetime
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from stonesoup.models.base import LinearModel
from stonesoup.models.measurement.linear import LinearGaussian
from stonesoup.models.transition.linear import (
    CombinedLinearGaussianTransitionModel,
)
from stonesoup.models.transition.linear import (
    ConstantVelocity as StoneSoupConstantVelocity,
)
from stonesoup.types.array import StateVector
from stonesoup.types.detection import Clutter, Detection, TrueDetection
from stonesoup.types.groundtruth import GroundTruthPath, GroundTruthState
from stonesoup.types.state import GaussianState

from smcmc import _validation as v
from smcmc.models.base import STATE_DIM, ConstantVelocity, PoissonClutterLikelihood, TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood

#: smcmc's state index of each Stone Soup state index: Stone Soup's ``[x, vx, y, vy]`` is
#: smcmc's ``[x, y, vx, vy]`` taken at ``(0, 2, 1, 3)`` (the permutation is its own inverse).
STONESOUP_ORDER = (0, 2, 1, 3)

#: The state indices Stone Soup's position measurement observes: ``x`` and ``y`` of
#: ``[x, vx, y, vy]``.
POSITION_MAPPING = (0, 2)

#: The default clock's start: a fixed, naive datetime, so that converted data do not depend on
#: when they were converted.
DEFAULT_START = datetime.datetime(2000, 1, 1)


@dataclass(frozen=True)
class Clock:
    """How smcmc's times (floats, in units) and Stone Soup's datetimes correspond.

    Parameters
    ----------
    start : datetime.datetime
        The datetime of smcmc's time 0 (default 2000-01-01 00:00, naive).
    seconds_per_unit : float
        Seconds in one of smcmc's time units (> 0, default 1). Velocities scale by it too
        (module docstring).
    """

    start: datetime.datetime = DEFAULT_START
    seconds_per_unit: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.start, datetime.datetime):
            raise ValueError(
                f"start must be a datetime.datetime, got {type(self.start).__name__}"
            )
        object.__setattr__(
            self, "seconds_per_unit", v.positive_float("seconds_per_unit", self.seconds_per_unit)
        )

    def datetime(self, t: float) -> datetime.datetime:
        """The datetime of smcmc's time ``t`` (rounded to the microsecond)."""
        x = v._as_float("time", t)
        try:
            return self.start + datetime.timedelta(seconds=x * self.seconds_per_unit)
        except OverflowError:
            raise ValueError(
                f"time {t!r} is beyond the datetimes reachable from {self.start} "
                f"({self.seconds_per_unit:g} s per unit)"
            ) from None

    def time(self, when: datetime.datetime, name: str = "timestamp") -> float:
        """smcmc's time of the datetime ``when``; ``ValueError`` naming ``name`` if ``when`` is
        not a datetime comparable with :attr:`start` (naive against aware)."""
        if not isinstance(when, datetime.datetime):
            raise ValueError(f"{name} must be a datetime.datetime, got {when!r}")
        try:
            delta = when - self.start
        except TypeError:
            raise ValueError(
                f"{name} {when} cannot be compared with the clock's start {self.start} (one is "
                "timezone-aware, the other naive): give the Clock a start of the same kind"
            ) from None
        return delta.total_seconds() / self.seconds_per_unit

    def datetimes(self, times: Iterable[float]) -> list[datetime.datetime]:
        return [self.datetime(t) for t in times]

    def times(self, whens: Iterable[datetime.datetime], name: str = "timestamps") -> np.ndarray:
        return np.array(
            [self.time(w, f"{name}[{k}]") for k, w in enumerate(whens)], dtype=np.float64
        )


DEFAULT_CLOCK = Clock()


# --- states and covariances -------------------------------------------------------------------


def state_map(clock: Clock = DEFAULT_CLOCK) -> np.ndarray:
    """``M`` with ``s = M x``: smcmc's ``[x, y, vx, vy]`` (per unit) to Stone Soup's
    ``[x, vx, y, vy]`` (per second)."""
    m = np.zeros((STATE_DIM, STATE_DIM))
    per_second = 1.0 / clock.seconds_per_unit
    for ss_index, ours in enumerate(STONESOUP_ORDER):
        m[ss_index, ours] = 1.0 if ours < 2 else per_second
    return m


def states_to_stonesoup(states, clock: Clock = DEFAULT_CLOCK) -> np.ndarray:
    """States ``(..., 4)`` in smcmc's order and units to Stone Soup's (``(..., 4)``)."""
    arr = _states("states", states)
    return arr @ state_map(clock).T


def states_from_stonesoup(states, clock: Clock = DEFAULT_CLOCK) -> np.ndarray:
    """States ``(..., 4)`` in Stone Soup's order and units to smcmc's (``(..., 4)``)."""
    arr = _states("states", states)
    return arr @ np.linalg.inv(state_map(clock)).T


def cov_to_stonesoup(cov, clock: Clock = DEFAULT_CLOCK) -> np.ndarray:
    """Covariances ``(..., 4, 4)`` in smcmc's order and units to Stone Soup's."""
    m = state_map(clock)
    return m @ _covs("cov", cov) @ m.T


def cov_from_stonesoup(cov, clock: Clock = DEFAULT_CLOCK) -> np.ndarray:
    """Covariances ``(..., 4, 4)`` in Stone Soup's order and units to smcmc's."""
    m = np.linalg.inv(state_map(clock))
    return m @ _covs("cov", cov) @ m.T


def _states(name: str, states) -> np.ndarray:
    try:
        arr = np.asarray(states, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {type(states).__name__}") from None
    if arr.ndim < 1 or arr.shape[-1] != STATE_DIM:
        raise ValueError(f"{name} must have shape (..., 4), got {arr.shape}")
    return arr


def _covs(name: str, cov) -> np.ndarray:
    try:
        arr = np.asarray(cov, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {type(cov).__name__}") from None
    if arr.ndim < 2 or arr.shape[-2:] != (STATE_DIM, STATE_DIM):
        raise ValueError(f"{name} must have shape (..., 4, 4), got {arr.shape}")
    return arr


# --- priors -----------------------------------------------------------------------------------


def prior_to_states(
    prior_mean, prior_cov, timestamp: datetime.datetime | None = None,
    clock: Clock = DEFAULT_CLOCK,
) -> list[GaussianState]:
    """smcmc's prior (``(4,)`` and ``(4, 4)``, or ``(K, 4)`` and ``(4, 4)`` / ``(K, 4, 4)``) as
    one Stone Soup ``GaussianState`` per target."""
    mean = np.asarray(prior_mean, dtype=np.float64)
    means = v.finite_array("prior_mean", mean.reshape(-1, STATE_DIM) if mean.ndim == 1 else mean,
                           (None, STATE_DIM))
    k = means.shape[0]
    cov = np.asarray(prior_cov, dtype=np.float64)
    if cov.shape == (STATE_DIM, STATE_DIM):
        cov = np.broadcast_to(cov, (k, STATE_DIM, STATE_DIM))
    if cov.shape != (k, STATE_DIM, STATE_DIM):
        raise ValueError(f"prior_cov must be (4, 4) or ({k}, 4, 4), got shape {cov.shape}")
    covs = [v.spd_matrix(f"prior_cov[{t}]", cov[t], STATE_DIM) for t in range(k)]
    ss_means = states_to_stonesoup(means, clock)
    return [
        GaussianState(StateVector(m), cov_to_stonesoup(c, clock), timestamp=timestamp)
        for m, c in zip(ss_means, covs, strict=True)
    ]


def states_to_prior(states, clock: Clock = DEFAULT_CLOCK) -> tuple[np.ndarray, np.ndarray]:
    """Stone Soup ``GaussianState`` (one target) or a sequence of them (``K`` targets) as
    smcmc's prior: ``(4,)`` and ``(4, 4)``, or ``(K, 4)`` and ``(K, 4, 4)``. Their timestamps
    are not used: smcmc's prior is of ``x_0``, one interval before the first scan."""
    one = isinstance(states, GaussianState)
    seq = [states] if one else list(_as_sequence("prior", states))
    if not seq:
        raise ValueError("prior must hold at least one GaussianState")
    means, covs = [], []
    for t, state in enumerate(seq):
        name = "prior" if one else f"prior[{t}]"
        if not isinstance(state, GaussianState):
            raise ValueError(
                f"{name} must be a stonesoup GaussianState, got {type(state).__name__}"
            )
        if state.state_vector.shape != (STATE_DIM, 1):
            raise ValueError(
                f"{name}: its state vector must be [x, vx, y, vy] (4 rows), got shape "
                f"{state.state_vector.shape}"
            )
        means.append(np.asarray(state.state_vector, dtype=np.float64)[:, 0])
        covs.append(np.asarray(state.covar, dtype=np.float64))
    mean = states_from_stonesoup(np.array(means), clock)
    cov = cov_from_stonesoup(np.array(covs), clock)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))  # exactly symmetric after the two products
    for t in range(len(seq)):
        v.spd_matrix("prior" if one else f"prior[{t}]", cov[t], STATE_DIM)
    if one:
        return mean[0], cov[0]
    return mean, cov


def _as_sequence(name: str, items) -> Iterable:
    if isinstance(items, (str, bytes)) or not isinstance(items, Iterable):
        raise ValueError(f"{name} must be a sequence, got {type(items).__name__}")
    return items


# --- models -----------------------------------------------------------------------------------


def position_measurement_model(meas_cov) -> LinearGaussian:
    """Stone Soup's measurement model of smcmc's points: the position ``[x, y]`` of
    ``[x, vx, y, vy]`` with covariance ``meas_cov`` (``Sigma``)."""
    cov = v.spd_matrix("meas_cov", meas_cov, 2)
    return LinearGaussian(ndim_state=STATE_DIM, mapping=POSITION_MAPPING, noise_covar=cov)


def position_rows(measurement_model, name: str = "measurement_model") -> tuple[int, int]:
    """The rows ``(jx, jy)`` of a measurement vector that hold ``x`` and ``y``.

    ``measurement_model`` must be linear, of a 4-dimensional state, with two rows selecting the
    state indices 0 and 2 (``x`` and ``y`` of ``[x, vx, y, vy]``); ``ValueError`` naming
    ``name`` otherwise.
    """
    want = (
        "a linear model of the position alone, e.g. LinearGaussian(ndim_state=4, "
        "mapping=(0, 2), noise_covar=Sigma)"
    )
    if not isinstance(measurement_model, LinearModel):
        raise ValueError(f"{name} must be {want}; got {type(measurement_model).__name__}")
    try:
        h = np.asarray(measurement_model.matrix(), dtype=np.float64)
    except Exception as exc:  # a model that cannot give its matrix is not one we can read
        raise ValueError(f"{name}: cannot read its matrix ({exc}); it must be {want}") from None
    if h.shape != (2, STATE_DIM):
        raise ValueError(f"{name} must be {want}; its matrix has shape {h.shape}")
    rows = []
    for index in POSITION_MAPPING:
        unit = np.zeros(STATE_DIM)
        unit[index] = 1.0
        match = [j for j in range(2) if np.array_equal(h[j], unit)]
        if not match:
            raise ValueError(
                f"{name} must be {want}; its matrix {h.tolist()} does not observe state index "
                f"{index} alone"
            )
        rows.append(match[0])
    return rows[0], rows[1]


def meas_cov_of(measurement_model, name: str = "measurement_model") -> np.ndarray:
    """``Sigma`` of a position measurement model, in ``[x, y]`` order."""
    jx, jy = position_rows(measurement_model, name)
    try:
        r = np.asarray(measurement_model.covar(), dtype=np.float64)
    except Exception as exc:
        raise ValueError(f"{name}: cannot read its noise covariance ({exc})") from None
    idx = [jx, jy]
    return v.spd_matrix(f"{name} noise covariance", r[np.ix_(idx, idx)], 2)


def transition_model(
    motion: ConstantVelocity, clock: Clock = DEFAULT_CLOCK, *, seed: int | None = None
) -> CombinedLinearGaussianTransitionModel:
    r"""smcmc's near-constant-velocity motion as Stone Soup's transition model:
    ``ConstantVelocity(q)`` in ``x`` and in ``y`` with ``q = sigma_x^2 / s^3``, ``s`` the
    seconds per unit (the same ``Q`` in the module docstring's units).

    ``seed`` seeds the model's own noise draws (``function(..., noise=True)``, which Stone
    Soup's ground truth simulators call): without it they come from fresh entropy every run,
    whatever seed the simulator has.
    """
    if not isinstance(motion, ConstantVelocity):
        raise ValueError(f"motion must be a ConstantVelocity, got {type(motion).__name__}")
    if seed is not None:
        seed = v.nonnegative_int("seed", seed)
    q = motion.sigma_x**2 / clock.seconds_per_unit**3
    return CombinedLinearGaussianTransitionModel(
        [StoneSoupConstantVelocity(q), StoneSoupConstantVelocity(q)], seed=seed
    )


def motion_from_stonesoup(
    transition, clock: Clock = DEFAULT_CLOCK, dt: float = 1.0
) -> ConstantVelocity:
    """Stone Soup's ``CombinedLinearGaussianTransitionModel([ConstantVelocity(q),
    ConstantVelocity(q)])`` as smcmc's motion model (``dt``: the interval before the first
    scan, in units)."""
    want = (
        "CombinedLinearGaussianTransitionModel([ConstantVelocity(q), ConstantVelocity(q)]) "
        "with one q for x and y (smcmc's near-constant-velocity motion)"
    )
    models = getattr(transition, "model_list", None)
    if not isinstance(transition, CombinedLinearGaussianTransitionModel) or models is None:
        raise ValueError(f"transition_model must be {want}; got {type(transition).__name__}")
    if len(models) != 2 or not all(
        type(m) is StoneSoupConstantVelocity for m in models
    ):
        got = [type(m).__name__ for m in models]
        raise ValueError(f"transition_model must be {want}; got models {got}")
    q = [float(m.noise_diff_coeff) for m in models]
    if q[0] != q[1]:
        raise ValueError(f"transition_model must be {want}; got q = {q[0]:g} and {q[1]:g}")
    q_x = v.positive_float("transition_model noise_diff_coeff", q[0])
    return ConstantVelocity(dt=dt, sigma_x=math.sqrt(q_x * clock.seconds_per_unit**3))


def tracking_model(
    transition,
    measurement_model,
    *,
    lambda_target,
    lambda_clutter: float,
    clutter_area: float,
    clock: Clock = DEFAULT_CLOCK,
    dt: float = 1.0,
) -> TrackingModel:
    """smcmc's model from Stone Soup's transition and measurement models and the Poisson rates.

    Parameters
    ----------
    transition : CombinedLinearGaussianTransitionModel
        Two ``ConstantVelocity(q)`` with one ``q`` (:func:`motion_from_stonesoup`).
    measurement_model : LinearGaussian
        The position measurement (:func:`position_rows`); its noise covariance is ``Sigma``.
    lambda_target : float or sequence of float
        Target points per scan ``lambda_X``; a sequence of ``K > 1`` rates gives the
        ``K``-target superposition model (:class:`~smcmc.models.MultiTargetLikelihood`).
    lambda_clutter, clutter_area : float
        Clutter points per scan ``lambda_C`` over the area ``A_C``.
    dt : float
        The interval before the first scan, in units.
    """
    motion = motion_from_stonesoup(transition, clock, dt)
    sigma = meas_cov_of(measurement_model)
    rates = np.atleast_1d(np.asarray(lambda_target, dtype=np.float64))
    if rates.ndim != 1 or rates.size < 1:
        raise ValueError(f"lambda_target must be a rate or one per target, got {lambda_target!r}")
    if rates.size == 1 and np.ndim(lambda_target) == 0:
        meas = PoissonClutterLikelihood(float(rates[0]), lambda_clutter, clutter_area, sigma)
    else:
        meas = MultiTargetLikelihood(rates, sigma, lambda_clutter, clutter_area)
    return TrackingModel(motion, meas)


# --- detections -------------------------------------------------------------------------------


def detections_to_points(
    detections: Iterable[Detection],
    *,
    measurement_model=None,
    sort: bool = True,
    name: str = "detections",
) -> np.ndarray:
    """The ``(M, 2)`` points ``[x, y]`` of a scan of Stone Soup detections.

    Each detection is read through its own measurement model (:func:`position_rows`), or
    ``measurement_model`` where it has none. With ``sort`` the points are sorted by ``(x, y)``
    (module docstring). ``ValueError`` naming ``name`` for anything that is not a detection of
    the position: a wrong-dimension state vector, a non-linear model, a non-finite value.
    """
    dets = list(detections)
    if not dets:
        return np.empty((0, 2))
    if not all(isinstance(d, Detection) for d in dets):
        i, d = next((i, d) for i, d in enumerate(dets) if not isinstance(d, Detection))
        raise ValueError(f"{name}: item {i} is a {type(d).__name__}, not a stonesoup Detection")
    models = [d.measurement_model for d in dets]
    vecs = [d.state_vector for d in dets]
    first = models[0]
    if all(m is first for m in models):
        # The common case, one model for the whole scan: no index lists.
        groups = [(first, None)]
    else:
        by_model: dict[int, tuple] = {}
        for i, m in enumerate(models):
            by_model.setdefault(id(m), (m, []))[1].append(i)
        groups = [(m, np.array(idx)) for m, idx in by_model.values()]
    pts = np.empty((len(dets), 2))
    for model, idx in groups:
        if model is None:
            if measurement_model is None:
                raise ValueError(
                    f"{name}: a detection has no measurement_model; give the detections one, "
                    "or pass measurement_model="
                )
            model = measurement_model
        jx, jy = position_rows(model, f"{name}: a detection's measurement model")
        if idx is None:
            block = _stack_columns(vecs, dets, name)
        else:
            block = _stack_columns([vecs[i] for i in idx], [dets[i] for i in idx], name)
        if block.shape[0] != 2:
            raise ValueError(
                f"{name}: a detection's state vector has {block.shape[0]} rows; its measurement "
                "model measures 2 (the position [x, y])"
            )
        rows = slice(None) if idx is None else idx
        pts[rows, 0] = block[jx]
        pts[rows, 1] = block[jy]
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{name}: a detection's state vector holds NaN or infinity")
    if sort:
        pts = _sorted_points(pts)
    return pts


def _sorted_points(pts: np.ndarray) -> np.ndarray:
    """``pts`` sorted by ``(x, y)``: by ``x`` alone (twice as fast as a two-key sort), and by
    both keys only where two points share an ``x``."""
    out = pts[np.argsort(pts[:, 0], kind="stable")]
    if np.any(out[1:, 0] == out[:-1, 0]):
        out = pts[np.lexsort((pts[:, 1], pts[:, 0]))]
    return out


def _stack_columns(vecs: list, dets: list, name: str) -> np.ndarray:
    """The state vectors, columns ``(n_rows, 1)``, side by side: ``(n_rows, len(vecs))``."""
    try:
        block = np.concatenate(vecs, axis=1)
    except ValueError:
        block = None
    if block is not None and block.ndim == 2 and block.shape[1] == len(vecs):
        return np.asarray(block, dtype=np.float64)
    # Only on failure: find the culprit, to name it.
    shape = np.shape(vecs[0])
    for s, d in zip(vecs, dets, strict=True):
        if np.shape(s) != shape or len(shape) != 2 or shape[1] != 1:
            raise ValueError(
                f"{name}: a detection at {d.timestamp} has a state vector of shape "
                f"{np.shape(s)} (others: {shape}); each must be a column [x, y] of its "
                "measurement model's 2 rows"
            )
    raise ValueError(f"{name}: state vectors of shape {shape}; each must be (2, 1)")


def points_to_detections(
    points,
    timestamp: datetime.datetime | None,
    measurement_model,
    *,
    origins=None,
    paths: Sequence[GroundTruthPath] | None = None,
    name: str = "points",
) -> set[Detection]:
    """A scan's ``(M, 2)`` points as Stone Soup detections at ``timestamp``.

    Without ``origins`` each point is a ``Detection``; with ``origins`` (``(M,)`` integers,
    ``-1`` for clutter and ``t >= 0`` for target ``t``) a ``Clutter`` or a ``TrueDetection`` of
    ``paths[t]``.
    """
    pts = v.points_array(name, points)
    jx, jy = position_rows(measurement_model)
    meas = np.empty((pts.shape[0], 2, 1))
    meas[:, jx, 0] = pts[:, 0]
    meas[:, jy, 0] = pts[:, 1]
    if origins is None:
        return {
            Detection(m.view(StateVector), timestamp=timestamp,
                      measurement_model=measurement_model)
            for m in meas
        }
    orig = np.asarray(origins)
    if orig.shape != (pts.shape[0],) or orig.dtype.kind not in "iu":
        raise ValueError(
            f"origins of {name} must be {pts.shape[0]} integers (-1: clutter, t: target t), got "
            f"shape {orig.shape} and dtype {orig.dtype}"
        )
    if paths is None:
        paths = []
    n_paths = len(paths)
    if orig.size and (orig.min() < -1 or orig.max() >= n_paths):
        raise ValueError(
            f"origins of {name} must lie in -1 .. {n_paths - 1} (one ground truth path per "
            f"target, {n_paths} given), got {orig.min()} .. {orig.max()}"
        )
    out: set[Detection] = set()
    for m, o in zip(meas, orig.tolist(), strict=True):
        sv = m.view(StateVector)
        if o < 0:
            out.add(Clutter(sv, timestamp=timestamp, measurement_model=measurement_model))
        else:
            out.add(TrueDetection(sv, timestamp=timestamp, measurement_model=measurement_model,
                                  groundtruth_path=paths[o]))
    return out


def scan_times(n_scans: int, times=None, dt: float = 1.0) -> np.ndarray:
    """smcmc's scan times: ``times`` validated, or ``(k + 1) dt`` for ``k = 0 .. n - 1``
    (module docstring)."""
    if times is None:
        step = v.positive_float("dt", dt)
        return step * np.arange(1, n_scans + 1, dtype=np.float64)
    t = v.finite_array("times", times, (n_scans,))
    if np.any(np.diff(t) <= 0):
        raise ValueError("times must be strictly increasing")
    return t


def scans_to_detections(
    scans: Sequence,
    times=None,
    *,
    measurement_model,
    dt: float = 1.0,
    clock: Clock = DEFAULT_CLOCK,
    origins: Sequence | None = None,
    paths: Sequence[GroundTruthPath] | None = None,
) -> list[tuple[datetime.datetime, set[Detection]]]:
    """smcmc's scans (a sequence of ``(M_k, 2)`` arrays) as a Stone Soup detection feed: one
    ``(datetime, set of Detection)`` per scan, which any Stone Soup tracker (and
    :class:`~smcmc.interop.stonesoup.SMCMCTracker`) takes as its ``detector``.

    ``times`` (smcmc's, or ``None``: ``(k + 1) dt``) become datetimes through ``clock``.
    ``origins`` (one ``(M_k,)`` integer array per scan, ``-1`` for clutter, ``t`` for target
    ``t``) and ``paths`` make ``Clutter`` and ``TrueDetection`` objects
    (:func:`points_to_detections`).
    """
    scans = list(_as_sequence("scans", scans))
    t = scan_times(len(scans), times, dt)
    if origins is not None and len(origins) != len(scans):
        raise ValueError(f"origins must hold one array per scan ({len(scans)}), got {len(origins)}")
    position_rows(measurement_model)
    feed = []
    for k, scan in enumerate(scans):
        when = clock.datetime(t[k])
        dets = points_to_detections(
            scan, when, measurement_model,
            origins=None if origins is None else origins[k], paths=paths, name=f"scans[{k}]",
        )
        feed.append((when, dets))
    return feed


def detections_to_scans(
    feed: Iterable[tuple[datetime.datetime, Iterable[Detection]]],
    *,
    measurement_model=None,
    clock: Clock = DEFAULT_CLOCK,
    sort: bool = True,
) -> tuple[list[np.ndarray], np.ndarray]:
    """A Stone Soup detection feed (a ``DetectionReader`` or any iterable of
    ``(datetime, set of Detection)``) as smcmc's scans and times: ``(list of (M_k, 2) arrays,
    (T,) times)``. The feed's times must be strictly increasing."""
    scans, whens = [], []
    for k, item in enumerate(_as_sequence("detections", feed)):
        when, dets = _scan_item(item, k)
        if whens and not when > whens[-1]:
            raise ValueError(
                f"detections: times must be strictly increasing; scan {k} at {when} is not "
                f"after scan {k - 1} at {whens[-1]}"
            )
        whens.append(when)
        scans.append(detections_to_points(dets, measurement_model=measurement_model, sort=sort,
                                          name=f"detections of scan {k} ({when})"))
    return scans, clock.times(whens, "detection times")


def _scan_item(item, k: int) -> tuple[datetime.datetime, Iterable[Detection]]:
    try:
        when, dets = item
    except (TypeError, ValueError):
        raise ValueError(
            f"detections: scan {k} must be a (datetime, set of Detection) pair, got "
            f"{type(item).__name__}"
        ) from None
    if not isinstance(when, datetime.datetime):
        raise ValueError(f"detections: the time of scan {k} must be a datetime, got {when!r}")
    return when, dets


# --- ground truth -----------------------------------------------------------------------------


def truth_to_paths(
    truth, times=None, *, dt: float = 1.0, clock: Clock = DEFAULT_CLOCK
) -> list[GroundTruthPath]:
    """smcmc's truth, ``(T, 4)`` (one target) or ``(T, K, 4)``, as one Stone Soup
    ``GroundTruthPath`` per target (in target order), states in Stone Soup's order and units at
    the scans' datetimes (``times`` as in :func:`scans_to_detections`)."""
    arr = np.asarray(truth, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[:, None, :]
    arr = v.finite_array("truth", arr, (None, None, STATE_DIM))
    whens = clock.datetimes(scan_times(arr.shape[0], times, dt))
    ss = states_to_stonesoup(arr, clock)
    paths = []
    for t in range(arr.shape[1]):
        states = [
            GroundTruthState(StateVector(ss[k, t]), timestamp=whens[k], metadata={"target": t})
            for k in range(arr.shape[0])
        ]
        paths.append(GroundTruthPath(states))
    return paths


def paths_to_truth(
    paths: Iterable[GroundTruthPath], times=None, *, clock: Clock = DEFAULT_CLOCK
) -> tuple[np.ndarray, np.ndarray]:
    """Stone Soup ground truth paths as smcmc's truth: ``((T, K, 4), (T,) times)``.

    ``times`` (datetimes) are the scans to read; by default every timestamp of any path, in
    order. Every path must have a state at every one of them. A sequence keeps its order as the
    target order; a set is ordered by each path's first timestamp and first state, so that the
    order does not depend on the set's. One target's truth is ``truth[:, 0]``.
    """
    if isinstance(paths, GroundTruthPath):
        paths = [paths]
    items = list(_as_sequence("paths", paths))
    if not items:
        raise ValueError("paths must hold at least one GroundTruthPath")
    for i, p in enumerate(items):
        if not isinstance(p, GroundTruthPath):
            raise ValueError(f"paths[{i}] must be a GroundTruthPath, got {type(p).__name__}")
        if len(p) == 0:
            raise ValueError(f"paths[{i}] (id {p.id}) has no states")
        for s in p.states:
            if s.timestamp is None:
                raise ValueError(f"paths[{i}] (id {p.id}) has a state without a timestamp")
    if not isinstance(paths, Sequence):
        items.sort(key=lambda p: (p.states[0].timestamp,
                                  tuple(np.asarray(p.states[0].state_vector).ravel())))
    if times is None:
        whens = sorted({s.timestamp for p in items for s in p.states})
    else:
        whens = list(times)
        if any(not b > a for a, b in itertools.pairwise(whens)):
            raise ValueError("times must be strictly increasing")
    out = np.empty((len(whens), len(items), STATE_DIM))
    for i, p in enumerate(items):
        by_time = {s.timestamp: s for s in p.states}
        for k, when in enumerate(whens):
            state = by_time.get(when)
            if state is None:
                raise ValueError(
                    f"paths[{i}] (id {p.id}) has no state at {when} (scan {k}); smcmc's truth "
                    "needs every target at every scan"
                )
            sv = np.asarray(state.state_vector, dtype=np.float64)
            if sv.shape != (STATE_DIM, 1):
                raise ValueError(
                    f"paths[{i}] (id {p.id}): the state at {when} has shape {sv.shape}, not "
                    "[x, vx, y, vy] (4, 1)"
                )
            out[k, i] = sv[:, 0]
    return states_from_stonesoup(out, clock), clock.times(whens, "path timestamps")
