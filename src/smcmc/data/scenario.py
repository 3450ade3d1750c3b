"""The paper's scenario: configuration, simulation of the truth and of the scans."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import limits, seeds
from smcmc.models.base import (
    MEAS_DIM,
    STATE_DIM,
    ConstantVelocity,
    PoissonClutterLikelihood,
    TrackingModel,
)
from smcmc.models.clutter_map import ClutterMap, MappedClutterLikelihood
from smcmc.models.superposition import MultiTargetLikelihood, per_target

#: Attempts at drawing a trajectory that stays inside the clutter region before giving up.
MAX_TRUTH_ATTEMPTS = 1000
#: Defaults of the clutter-cluster fields of :class:`ScenarioConfig` (the cluster is off).
CLUSTER_DEFAULTS: dict[str, Any] = {
    "cluster_rate": 0.0,
    "cluster_offset": 3.0,
    "cluster_sd": 1.0,
    "cluster_angle": None,
}
#: The default ``initial_state`` (one target).
DEFAULT_INITIAL_STATE = (-10.0, -10.0, 1.0, 1.0)


@dataclass(frozen=True)
class ScenarioConfig:
    r"""Parameters of a simulated scenario; the defaults are the paper's (Section "Parameters").

    Parameters
    ----------
    n_steps : int
        Number of scans ``T`` (20).
    dt : float
        Sampling interval ``T_s`` (1).
    sigma_x : float
        Process noise intensity :math:`\sigma_x` (0.5).
    lambda_target, lambda_clutter : float
        Mean target and clutter points per scan, :math:`\lambda_X = 500`, :math:`\lambda_C = 2000`.
    clutter_area : float
        :math:`A_C = 4 \cdot 10^4`: clutter is uniform over the square of this area centred on
        ``clutter_center`` (so ``[-100, 100]^2`` by default).
    clutter_center : tuple of float
        Centre of the clutter square, ``(0, 0)``.
    meas_cov : array_like (2, 2)
        :math:`\Sigma = I`.
    initial_state : array_like (4,)
        The true state ``x_0`` one interval before the first scan: ``(-10, -10, 1, 1)``, so the
        target crosses the centre of the region diagonally at unit speed.
    prior_cov : array_like (4, 4)
        Covariance of the prior of ``x_0``, ``diag(1, 1, 0.1, 0.1)``; the prior mean is
        ``initial_state``. The filters draw their initial particles from this prior.
    cluster_rate : float
        Mean points per scan of a *clutter cluster near the track* (a decoy), Poisson like the
        other counts; 0 (the default) switches it off. Not part of :attr:`model`: the tracker's
        likelihood knows only uniform clutter, as with real sea or ground clutter.
    cluster_offset : float
        Distance of the cluster's centre from the true target position, in measurement
        standard deviations: the centre is :math:`Hx_k + d\,L u`, with :math:`d` this value,
        :math:`L` the Cholesky factor of :math:`\Sigma` and :math:`u` a unit vector, so its
        Mahalanobis distance under :math:`\Sigma` is :math:`d` (:math:`d \sigma_z` when
        :math:`\Sigma = \sigma_z^2 I`). Default 3.
    cluster_sd : float
        Spread of the cluster in the same units: its points are :math:`N(\text{centre},
        s^2 \Sigma)` with :math:`s` this value (default 1: shaped like the target's own points).
    cluster_angle : float or None
        Direction of :math:`u` in radians, ``(cos, sin)``; the same at every scan, so the
        cluster follows the target. ``None`` (default): drawn uniformly once per scenario from
        the scenario's cluster stream.
    clutter_map : ClutterMap, dict or None
        A clutter map (:class:`smcmc.models.ClutterMap`, or its :meth:`~smcmc.models.clutter_map.
        ClutterMap.to_dict` record): clutter is then drawn from the map (a Poisson count of mean
        :math:`\int c\, dA`, points by cell), the truth stays inside the map's extent, and
        :attr:`model` uses :class:`~smcmc.models.MappedClutterLikelihood`. The map fixes
        ``lambda_clutter``, ``clutter_area`` and ``clutter_center`` (its count, the area and
        centre of its extent): they are set to those values, and giving them other values than
        their defaults is an error. Target (and cluster) points outside the map's extent are
        dropped, as a sensor reports only inside its coverage. ``None`` (default): uniform
        clutter.
    n_targets : int
        Number of targets ``K`` (default 1). With ``K > 1`` the scans are the superposition of
        ``K`` Poisson target processes and the clutter (Gilholm et al. 2005), :attr:`model` uses
        :class:`~smcmc.models.MultiTargetLikelihood`, and the per-target fields are:
        ``initial_states`` (required), ``lambda_target`` (a scalar or ``K`` rates, stored as
        ``(K,)``), ``meas_cov`` (``(2, 2)`` or ``(K, 2, 2)``, stored as ``(K, 2, 2)``) and
        ``prior_cov`` (``(4, 4)`` or ``(K, 4, 4)``, stored as ``(K, 4, 4)``). ``initial_state``
        does not apply (it is ``None``) and the clutter cluster is refused.
    initial_states : array_like (K, 4) or None
        The true ``x_0`` of every target (``K > 1``); also the prior means. With ``K = 1`` a
        ``(1, 4)`` array is accepted and stored as ``initial_state``. Default ``None``.
    truth_noise : bool
        ``True`` (default): the truth is simulated from the motion model, with process noise
        :math:`\sigma_x`. ``False``: the truth is the *nominal* trajectory, the straight
        constant-velocity line :math:`x_k = A x_{k-1}` from ``x_0`` (no draw); the tracker's
        motion model (:attr:`model`, with its :math:`\sigma_x`) is the same either way. The
        ``crossing`` and ``parallel`` presets (:mod:`smcmc.data.presets`) use ``False``, so that
        their geometry is what their names say (DESIGN.md, "Many targets").

    Notes
    -----
    :func:`simulate` keeps only trajectories whose positions stay inside the clutter square,
    shrunk by a margin of 5 measurement standard deviations, so that every target point could
    also have been clutter; with the defaults a redraw is needed in well under 1% of seeds.
    Cluster points may fall outside the square. A nominal truth (``truth_noise=False``) that
    leaves that region is an error. With several targets each target's trajectory is drawn
    (and redrawn) on its own, inside its own margin.

    :meth:`to_dict` leaves out ``n_targets``, ``initial_states`` and ``truth_noise`` while they
    hold their defaults, so the record of a one-target scenario is what it was before they
    existed.
    """

    n_steps: int = 20
    dt: float = 1.0
    sigma_x: float = 0.5
    lambda_target: float = 500.0
    lambda_clutter: float = 2000.0
    clutter_area: float = 4.0e4
    clutter_center: tuple[float, float] = (0.0, 0.0)
    meas_cov: np.ndarray = field(default_factory=lambda: np.eye(2))
    initial_state: np.ndarray = field(default_factory=lambda: np.array([-10.0, -10.0, 1.0, 1.0]))
    prior_cov: np.ndarray = field(default_factory=lambda: np.diag([1.0, 1.0, 0.1, 0.1]))
    cluster_rate: float = 0.0
    cluster_offset: float = 3.0
    cluster_sd: float = 1.0
    cluster_angle: float | None = None
    clutter_map: Any = None
    n_targets: int = 1
    initial_states: Any = None
    truth_noise: bool = True

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.clutter_map is not None:
            self._apply_clutter_map()
        set_(self, "n_targets", v.positive_int("n_targets", self.n_targets))
        if not isinstance(self.truth_noise, (bool, np.bool_)):
            raise ValueError(f"truth_noise must be True or False, got {self.truth_noise!r}")
        set_(self, "truth_noise", bool(self.truth_noise))
        set_(self, "n_steps", v.positive_int("n_steps", self.n_steps))
        set_(self, "cluster_rate", v.nonnegative_float("cluster_rate", self.cluster_rate))
        set_(self, "cluster_offset", v.nonnegative_float("cluster_offset", self.cluster_offset))
        set_(self, "cluster_sd", v.positive_float("cluster_sd", self.cluster_sd))
        if self.cluster_angle is not None:
            angle = v.finite_array("cluster_angle", self.cluster_angle, ())
            set_(self, "cluster_angle", float(angle))
        center = v.bounded_array(
            "clutter_center", v.finite_array("clutter_center", self.clutter_center, (2,))
        )
        set_(self, "clutter_center", (float(center[0]), float(center[1])))
        if self.n_targets > 1:
            self._post_init_many()
            return
        self._fold_initial_states()
        state = v.finite_array("initial_state", self.initial_state, (STATE_DIM,))
        set_(self, "initial_state", v.bounded_array("initial_state", state))
        prior_cov = v.spd_matrix("prior_cov", self.prior_cov, STATE_DIM)
        set_(self, "prior_cov", v.bounded_array("prior_cov", prior_cov))
        # The model objects validate the remaining fields and name them in their errors.
        if self.clutter_map is None:
            meas = PoissonClutterLikelihood(
                self.lambda_target, self.lambda_clutter, self.clutter_area, self.meas_cov
            )
        else:
            meas = MappedClutterLikelihood(self.lambda_target, self.clutter_map, self.meas_cov)
        model = TrackingModel(ConstantVelocity(self.dt, self.sigma_x), meas)
        set_(self, "dt", model.motion.dt)
        set_(self, "sigma_x", model.motion.sigma_x)
        set_(self, "lambda_target", model.measurement.lambda_target)
        set_(self, "lambda_clutter", model.measurement.lambda_clutter)
        set_(self, "clutter_area", model.measurement.clutter_area)
        set_(self, "meas_cov", model.measurement.meas_cov)
        set_(self, "_model", model)

    def _fold_initial_states(self) -> None:
        """One target: ``initial_states`` of shape (1, 4) becomes ``initial_state``."""
        set_ = object.__setattr__
        if self.initial_state is None:
            set_(self, "initial_state", np.array(DEFAULT_INITIAL_STATE))
        if self.initial_states is None:
            return
        states = v.finite_array("initial_states", self.initial_states, (1, STATE_DIM))
        if not _is_default_state(self.initial_state) and not np.array_equal(
            np.asarray(self.initial_state, dtype=float), states[0]
        ):
            raise ValueError(
                "initial_states: gives the one target's initial state, and so does "
                "initial_state; give one of them"
            )
        set_(self, "initial_state", states[0])
        set_(self, "initial_states", None)

    def _post_init_many(self) -> None:
        """The fields of ``K > 1`` targets (see the class docstring)."""
        set_ = object.__setattr__
        k = self.n_targets
        if self.cluster_rate != 0.0:
            raise ValueError(
                f"cluster_rate: the clutter cluster (a decoy that follows one target) applies "
                f"only with n_targets = 1, got n_targets = {k}; leave cluster_rate at 0"
            )
        if self.initial_state is not None and not _is_default_state(self.initial_state):
            raise ValueError(
                f"initial_state: applies only with n_targets = 1; with n_targets = {k} give "
                f"initial_states, one state per target, shape ({k}, {STATE_DIM})"
            )
        set_(self, "initial_state", None)
        if self.initial_states is None:
            raise ValueError(
                f"initial_states: n_targets = {k} needs one initial state per target, shape "
                f"({k}, {STATE_DIM}); got none"
            )
        states = v.finite_array("initial_states", self.initial_states, (k, STATE_DIM))
        set_(self, "initial_states", v.bounded_array("initial_states", states))
        lam = _per_target("lambda_target", self.lambda_target, k, ())
        for t in range(k):
            v.positive_float(f"lambda_target[{t}]", float(lam[t]))
        covs = _per_target("meas_cov", self.meas_cov, k, (MEAS_DIM, MEAS_DIM))
        covs = np.stack([v.spd_matrix(f"meas_cov[{t}]", covs[t], MEAS_DIM) for t in range(k)])
        priors = _per_target("prior_cov", self.prior_cov, k, (STATE_DIM, STATE_DIM))
        priors = np.stack(
            [
                v.bounded_array(f"prior_cov[{t}]", v.spd_matrix(f"prior_cov[{t}]", p, STATE_DIM))
                for t, p in enumerate(priors)
            ]
        )
        priors.setflags(write=False)
        set_(self, "prior_cov", priors)
        meas = MultiTargetLikelihood(
            lam, covs, self.lambda_clutter, self.clutter_area, self.clutter_map
        )
        model = TrackingModel(ConstantVelocity(self.dt, self.sigma_x), meas)
        set_(self, "dt", model.motion.dt)
        set_(self, "sigma_x", model.motion.sigma_x)
        set_(self, "lambda_target", meas.lambda_targets)
        set_(self, "lambda_clutter", meas.lambda_clutter)
        set_(self, "clutter_area", meas.clutter_area)
        set_(self, "meas_cov", meas.meas_covs)
        set_(self, "_model", model)

    def _apply_clutter_map(self) -> None:
        """Validate :attr:`clutter_map` and set the clutter fields it fixes."""
        cmap = self.clutter_map
        if isinstance(cmap, dict):
            cmap = ClutterMap.from_dict(cmap)
        if not isinstance(cmap, ClutterMap):
            raise ValueError(
                f"clutter_map must be a ClutterMap (or its to_dict record), got "
                f"{type(cmap).__name__}"
            )
        implied = {
            "lambda_clutter": cmap.expected_count,
            "clutter_area": cmap.area,
            "clutter_center": cmap.center,
        }
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        for name, val in implied.items():
            given = getattr(self, name)
            same = tuple(given) == val if name == "clutter_center" else given == val
            if not same and given != defaults[name]:
                raise ValueError(
                    f"{name}: does not apply with a clutter_map, which fixes it ({val!r}); "
                    "leave it out"
                )
            object.__setattr__(self, name, val)
        object.__setattr__(self, "clutter_map", cmap)

    @property
    def model(self) -> TrackingModel:
        """The :class:`~smcmc.models.TrackingModel` these parameters define."""
        return self._model  # type: ignore[attr-defined]

    @property
    def clutter_bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the clutter square."""
        if self.clutter_map is not None:
            return self.clutter_map.extent
        h = 0.5 * math.sqrt(self.clutter_area)
        cx, cy = self.clutter_center
        return cx - h, cx + h, cy - h, cy + h

    @property
    def prior_mean(self) -> np.ndarray:
        """Mean of the prior of ``x_0``: the initial state, ``(4,)``; ``(K, 4)``, the initial
        states, with ``K > 1`` targets."""
        return self.initial_state if self.n_targets == 1 else self.initial_states

    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/TOML-ready values of every field.

        The ``cluster_*`` fields are left out while all of them hold their defaults, so that
        the dictionary (and every study hash and archive built from it) of a scenario without
        a cluster is what it was before those fields existed. So are ``n_targets`` (1),
        ``initial_states`` (``None``) and ``truth_noise`` (``True``) at their defaults, and
        ``initial_state`` with several targets (where it does not apply).
        """
        out: dict[str, Any] = {}
        default_cluster = all(getattr(self, k) == d for k, d in CLUSTER_DEFAULTS.items())
        for f in dataclasses.fields(self):
            val = getattr(self, f.name)
            if default_cluster and f.name in CLUSTER_DEFAULTS:
                continue
            if f.name in _NEW_DEFAULTS and val == _NEW_DEFAULTS[f.name]:
                continue
            if val is None and f.name in ("initial_state", "initial_states"):
                continue
            if f.name == "clutter_map":
                # Left out without a map, so that older dictionaries and hashes are unchanged.
                if val is not None:
                    out[f.name] = val.to_dict()
                continue
            out[f.name] = (
                val.tolist()
                if isinstance(val, np.ndarray)
                else (list(val) if isinstance(val, tuple) else val)
            )
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ScenarioConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error naming them."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown scenario parameter(s): {', '.join(unknown)}")
        return cls(**data)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ScenarioConfig):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]


#: Fields left out of :meth:`ScenarioConfig.to_dict` at these values (added after the record's
#: format was fixed); ``initial_states`` is left out when ``None``.
_NEW_DEFAULTS: dict[str, Any] = {"n_targets": 1, "truth_noise": True}


def _is_default_state(value: Any) -> bool:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.shape == (STATE_DIM,) and np.array_equal(arr, DEFAULT_INITIAL_STATE)


def _per_target(name: str, value: Any, k: int, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as ``(k, *shape)`` floats, one for all targets broadcast; named errors."""
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {value!r}") from None
    arr = per_target(name, value, k, shape)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values (found NaN or infinity)")
    return arr


@dataclass(frozen=True)
class Scenario:
    """A simulated (or loaded) tracking problem.

    Attributes
    ----------
    model : TrackingModel
    scans : tuple of ndarray
        ``scans[k]`` is the ``(M_k, 2)`` array of scan ``k + 1`` (target and clutter shuffled).
    prior_mean, prior_cov : ndarray
        Prior of ``x_0``, one interval before the first scan: ``(4,)`` and ``(4, 4)``; with
        ``K`` targets (a :class:`~smcmc.models.MultiTargetLikelihood`) ``(K, 4)`` and
        ``(K, 4, 4)``, one prior per target.
    truth : ndarray or None
        ``(T, 4)`` true states ``x_1 .. x_T``; ``(T, K, 4)`` with ``K`` targets.
    times : ndarray or None
        ``(T,)`` scan times; ``None`` means scans ``model.motion.dt`` apart.
    n_target : ndarray or None
        ``(T,)`` number of target points in each scan (simulation only); ``(T, K)`` with ``K``
        targets, one count per target.
    config : ScenarioConfig or None
        The parameters that generated it, when simulated.
    """

    model: TrackingModel
    scans: tuple[np.ndarray, ...]
    prior_mean: np.ndarray
    prior_cov: np.ndarray
    truth: np.ndarray | None = None
    times: np.ndarray | None = None
    n_target: np.ndarray | None = None
    config: ScenarioConfig | None = None

    @property
    def n_steps(self) -> int:
        return len(self.scans)

    @property
    def n_points(self) -> np.ndarray:
        """``(T,)`` number of points ``M_k`` in every scan."""
        return np.array([s.shape[0] for s in self.scans], dtype=np.int64)


def simulate(config: ScenarioConfig | None = None, seed: seeds.SeedLike = 0) -> Scenario:
    """Simulate the truth and the scans of ``config`` (paper, Section "Results").

    With ``K = config.n_targets > 1`` every scan is the superposition of a Poisson
    (:math:`\\lambda_t`) count of points around :math:`Hx_t` with covariance :math:`\\Sigma_t`
    for each target ``t`` and of the clutter, shuffled. Target 0 and the clutter are drawn from
    the streams of the one-target scenario, each further target from streams of its own
    (``TRUTH, t`` and ``MEASUREMENTS, k, t``), so that the points of target 0 and the clutter of
    a ``K``-target scenario are those of the one-target scenario of target 0 (only their
    shuffled order differs).

    Parameters
    ----------
    config : ScenarioConfig, optional
        Defaults to the paper's scenario.
    seed : int, SeedSequence or Generator
        The same seed gives the same scenario, bit for bit.

    Returns
    -------
    Scenario
        With ``K > 1``: ``truth`` ``(T, K, 4)``, ``n_target`` ``(T, K)``, ``prior_mean``
        ``(K, 4)`` and ``prior_cov`` ``(K, 4, 4)``.
    """
    config = ScenarioConfig() if config is None else config
    if not isinstance(config, ScenarioConfig):
        raise ValueError(f"config must be a ScenarioConfig, got {type(config).__name__}")
    check_simulation(config)
    base = seeds.root(seed)
    model = config.model
    n_targets = config.n_targets
    lambdas, covs = _target_rates(config)
    states = np.reshape(config.prior_mean, (n_targets, STATE_DIM))
    truths = []
    for t in range(n_targets):
        # Target 0 on the one-target scenario's stream; the others on children of it.
        path = (seeds.TRUTH,) if t == 0 else (seeds.TRUTH, t)
        name = "initial_state" if n_targets == 1 else f"initial_states[{t}]"
        truths.append(
            _simulate_truth(config, seeds.generator(base, *path), states[t], covs[t], name)
        )
    positions = np.stack([tr[:, :2] for tr in truths], axis=1)  # (T, K, 2)
    chols = [np.linalg.cholesky(c) for c in covs]
    x0, x1, y0, y1 = config.clutter_bounds
    cluster = config.cluster_rate > 0.0
    if cluster:
        # The cluster draws only from streams of its own: switching it on changes neither the
        # truth nor the target and clutter points of any scan (only their shuffled order).
        angle = config.cluster_angle
        if angle is None:
            angle = float(seeds.generator(base, seeds.CLUSTER).uniform(0.0, 2.0 * math.pi))
        shift = config.cluster_offset * (chols[0] @ np.array([math.cos(angle), math.sin(angle)]))
    scans, n_target = [], np.empty((config.n_steps, n_targets), dtype=np.int64)
    for k in range(config.n_steps):
        rng = seeds.generator(base, seeds.MEASUREMENTS, k)
        m_x = int(rng.poisson(lambdas[0]))
        m_c = int(rng.poisson(config.lambda_clutter))
        parts = [positions[k, 0] + rng.standard_normal((m_x, 2)) @ chols[0].T]
        if config.clutter_map is None:
            clutter = np.column_stack([rng.uniform(x0, x1, m_c), rng.uniform(y0, y1, m_c)])
        else:
            clutter = config.clutter_map.draw_points(rng, m_c)
        for t in range(1, n_targets):
            trng = seeds.generator(base, seeds.MEASUREMENTS, k, t)
            m_t = int(trng.poisson(lambdas[t]))
            parts.append(positions[k, t] + trng.standard_normal((m_t, 2)) @ chols[t].T)
        parts.append(clutter)
        if cluster:
            crng = seeds.generator(base, seeds.CLUSTER, k)
            m_b = int(crng.poisson(config.cluster_rate))
            white = crng.standard_normal((m_b, 2))
            parts.append(positions[k, 0] + shift + config.cluster_sd * (white @ chols[0].T))
        if config.clutter_map is not None:
            # The sensor reports only inside its map's extent (the likelihood is defined only
            # there): target and cluster points beyond it are dropped, after every draw, so the
            # streams are those of the scenario without the drop.
            parts = [p[config.clutter_map.contains(p[:, 0], p[:, 1])] for p in parts]
        n_target[k] = [p.shape[0] for p in parts[:n_targets]]
        n_all = sum(p.shape[0] for p in parts)
        points = np.concatenate(parts)[rng.permutation(n_all)]
        points.setflags(write=False)
        scans.append(points)
    if n_targets == 1:
        truth, n_target = truths[0], n_target[:, 0].copy()
    else:
        truth = np.stack(truths, axis=1)
        truth.setflags(write=False)
    return Scenario(
        model=model,
        scans=tuple(scans),
        prior_mean=config.prior_mean,
        prior_cov=config.prior_cov,
        truth=truth,
        n_target=n_target,
        config=config,
    )


def _target_rates(config: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(K,)`` rates and ``(K, 2, 2)`` covariances of the targets of ``config``."""
    meas = config.model.measurement
    if config.n_targets == 1:
        return np.array([meas.lambda_target]), np.asarray(meas.meas_cov)[None]
    return meas.lambda_targets, meas.meas_covs


def check_simulation(config: ScenarioConfig, write: str | None = None) -> None:
    """Raise ``ValueError`` naming the parameter if :func:`simulate` cannot do ``config``.

    The sizes (``n_steps`` and the rates) must fit in memory (:mod:`smcmc.limits`; with
    ``write``, a file suffix, also the writing of the result), the margin of
    :data:`TRUTH_MARGIN_SDS` measurement sds must leave room inside the clutter square, and the
    clutter cluster's points must be finite numbers.
    """
    sizes = config
    if config.n_targets > 1:
        # The memory model knows one target rate; the points of K targets add up.
        sizes = SimpleNamespace(
            n_steps=config.n_steps,
            lambda_target=float(np.sum(config.lambda_target)),
            lambda_clutter=config.lambda_clutter,
            cluster_rate=config.cluster_rate,
        )
    limits.check_memory("simulating", limits.simulation_needs(sizes, write))
    margin = _margin(config)
    if config.clutter_map is not None:
        x0, x1, y0, y1 = config.clutter_bounds
        half = 0.5 * min(x1 - x0, y1 - y0)
        if not margin < half:
            raise ValueError(
                f"meas_cov: {TRUTH_MARGIN_SDS:g} measurement sds ({margin:g}) leave no room for "
                f"a trajectory inside the clutter map's extent (narrowest side {2 * half:g}); "
                "use a larger map or shrink meas_cov"
            )
    else:
        half = 0.5 * math.sqrt(config.clutter_area)
    if not margin < half:
        raise ValueError(
            f"meas_cov: {TRUTH_MARGIN_SDS:g} measurement sds ({margin:g}) leave no room for a "
            f"trajectory inside the clutter square of side {2 * half:g} (clutter_area "
            f"{config.clutter_area:g}); enlarge clutter_area or shrink meas_cov"
        )
    if config.cluster_rate > 0.0:
        sd = math.sqrt(float(np.linalg.eigvalsh(config.meas_cov)[-1]))
        # The cluster's centre is d L u away from the target; its points reach ~10 sds of s L.
        for name, val, sds in (
            ("cluster_offset", config.cluster_offset, 1.0),
            ("cluster_sd", config.cluster_sd, 10.0),
        ):
            reach = val * sd * sds
            if not math.isfinite(reach) or reach > MAX_COORDINATE:
                raise ValueError(
                    f"{name}: {val:g} measurement sds put cluster points {reach:g} away from "
                    f"the target, beyond {MAX_COORDINATE:g}, where squared distances overflow"
                )


#: Trajectories stay this many measurement standard deviations inside the clutter square.
TRUTH_MARGIN_SDS = 5.0
#: The largest distance the simulator puts a point from the target: squared distances (the
#: likelihood's ``q``) stay finite below it.
MAX_COORDINATE = 1e150


def _margin(config: ScenarioConfig, cov: np.ndarray | None = None) -> float:
    """The truth's margin: of ``cov``, or the largest over the targets of ``config``."""
    covs = _target_rates(config)[1] if cov is None else [cov]
    return TRUTH_MARGIN_SDS * max(math.sqrt(float(np.linalg.eigvalsh(c)[-1])) for c in covs)


def _simulate_truth(
    config: ScenarioConfig,
    rng: np.random.Generator,
    initial: np.ndarray,
    meas_cov: np.ndarray,
    name: str,
) -> np.ndarray:
    """One target's ``(T, 4)`` truth from ``initial``, inside the margin of ``meas_cov``:
    redrawn up to :data:`MAX_TRUTH_ATTEMPTS` times, or the nominal line (no draw) without
    ``truth_noise``. ``name`` is the field of ``initial`` in errors."""
    motion = config.model.motion
    a = motion.transition_matrix()
    chol_q = np.linalg.cholesky(motion.noise_covariance())
    margin = _margin(config, meas_cov)
    x0, x1, y0, y1 = config.clutter_bounds
    attempts = MAX_TRUTH_ATTEMPTS if config.truth_noise else 1
    for _ in range(attempts):
        truth = np.empty((config.n_steps, STATE_DIM))
        x = np.array(initial, dtype=float)
        for k in range(config.n_steps):
            x = a @ x + chol_q @ rng.standard_normal(STATE_DIM) if config.truth_noise else a @ x
            truth[k] = x
        pos = truth[:, :2]
        if (
            np.all(pos[:, 0] > x0 + margin)
            and np.all(pos[:, 0] < x1 - margin)
            and np.all(pos[:, 1] > y0 + margin)
            and np.all(pos[:, 1] < y1 - margin)
        ):
            truth.setflags(write=False)
            return truth
    start = ", ".join(f"{x:g}" for x in initial)
    if not config.truth_noise:
        raise ValueError(
            f"{name}: the nominal trajectory (truth_noise=False) from ({start}) leaves the "
            f"clutter region (less a margin of {margin:g}) within {config.n_steps} scans of dt "
            f"{config.dt:g}; move {name}, slow it down, enlarge clutter_area or shorten n_steps"
        )
    raise ValueError(
        f"{name}: no trajectory out of "
        f"{MAX_TRUTH_ATTEMPTS} stayed inside the clutter region (less a margin of {margin:g}) "
        f"over {config.n_steps} scans from {name} "
        f"({start}) with sigma_x "
        f"{config.sigma_x:g} and dt {config.dt:g}; enlarge clutter_area, move {name}, "
        "lower sigma_x, or shorten n_steps"
    )
