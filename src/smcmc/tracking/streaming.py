"""Tracking scan by scan: :class:`Tracker`, the streaming form of :func:`smcmc.track`.

::

    tracker = smcmc.Tracker(model, prior_mean, prior_cov, method="subsampled", seed=1)
    for points, t in sensor:                 # points: (M, 2), M may be 0
        up = tracker.update(points, time=t)  # a ScanUpdate: up.mean, up.cov, up.samples, ...
    tracker.save("tracker.ckpt")             # and later Tracker.load("tracker.ckpt")

Both run the methods' one per-scan step (:class:`smcmc.filters.common.Stepper`), and scan
``k`` draws its randomness from its own stream ``seeds.generator(base, seeds.SCAN, k)``: a
tracker fed the scans of a recording one by one gives :func:`smcmc.track`'s numbers on that
recording bit for bit, and a tracker restored from a checkpoint goes on with exactly the numbers
it would have given.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import limits, seeds
from smcmc.filters import registry
from smcmc.filters.common import ScanInput
from smcmc.models.base import TrackingModel
from smcmc.tracking.batch import check_iterations, check_method_targets
from smcmc.tracking.checkpoint import load_tracker, save_tracker
from smcmc.tracking.problem import _prior, n_targets_of


@dataclass(frozen=True)
class Setup:
    """The validated model and prior a tracker starts from (what a method's stepper reads of a
    :class:`~smcmc.tracking.problem.Problem`): ``prior_mean`` ``(4,)`` and ``prior_cov``
    ``(4, 4)`` for one target, ``(K, 4)`` and ``(K, 4, 4)`` for ``K``."""

    model: TrackingModel
    prior_mean: np.ndarray
    prior_cov: np.ndarray

    @property
    def n_targets(self) -> int:
        return n_targets_of(self.model)


def make_setup(model: Any, prior_mean: Any, prior_cov: Any) -> Setup:
    """Validate a model and prior as :func:`smcmc.track` does for its own data."""
    if not isinstance(model, TrackingModel):
        raise ValueError(f"model must be a TrackingModel, got {type(model).__name__}")
    if prior_mean is None or prior_cov is None:
        raise ValueError("prior_mean and prior_cov are required")
    mean, cov = _prior(prior_mean, prior_cov, n_targets_of(model))
    return Setup(model, mean, cov)


@dataclass(frozen=True)
class ScanUpdate:
    """What :meth:`Tracker.update` returns for one scan (its arrays are read-only copies).

    Attributes
    ----------
    scan : int
        0-based index of the scan in the tracker's sequence.
    time : float or None
        The scan's time stamp, if given.
    mean : ndarray (4,) or (K, 4)
        Posterior mean of ``x_k`` (per target for ``K``).
    cov : ndarray (4, 4) or (K, 4, 4)
        Posterior covariance (per target for ``K``).
    samples : ndarray (n_keep, 4), (n_keep, K, 4) or None
        The kept samples (the MCMC methods' ``N - N_burn`` chain states, the bootstrap
        filter's resampled particles); ``None`` for the Gaussian filters.
    seconds : float
        Wall time of the scan's filtering step (the first scan of a process includes numba's
        compilation unless the method was warmed up, :func:`smcmc.tracking.warm.warm_up`).
    diagnostics : dict
        ``evaluations`` (likelihood terms computed), and where the method has them
        ``acceptance`` (per move type) and ``subsample_fraction`` (the paper's ``D`` of this
        scan; ``nan`` for a scan without points); the bootstrap filter adds ``ess``, the
        Laplace filter ``passes``.
    n_points : int
        ``M_k``.
    """

    scan: int
    time: float | None
    mean: np.ndarray
    cov: np.ndarray
    samples: np.ndarray | None
    seconds: float
    diagnostics: dict[str, Any] = field(default_factory=dict)
    n_points: int = 0


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    out = np.array(a, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


class Tracker:
    """A filter that takes one scan at a time.

    Parameters
    ----------
    model : TrackingModel
        Motion and measurement model; a :class:`~smcmc.models.MultiTargetLikelihood` of
        ``K`` targets tracks ``K`` (methods of :data:`smcmc.tracking.batch.MULTI_TARGET_METHODS`).
    prior_mean, prior_cov : array_like
        Prior of ``x_0``: ``(4,)`` and ``(4, 4)``; for ``K`` targets ``(K, 4)`` and ``(4, 4)``
        or ``(K, 4, 4)``.
    method, seed, n_iter, n_burn, **options
        As :func:`smcmc.track` takes them (the same validation, option resolution and size
        limits); the default method here is ``"subsampled"``.

    :meth:`update` filters one scan. The interval before scan ``k > 0`` is the difference of
    the time stamps when the scans carry them, else the model's ``dt``; the first scan's is
    the model's ``dt``, as :func:`smcmc.track` with ``times`` takes it. Either every scan has a
    time stamp or none has.
    """

    def __init__(
        self,
        model: TrackingModel,
        prior_mean: Any,
        prior_cov: Any,
        *,
        method: str = "subsampled",
        seed: seeds.SeedLike = 0,
        n_iter: int = 500,
        n_burn: int = 125,
        **options: Any,
    ) -> None:
        setup = make_setup(model, prior_mean, prior_cov)
        spec = registry.method(method)
        check_method_targets(method, setup.model)
        n_iter, n_burn = check_iterations(n_iter, n_burn)
        opts = registry.resolve_options(method, dict(options), setup)
        if spec.stepper is None:
            raise ValueError(f"method {method!r} has no per-scan step and cannot stream")
        limits.check_track([0], method, n_iter, n_burn, opts, n_targets=setup.n_targets)
        #: The largest scan size that has passed :func:`smcmc.limits.check_track`.
        self._checked = 0
        meas = setup.model.measurement
        # The model's constants and bounds are cached on first use and cost a scipy search:
        # derive them here, so that a scan's seconds are the filtering's alone.
        if hasattr(meas, "hessian_bound"):
            _ = meas.hessian_bound, meas.third_derivative_bound
        self._setup = setup
        self._method = method
        self._n_iter, self._n_burn = n_iter, n_burn
        self._opts = opts
        self._base = seeds.root(seed)
        self._stepper = spec.stepper(setup, n_iter, n_burn, opts)
        self._state = self._stepper.initial(self._base)
        self._k = 0
        self._time: float | None = None
        self._timed: bool | None = None
        #: The ``meta`` dict of the checkpoint this tracker was loaded from (else empty).
        self.meta: dict[str, Any] = {}

    # --- what it is --------------------------------------------------------------------------

    @property
    def method(self) -> str:
        return self._method

    @property
    def options(self) -> dict[str, Any]:
        """The method's options as used, defaults filled in (a copy)."""
        return dict(self._opts)

    @property
    def n_iter(self) -> int:
        return self._n_iter

    @property
    def n_burn(self) -> int:
        return self._n_burn

    @property
    def model(self) -> TrackingModel:
        return self._setup.model

    @property
    def prior_mean(self) -> np.ndarray:
        return self._setup.prior_mean

    @property
    def prior_cov(self) -> np.ndarray:
        return self._setup.prior_cov

    @property
    def n_targets(self) -> int:
        return self._setup.n_targets

    @property
    def seed(self) -> np.random.SeedSequence:
        """The root seed sequence every stream derives from."""
        return self._base

    # --- where it is -------------------------------------------------------------------------

    @property
    def scans_done(self) -> int:
        """Scans filtered so far (the next scan's index)."""
        return self._k

    @property
    def time(self) -> float | None:
        """The last scan's time stamp (``None`` before the first scan or without stamps)."""
        return self._time

    @property
    def particles(self) -> np.ndarray | None:
        """The current particles (the last scan's kept samples, before the first scan the
        prior draws): ``(n, 4)`` or ``(n, K, 4)``, a read-only copy; ``None`` for the
        Gaussian filters."""
        return _frozen(self._stepper.particles(self._state))

    # --- filtering ---------------------------------------------------------------------------

    def _interval(self, time: Any) -> tuple[float, float | None]:
        """The interval before the next scan and its time stamp, validated (nothing changes)."""
        k = self._k
        dt = float(self._setup.model.motion.dt)
        if time is None:
            if self._timed:
                raise ValueError(
                    f"time: scan {k} has no time stamp, but the earlier scans had one (give "
                    "every scan a time, or none)"
                )
            return dt, None
        if isinstance(time, bool):
            raise ValueError(f"time must be a number, got {time!r}")
        try:
            t = float(time)
        except (TypeError, ValueError):
            raise ValueError(f"time must be a number, got {time!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"time must be finite, got {t!r} (scan {k})")
        if self._timed is False:
            raise ValueError(
                f"time: scan {k} has a time stamp, but the earlier scans had none (give every "
                "scan a time, or none)"
            )
        if self._time is not None:
            step = t - self._time
            if not step > 0.0:
                raise ValueError(
                    f"time must increase from scan to scan: scan {k} at {t!r} is not after "
                    f"scan {k - 1} at {self._time!r}"
                )
            self._setup.model.motion.check_intervals(np.array([step]), "time")
            dt = step
        return dt, t

    def update(self, points: Any, time: float | None = None) -> ScanUpdate:
        """Filter the next scan: ``points`` an ``(M, 2)`` array of finite coordinates
        (``M = 0`` allowed), ``time`` its optional time stamp. A ``ValueError`` (bad points,
        a time that does not increase, a size beyond the memory limit) leaves the tracker as it
        was."""
        k = self._k
        pts = v.points_array("points", points)
        zx = np.ascontiguousarray(pts[:, 0])
        zy = np.ascontiguousarray(pts[:, 1])
        m = int(zx.shape[0])
        dt, t = self._interval(time)
        if m > self._checked:
            # Every limit grows with M_k: a scan no larger than one that passed passes too.
            limits.check_track(
                [m], self._method, self._n_iter, self._n_burn, self._opts,
                n_targets=self._setup.n_targets,
            )
            self._checked = m
        try:
            record = self._setup.model.measurement.scan_record(zx, zy)
        except ValueError as exc:
            # A clutter map that does not cover the scan's points: say which scan.
            raise ValueError(f"{exc} (scan {k})") from None
        rng = seeds.generator(self._base, seeds.SCAN, k)
        start = _time.perf_counter()
        state, out = self._stepper.step(self._state, ScanInput(zx, zy, record, dt), rng)
        seconds = _time.perf_counter() - start
        self._state = state
        self._k = k + 1
        self._time = t
        self._timed = t is not None
        return ScanUpdate(
            scan=k,
            time=t,
            mean=_frozen(out.mean),
            cov=_frozen(out.cov),
            samples=_frozen(out.samples),
            seconds=seconds,
            diagnostics={**self._stepper.scan_diagnostics(out, m),
                         **self._stepper.scan_mixing(out)},
            n_points=m,
        )

    # --- checkpoints -------------------------------------------------------------------------

    def save(self, path: str | Path, meta: dict[str, Any] | None = None) -> None:
        """Write a checkpoint to ``path`` atomically (:mod:`smcmc.tracking.checkpoint`): everything
        needed to go on with the same numbers. ``meta``: a JSON-ready dict stored with it
        (``smcmc track --follow`` keeps its input position there), read back as
        :attr:`meta` of the loaded tracker."""
        save_tracker(self, path, meta)

    @classmethod
    def load(cls, path: str | Path) -> Tracker:
        """The tracker a checkpoint holds; a ``ValueError`` naming the file and what is wrong
        for a corrupt, truncated, foreign or newer file."""
        return load_tracker(path, Tracker)

    def __repr__(self) -> str:
        return (
            f"Tracker(method={self._method!r}, n_targets={self.n_targets}, "
            f"scans_done={self._k}, time={self._time!r})"
        )
