"""The paper's scenario: configuration, simulation of the truth and of the scans."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import limits, seeds
from smcmc.models import STATE_DIM, ConstantVelocity, PoissonClutterLikelihood, TrackingModel

#: Attempts at drawing a trajectory that stays inside the clutter region before giving up.
MAX_TRUTH_ATTEMPTS = 1000
#: Defaults of the clutter-cluster fields of :class:`ScenarioConfig` (the cluster is off).
CLUSTER_DEFAULTS: dict[str, Any] = {
    "cluster_rate": 0.0,
    "cluster_offset": 3.0,
    "cluster_sd": 1.0,
    "cluster_angle": None,
}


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
        A clutter map (:class:`smcmc.clutter_map.ClutterMap`, or its :meth:`~smcmc.clutter_map.
        ClutterMap.to_dict` record): clutter is then drawn from the map (a Poisson count of mean
        :math:`\int c\, dA`, points by cell), the truth stays inside the map's extent, and
        :attr:`model` uses :class:`~smcmc.clutter_map.MappedClutterLikelihood`. The map fixes
        ``lambda_clutter``, ``clutter_area`` and ``clutter_center`` (its count, the area and
        centre of its extent): they are set to those values, and giving them other values than
        their defaults is an error. Target (and cluster) points outside the map's extent are
        dropped, as a sensor reports only inside its coverage. ``None`` (default): uniform
        clutter.

    Notes
    -----
    :func:`simulate` keeps only trajectories whose positions stay inside the clutter square,
    shrunk by a margin of 5 measurement standard deviations, so that every target point could
    also have been clutter; with the defaults a redraw is needed in well under 1% of seeds.
    Cluster points may fall outside the square.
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

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.clutter_map is not None:
            self._apply_clutter_map()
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
            from smcmc.clutter_map import MappedClutterLikelihood

            meas = MappedClutterLikelihood(self.lambda_target, self.clutter_map, self.meas_cov)
        model = TrackingModel(ConstantVelocity(self.dt, self.sigma_x), meas)
        set_(self, "dt", model.motion.dt)
        set_(self, "sigma_x", model.motion.sigma_x)
        set_(self, "lambda_target", model.measurement.lambda_target)
        set_(self, "lambda_clutter", model.measurement.lambda_clutter)
        set_(self, "clutter_area", model.measurement.clutter_area)
        set_(self, "meas_cov", model.measurement.meas_cov)
        set_(self, "_model", model)

    def _apply_clutter_map(self) -> None:
        """Validate :attr:`clutter_map` and set the clutter fields it fixes."""
        from smcmc.clutter_map import ClutterMap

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
        """Mean of the prior of ``x_0``: the initial state."""
        return self.initial_state

    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/TOML-ready values of every field.

        The ``cluster_*`` fields are left out while all of them hold their defaults, so that
        the dictionary (and every study hash and archive built from it) of a scenario without
        a cluster is what it was before those fields existed.
        """
        out: dict[str, Any] = {}
        default_cluster = all(getattr(self, k) == d for k, d in CLUSTER_DEFAULTS.items())
        for f in dataclasses.fields(self):
            val = getattr(self, f.name)
            if default_cluster and f.name in CLUSTER_DEFAULTS:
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


@dataclass(frozen=True)
class Scenario:
    """A simulated (or loaded) tracking problem.

    Attributes
    ----------
    model : TrackingModel
    scans : tuple of ndarray
        ``scans[k]`` is the ``(M_k, 2)`` array of scan ``k + 1`` (target and clutter shuffled).
    prior_mean, prior_cov : ndarray
        Prior of ``x_0``, one interval before the first scan.
    truth : ndarray or None
        ``(T, 4)`` true states ``x_1 .. x_T``.
    times : ndarray or None
        ``(T,)`` scan times; ``None`` means scans ``model.motion.dt`` apart.
    n_target : ndarray or None
        ``(T,)`` number of target points in each scan (simulation only).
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

    Parameters
    ----------
    config : ScenarioConfig, optional
        Defaults to the paper's scenario.
    seed : int, SeedSequence or Generator
        The same seed gives the same scenario, bit for bit.

    Returns
    -------
    Scenario
    """
    config = ScenarioConfig() if config is None else config
    if not isinstance(config, ScenarioConfig):
        raise ValueError(f"config must be a ScenarioConfig, got {type(config).__name__}")
    check_simulation(config)
    base = seeds.root(seed)
    model = config.model
    truth = _simulate_truth(config, seeds.generator(base, seeds.TRUTH))
    meas = model.measurement
    chol_r = np.linalg.cholesky(meas.meas_cov)
    x0, x1, y0, y1 = config.clutter_bounds
    cluster = config.cluster_rate > 0.0
    if cluster:
        # The cluster draws only from streams of its own: switching it on changes neither the
        # truth nor the target and clutter points of any scan (only their shuffled order).
        angle = config.cluster_angle
        if angle is None:
            angle = float(seeds.generator(base, seeds.CLUSTER).uniform(0.0, 2.0 * math.pi))
        shift = config.cluster_offset * (chol_r @ np.array([math.cos(angle), math.sin(angle)]))
    scans, n_target = [], np.empty(config.n_steps, dtype=np.int64)
    for k in range(config.n_steps):
        rng = seeds.generator(base, seeds.MEASUREMENTS, k)
        m_x = int(rng.poisson(meas.lambda_target))
        m_c = int(rng.poisson(meas.lambda_clutter))
        target = truth[k, :2] + rng.standard_normal((m_x, 2)) @ chol_r.T
        if config.clutter_map is None:
            clutter = np.column_stack([rng.uniform(x0, x1, m_c), rng.uniform(y0, y1, m_c)])
        else:
            clutter = config.clutter_map.draw_points(rng, m_c)
        parts = [target, clutter]
        if cluster:
            crng = seeds.generator(base, seeds.CLUSTER, k)
            m_b = int(crng.poisson(config.cluster_rate))
            white = crng.standard_normal((m_b, 2))
            parts.append(truth[k, :2] + shift + config.cluster_sd * (white @ chol_r.T))
        if config.clutter_map is not None:
            # The sensor reports only inside its map's extent (the likelihood is defined only
            # there): target and cluster points beyond it are dropped, after every draw, so the
            # streams are those of the scenario without the drop.
            parts = [p[config.clutter_map.contains(p[:, 0], p[:, 1])] for p in parts]
            m_x = parts[0].shape[0]
        n_all = sum(p.shape[0] for p in parts)
        points = np.concatenate(parts)[rng.permutation(n_all)]
        points.setflags(write=False)
        scans.append(points)
        n_target[k] = m_x
    return Scenario(
        model=model,
        scans=tuple(scans),
        prior_mean=config.prior_mean,
        prior_cov=config.prior_cov,
        truth=truth,
        n_target=n_target,
        config=config,
    )


def check_simulation(config: ScenarioConfig, write: str | None = None) -> None:
    """Raise ``ValueError`` naming the parameter if :func:`simulate` cannot do ``config``.

    The sizes (``n_steps`` and the rates) must fit in memory (:mod:`smcmc.limits`; with
    ``write``, a file suffix, also the writing of the result), the margin of
    :data:`TRUTH_MARGIN_SDS` measurement sds must leave room inside the clutter square, and the
    clutter cluster's points must be finite numbers.
    """
    limits.check_memory("simulating", limits.simulation_needs(config, write))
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


def _margin(config: ScenarioConfig) -> float:
    return TRUTH_MARGIN_SDS * math.sqrt(float(np.linalg.eigvalsh(config.meas_cov)[-1]))


def _simulate_truth(config: ScenarioConfig, rng: np.random.Generator) -> np.ndarray:
    motion = config.model.motion
    a = motion.transition_matrix()
    chol_q = np.linalg.cholesky(motion.noise_covariance())
    margin = _margin(config)
    x0, x1, y0, y1 = config.clutter_bounds
    for _ in range(MAX_TRUTH_ATTEMPTS):
        truth = np.empty((config.n_steps, STATE_DIM))
        x = config.initial_state.copy()
        for k in range(config.n_steps):
            x = a @ x + chol_q @ rng.standard_normal(STATE_DIM)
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
    raise ValueError(
        "initial_state: no trajectory out of "
        f"{MAX_TRUTH_ATTEMPTS} stayed inside the clutter region (less a margin of {margin:g}) "
        f"over {config.n_steps} scans from initial_state "
        f"({', '.join(f'{x:g}' for x in config.initial_state)}) with sigma_x "
        f"{config.sigma_x:g} and dt {config.dt:g}; enlarge clutter_area, move initial_state, "
        "lower sigma_x, or shorten n_steps"
    )
