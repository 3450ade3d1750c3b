"""smcmc's streaming tracker as a Stone Soup ``Tracker``.

Each scan pulled from the detector is turned into smcmc's ``(M, 2)`` points
(:func:`~smcmc.interop._stonesoup_convert.detections_to_points`), given to
:meth:`smcmc.Tracker.update`, and its kept samples are appended to one Stone Soup ``Track`` per
target as a ``ParticleStateUpdate`` (a ``ParticleStatePrediction`` for a scan without points),
in Stone Soup's state order and units.
"""

from __future__ import annotations

import datetime
import math

import numpy as np
from stonesoup.base import Property
from stonesoup.models.measurement.linear import LinearGaussian
from stonesoup.reader.base import DetectionReader
from stonesoup.tracker.base import Tracker
from stonesoup.types.array import StateVector, StateVectors
from stonesoup.types.multihypothesis import MultipleHypothesis
from stonesoup.types.prediction import (
    GaussianStatePrediction,
    ParticleStatePrediction,
    Prediction,
)
from stonesoup.types.state import GaussianState
from stonesoup.types.track import Track
from stonesoup.types.update import GaussianStateUpdate, ParticleStateUpdate

from smcmc.interop._stonesoup_convert import (
    DEFAULT_CLOCK,
    Clock,
    _scan_item,
    cov_to_stonesoup,
    detections_to_points,
    states_to_prior,
    states_to_stonesoup,
    transition_model,
)
from smcmc.models.base import STATE_DIM, TrackingModel
from smcmc.tracking.problem import n_targets_of
from smcmc.tracking.streaming import Tracker as StreamingTracker


class ScanHypothesis(MultipleHypothesis):
    """The hypothesis of a scan under the Poisson point model.

    Every detection of the scan enters the likelihood and none is associated with the track,
    so none of Stone Soup's single-detection hypotheses applies: :attr:`single_hypotheses` is
    empty and :attr:`measurements` holds the scan's detections. It is true when the scan had
    detections (as a Stone Soup hypothesis is true when it holds a detection), which is what
    Stone Soup's time-based deleters read.
    """

    prediction: Prediction = Property(
        default=None,
        doc="The target's predictive distribution's mean and covariance (Gaussian moments of "
            "the previous scan's estimate under the motion model).")
    measurements: frozenset = Property(
        default=frozenset(), doc="The scan's detections (every one enters the likelihood).")

    def __bool__(self) -> bool:
        return bool(self.measurements)


class SMCMCTracker(Tracker):
    """A Stone Soup tracker running smcmc's sequential MCMC (:class:`smcmc.Tracker`), scan by
    scan, for ``K`` known targets.

    Iterating yields ``(datetime, set of Track)`` per scan of :attr:`detector`, one ``Track``
    per target (``track.metadata["target"]`` is its index in the model). Each track state holds
    the kept samples of that target, equally weighted, in Stone Soup's order ``[x, vx, y, vy]``
    and units (:class:`~smcmc.interop.stonesoup.Clock`), so its ``mean`` is smcmc's estimate.
    :attr:`last_update` is the latest :class:`smcmc.ScanUpdate` (timings and diagnostics).

    The detector's times must be strictly increasing; the interval before the first scan is the
    model's ``dt``.
    """

    detector: DetectionReader = Property(
        doc="Detection source: a DetectionReader (e.g. PoissonDetectionSimulator) or any "
            "iterable of (datetime, set of Detection).")
    model: TrackingModel = Property(
        doc="smcmc's model (smcmc.interop.stonesoup.tracking_model builds one from Stone Soup's "
            "transition and measurement models).")
    prior: GaussianState = Property(
        doc="Prior of x_0, one interval before the first scan: a GaussianState in Stone Soup's "
            "order [x, vx, y, vy] (one target), or a sequence of K (one per target).")
    method: str = Property(default="subsampled", doc="smcmc's method (smcmc.track).")
    seed: int = Property(default=0, doc="int, SeedSequence or Generator: same seed, same tracks.")
    n_iter: int = Property(default=500, doc="MH iterations per scan N.")
    n_burn: int = Property(default=125, doc="Burn-in N_burn < n_iter.")
    options: dict = Property(default_factory=dict, doc="The method's options (smcmc.track).")
    measurement_model: LinearGaussian = Property(
        default=None, doc="Measurement model of the detections that carry none.")
    clock: Clock = Property(
        default=DEFAULT_CLOCK, doc="Correspondence of smcmc's times and units with datetimes.")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if not isinstance(self.model, TrackingModel):
            raise ValueError(
                f"model must be a smcmc TrackingModel, got {type(self.model).__name__}"
            )
        if not isinstance(self.clock, Clock):
            raise ValueError(f"clock must be a Clock, got {type(self.clock).__name__}")
        if not isinstance(self.options, dict):
            raise ValueError(f"options must be a dict, got {type(self.options).__name__}")
        k = n_targets_of(self.model)
        mean, cov = states_to_prior(self.prior, self.clock)
        given = 1 if mean.ndim == 1 else mean.shape[0]
        if given != k:
            raise ValueError(
                f"prior: the model tracks K = {k} target{'s' if k != 1 else ''}, the prior "
                f"holds {given} GaussianState{'s' if given != 1 else ''}; give one per target"
            )
        if k == 1:
            mean, cov = mean.reshape(STATE_DIM), cov.reshape(STATE_DIM, STATE_DIM)
        self._smcmc = StreamingTracker(
            self.model, mean, cov, method=self.method, seed=self.seed,
            n_iter=self.n_iter, n_burn=self.n_burn, **self.options,
        )
        self._k = k
        self._transition = transition_model(self.model.motion, self.clock)
        # The Gaussian moments of the latest estimate, per target, in smcmc's order: the
        # hypotheses' predictions are these moved on by the motion model.
        self._moments = (mean.reshape(k, STATE_DIM), cov.reshape(k, STATE_DIM, STATE_DIM))
        self._tracks = [Track(init_metadata={"target": t}) for t in range(k)]
        self._last_time: datetime.datetime | None = None
        self._last_t: float | None = None
        self._scan = 0
        self.detector_iter = None
        self.last_update = None

    @property
    def tracks(self) -> set[Track]:
        """The targets' tracks (empty before the first scan)."""
        return set(self._tracks) if self._scan else set()

    def __iter__(self):
        if self.detector is None:
            raise AttributeError("detector has not been set: a detector is required to iterate")
        self.detector_iter = iter(self.detector)
        return self

    def __next__(self) -> tuple[datetime.datetime, set[Track]]:
        if self.detector_iter is None:
            iter(self)
        time, detections = _scan_item(next(self.detector_iter), self._scan)
        return self.update_tracker(time, detections)

    def update_tracker(
        self, time: datetime.datetime, detections
    ) -> tuple[datetime.datetime, set[Track]]:
        """Track one scan: its ``time`` and set of detections. Returns ``(time, tracks)``."""
        if not isinstance(time, datetime.datetime):
            raise ValueError(f"detector: the time of scan {self._scan} must be a datetime, "
                             f"got {time!r}")
        if self._last_time is not None and not time > self._last_time:
            raise ValueError(
                f"detector: times must be strictly increasing; scan {self._scan} at {time} is not "
                f"after scan {self._scan - 1} at {self._last_time}"
            )
        dets = frozenset(detections)
        points = detections_to_points(
            dets, measurement_model=self.measurement_model,
            name=f"detector: detections of scan {self._scan} ({time})",
        )
        t = self.clock.time(time, "detector time")
        update = self._smcmc.update(points, time=t)
        dt = self.model.motion.dt if self._last_t is None else t - self._last_t
        self._append(update, time, dets, dt)
        self._last_time, self._last_t = time, t
        self._scan += 1
        self.last_update = update
        return time, self.tracks

    def _append(self, update, time: datetime.datetime, dets: frozenset, dt: float) -> None:
        k = self._k
        mean = np.asarray(update.mean, dtype=np.float64).reshape(k, STATE_DIM)
        cov = np.asarray(update.cov, dtype=np.float64).reshape(k, STATE_DIM, STATE_DIM)
        predictions = self._predictions(time, dt) if dets else [None] * k
        samples = getattr(update, "samples", None)
        if samples is not None:
            samples = np.asarray(samples, dtype=np.float64)
            samples = states_to_stonesoup(samples.reshape(samples.shape[0], k, STATE_DIM),
                                          self.clock)
            log_w = -math.log(samples.shape[0])
        else:
            ss_mean = states_to_stonesoup(mean, self.clock)
            ss_cov = cov_to_stonesoup(cov, self.clock)
        for t, track in enumerate(self._tracks):
            prior = track[-1] if len(track) else None
            if samples is not None:
                vectors = StateVectors(np.ascontiguousarray(samples[:, t, :].T))
                weights = np.full(samples.shape[0], log_w)
                if dets:
                    hyp = ScanHypothesis(prediction=predictions[t], measurements=dets)
                    state = ParticleStateUpdate(vectors, log_weight=weights, hypothesis=hyp,
                                                timestamp=time)
                else:
                    state = ParticleStatePrediction(
                        vectors, log_weight=weights, timestamp=time,
                        transition_model=self._transition, prior=prior,
                    )
            else:
                vec, covar = StateVector(ss_mean[t]), ss_cov[t]
                if dets:
                    hyp = ScanHypothesis(prediction=predictions[t], measurements=dets)
                    state = GaussianStateUpdate(vec, covar, hypothesis=hyp, timestamp=time)
                else:
                    state = GaussianStatePrediction(vec, covar, timestamp=time,
                                                    transition_model=self._transition,
                                                    prior=prior)
            track.append(state)
        self._moments = (mean, cov)

    def _predictions(self, time: datetime.datetime, dt: float) -> list[GaussianStatePrediction]:
        """Each target's predictive moments: the latest estimate's mean and covariance moved by
        ``A`` and ``Q`` of the interval ``dt``."""
        motion = self.model.motion
        a, q = motion.transition_matrix(dt), motion.noise_covariance(dt)
        mean, cov = self._moments
        pred_mean = states_to_stonesoup(mean @ a.T, self.clock)
        pred_cov = cov_to_stonesoup(a @ cov @ a.T + q, self.clock)
        out = []
        for t, track in enumerate(self._tracks):
            out.append(GaussianStatePrediction(
                StateVector(pred_mean[t]), pred_cov[t], timestamp=time,
                transition_model=self._transition, prior=track[-1] if len(track) else None,
            ))
        return out

