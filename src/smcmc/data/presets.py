r"""Scenario presets of several targets: configurations that fix what they are named for.

:func:`preset` builds a :class:`~smcmc.data.scenario.ScenarioConfig` by name (:data:`PRESETS`).
Every preset takes the paper's other parameters (:math:`\lambda_X = 500` per target,
:math:`\lambda_C = 2000` over :math:`[-100, 100]^2`, :math:`\Sigma = I`, 20 scans, the prior
``diag(1, 1, 0.1, 0.1)`` around each true initial state) unless a keyword overrides them: any
:class:`~smcmc.data.scenario.ScenarioConfig` field except ``n_targets`` (``parallel`` and ``swarm``
take it as their ``K``), ``initial_state`` and ``initial_states``, which the preset places.

Every target moves at the paper's speed, :math:`\|(1, 1)\| = \sqrt 2` per unit time, unless
``speed`` says otherwise. The ``crossing`` and ``parallel`` truths are their nominal lines
(``truth_noise=False``: straight constant-velocity lines, no process noise), because a
simulated truth with :math:`\sigma_x = 0.5` drifts by about 9 units (1 sd) by scan 10 and would
not keep the geometry of the name (DESIGN.md, "Many targets"); the tracker's motion model keeps
its :math:`\sigma_x`. Pass ``truth_noise=True`` to simulate them instead.

"Mid-run" is scan :math:`k_c = \lfloor (T + 1)/2 \rfloor` (scan 10 of 20), at time
:math:`k_c T_s` after ``x_0``; "the centre" is the centre of the clutter region.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import seeds
from smcmc.data.scenario import TRUTH_MARGIN_SDS, ScenarioConfig
from smcmc.models.base import STATE_DIM

#: The presets and what each one is.
PRESETS: Mapping[str, str] = MappingProxyType(
    {
        "crossing": "two targets on straight lines that cross at an angle (default 60 degrees) "
        "at the centre of the region at mid-run",
        "parallel": "K targets (default 2) side by side, moving in the same direction, "
        "`separation` measurement sds apart (default 2)",
        "swarm": "K targets (default 10) spread over the region, moving in random directions at "
        "the paper's speed (layout drawn from `layout_seed`)",
    }
)

#: The paper's speed: its target's velocity is (1, 1).
PAPER_SPEED = math.sqrt(2.0)
#: The paper's heading, in degrees: its target crosses the region diagonally.
PAPER_HEADING = 45.0
#: Fields a preset places itself.
_PLACED = ("n_targets", "initial_state", "initial_states")
_FIELDS = frozenset(f.name for f in dataclasses.fields(ScenarioConfig))


def preset(name: str, **params: Any) -> ScenarioConfig:
    """The :class:`~smcmc.data.scenario.ScenarioConfig` of preset ``name`` (:data:`PRESETS`).

    ``params`` are the preset's own keywords (:func:`crossing`, :func:`parallel`,
    :func:`swarm`) and any :class:`~smcmc.data.scenario.ScenarioConfig` field to override.
    ``ValueError`` names an unknown preset or keyword, and any bad value.
    """
    makers = {"crossing": crossing, "parallel": parallel, "swarm": swarm}
    if name not in makers:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {name!r}")
    return makers[name](**params)


def crossing(
    *,
    angle: float = 60.0,
    heading: float = PAPER_HEADING,
    speed: float = PAPER_SPEED,
    truth_noise: bool = False,
    **overrides: Any,
) -> ScenarioConfig:
    r"""Two targets whose straight tracks cross at the centre of the region at mid-run.

    Parameters
    ----------
    angle : float
        Angle between the two directions of motion, in degrees, in ``(0, 180]`` (60).
    heading : float
        Direction of the bisector of the two, in degrees from the x axis (45: the paper's
        diagonal); the targets move at ``heading -+ angle / 2``.
    speed : float
        Speed of both targets (:data:`PAPER_SPEED`).
    truth_noise : bool
        ``False`` (default): the truth is the nominal lines, which meet at scan :math:`k_c`;
        their distance at scan ``k`` is :math:`2 |k - k_c| T_s s \sin(\text{angle}/2)`.
    **overrides
        :class:`~smcmc.data.scenario.ScenarioConfig` fields; ``n_targets`` must be 2 if given.
    """
    if "n_targets" in overrides:
        k = v.positive_int("n_targets", overrides.pop("n_targets"))
        if k != 2:
            raise ValueError(f"n_targets: the crossing preset has exactly 2 targets, got {k}")
    ang = v.positive_float("angle", angle)
    if ang > 180.0:
        raise ValueError(f"angle must lie in (0, 180] degrees, got {angle!r}")
    head = _heading(heading)
    s = v.positive_float("speed", speed)
    base = _provisional("crossing", 2, truth_noise, overrides)
    t_c = _mid_scan(base) * base.dt
    centre = _centre(base)
    states = []
    for sign in (-1.0, 1.0):
        d = math.radians(head + sign * 0.5 * ang)
        vel = s * np.array([math.cos(d), math.sin(d)])
        states.append(np.concatenate([centre - t_c * vel, vel]))
    return base.replace(initial_states=np.array(states))


def parallel(
    *,
    n_targets: int = 2,
    separation: float = 2.0,
    heading: float = PAPER_HEADING,
    speed: float = PAPER_SPEED,
    truth_noise: bool = False,
    **overrides: Any,
) -> ScenarioConfig:
    r"""``K`` targets side by side on parallel lines, moving in the same direction.

    The group's middle passes the centre of the region at mid-run; neighbours are
    ``separation`` measurement standard deviations apart at every scan, across the direction
    of motion :math:`u`: the distance is ``separation`` :math:`\cdot \sigma_z`, with
    :math:`\sigma_z^2 = \max_t u_\perp^T \Sigma_t u_\perp` the variance of the target points
    along the line joining the targets (:math:`\sigma_z^2 I = \Sigma` gives :math:`\sigma_z`).

    Parameters
    ----------
    n_targets : int
        ``K >= 2`` (2).
    separation : float
        Distance of neighbours in measurement sds, > 0 (2).
    heading : float
        Direction of motion in degrees from the x axis (45).
    speed : float
        Speed of every target (:data:`PAPER_SPEED`).
    truth_noise : bool
        ``False`` (default): the truth is the nominal lines.
    **overrides
        :class:`~smcmc.data.scenario.ScenarioConfig` fields.
    """
    k = _several("parallel", n_targets)
    sep = v.positive_float("separation", separation)
    head = math.radians(_heading(heading))
    s = v.positive_float("speed", speed)
    base = _provisional("parallel", k, truth_noise, overrides)
    u = np.array([math.cos(head), math.sin(head)])
    across = np.array([-u[1], u[0]])
    sd = math.sqrt(max(float(across @ c @ across) for c in base.meas_cov))
    gap = sep * sd
    t_c = _mid_scan(base) * base.dt
    vel = s * u
    centre = _centre(base)
    states = [
        np.concatenate([centre + (t - 0.5 * (k - 1)) * gap * across - t_c * vel, vel])
        for t in range(k)
    ]
    return base.replace(initial_states=np.array(states))


def swarm(
    *,
    n_targets: int = 10,
    layout_seed: seeds.SeedLike = 0,
    speed: float = PAPER_SPEED,
    truth_noise: bool = True,
    **overrides: Any,
) -> ScenarioConfig:
    r"""``K`` targets spread over the region, each in a random direction at ``speed``.

    Each target's direction is uniform on the circle, and the midpoint of its nominal track
    (scans 1 to T) uniform over the positions that keep the whole nominal track inside the
    clutter region shrunk by the truth's margin (:data:`~smcmc.data.scenario.TRUTH_MARGIN_SDS`
    measurement sds) plus, with ``truth_noise``, two sds of the process noise's drift by scan
    T, so that simulated trajectories seldom need redrawing.

    Parameters
    ----------
    n_targets : int
        ``K >= 2`` (10).
    layout_seed : int, SeedSequence or Generator
        Seed of the layout (directions and positions); the scans have :func:`simulate`'s seed.
    speed : float
        Speed of every target (:data:`PAPER_SPEED`).
    truth_noise : bool
        ``True`` (default): the truth is simulated from the motion model.
    **overrides
        :class:`~smcmc.data.scenario.ScenarioConfig` fields.
    """
    k = _several("swarm", n_targets)
    s = v.positive_float("speed", speed)
    rng = seeds.generator(layout_seed)
    base = _provisional("swarm", k, truth_noise, overrides)
    t_steps, dt = base.n_steps, base.dt
    x0, x1, y0, y1 = base.clutter_bounds
    margin = TRUTH_MARGIN_SDS * max(
        math.sqrt(float(np.linalg.eigvalsh(c)[-1])) for c in base.meas_cov
    )
    if base.truth_noise:
        margin += 2.0 * math.sqrt(_drift_variance(base))
    room = 0.5 * np.array([x1 - x0, y1 - y0]) - margin  # half-widths for the nominal tracks
    reach = 0.5 * (t_steps - 1) * dt * s  # half the length of a nominal track
    if not np.all(room > reach):
        raise ValueError(
            f"swarm: a nominal track ({2 * reach:g} long: n_steps {t_steps}, dt {dt:g}, speed "
            f"{s:g}) does not fit in the clutter region less a margin of {margin:g} "
            f"({TRUTH_MARGIN_SDS:g} measurement sds{' and 2 sds of drift' * base.truth_noise}); "
            "enlarge clutter_area, or lower n_steps, speed or sigma_x"
        )
    centre = _centre(base)
    t_mid = 0.5 * (t_steps + 1) * dt
    states = []
    for _ in range(k):
        d = rng.uniform(0.0, 2.0 * math.pi)
        vel = s * np.array([math.cos(d), math.sin(d)])
        half = room - 0.5 * (t_steps - 1) * dt * np.abs(vel)
        mid = centre + rng.uniform(-half, half)
        states.append(np.concatenate([mid - t_mid * vel, vel]))
    return base.replace(initial_states=np.array(states))


def _several(name: str, n_targets: Any) -> int:
    k = v.positive_int("n_targets", n_targets)
    if k < 2:
        raise ValueError(
            f"n_targets: the {name} preset needs at least 2 targets, got {k}; for one target "
            "use ScenarioConfig"
        )
    return k


def _heading(heading: Any) -> float:
    return float(v.finite_array("heading", heading, ()))


def _provisional(
    name: str, k: int, truth_noise: Any, overrides: dict[str, Any]
) -> ScenarioConfig:
    """The config with every target at the origin at rest: validates the overrides and gives
    the fields the geometry needs (the caller then places the targets)."""
    unknown = sorted(set(overrides) - _FIELDS)
    if unknown:
        raise ValueError(
            f"unknown parameter(s) of preset {name}: {', '.join(unknown)} (it takes its own "
            "keywords and ScenarioConfig fields)"
        )
    placed = [p for p in _PLACED if p in overrides]
    if placed:
        raise ValueError(f"{', '.join(placed)}: the {name} preset places its targets itself")
    return ScenarioConfig(
        n_targets=k,
        initial_states=np.zeros((k, STATE_DIM)),
        truth_noise=truth_noise,
        **overrides,
    )


def _centre(config: ScenarioConfig) -> np.ndarray:
    x0, x1, y0, y1 = config.clutter_bounds
    return np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])


def _mid_scan(config: ScenarioConfig) -> int:
    return (config.n_steps + 1) // 2


def _drift_variance(config: ScenarioConfig) -> float:
    """Variance of one coordinate of the position at scan T under the process noise alone."""
    motion = config.model.motion
    a, q = motion.transition_matrix(), motion.noise_covariance()
    p = np.zeros((STATE_DIM, STATE_DIM))
    for _ in range(config.n_steps):
        p = a @ p @ a.T + q
    return float(p[0, 0])
