r"""A Stone Soup detection simulator of smcmc's Poisson point model.

Stone Soup's ``SimpleDetectionSimulator`` returns at most one detection per target and scan;
the model smcmc tracks (Gilholm's) has every target return Poisson(:math:`\lambda_X`) points
around its position and the clutter Poisson(:math:`\lambda_C`) points uniform over a region.
"""

from __future__ import annotations

import numpy as np
from stonesoup.base import Property
from stonesoup.buffered_generator import BufferedGenerator
from stonesoup.models.measurement.linear import LinearGaussian
from stonesoup.reader.base import GroundTruthReader
from stonesoup.simulator.base import DetectionSimulator
from stonesoup.types.array import StateVector
from stonesoup.types.detection import Clutter, TrueDetection

from smcmc import _validation as v
from smcmc import seeds
from smcmc.interop._stonesoup_convert import meas_cov_of, position_rows


class PoissonDetectionSimulator(DetectionSimulator):
    r"""Detections of the Poisson point model for any Stone Soup ground truth.

    At each ``(time, paths)`` of :attr:`groundtruth`, every path returns
    Poisson(:attr:`lambda_target`) ``TrueDetection`` objects drawn from
    :math:`N(Hx, \Sigma)` around its last state ``x`` (``H`` and :math:`\Sigma` from
    :attr:`measurement_model`), and the clutter Poisson(:attr:`lambda_clutter`) ``Clutter``
    objects uniform over :attr:`clutter_region`. Target points are kept wherever they fall, as
    the likelihood assumes.

    Randomness comes from :attr:`seed` alone: scan ``k`` (0-based) draws from its own child
    stream (:func:`smcmc.seeds.generator` at ``(MEASUREMENTS, k)``), so iterating the
    simulator again, or in another process, yields the same points. A ``Generator`` given as
    the seed is consumed once, when the simulator is built. The paths of a scan are visited in
    the order of their states (then their ids), not in the order of the set that holds them, so
    that which path gets which draws does not depend on that order either.
    """

    groundtruth: GroundTruthReader = Property(
        doc="Source of ground truth: a GroundTruthReader (e.g. Stone Soup's "
            "MultiTargetGroundTruthSimulator) or any iterable of (datetime, set of "
            "GroundTruthPath).")
    measurement_model: LinearGaussian = Property(
        doc="Position measurement model (smcmc.interop.stonesoup.position_measurement_model); "
            "its noise covariance is Sigma, and it is given to every detection.")
    lambda_target: float = Property(
        default=500.0, doc="Mean number of points a target returns per scan (lambda_X > 0).")
    lambda_clutter: float = Property(
        default=2000.0, doc="Mean number of clutter points per scan (lambda_C >= 0).")
    clutter_region: tuple = Property(
        default=(-100.0, 100.0, -100.0, 100.0),
        doc="(xmin, xmax, ymin, ymax) of the region the clutter is uniform over; its area is "
            "the model's clutter_area.")
    seed: int = Property(
        default=0, doc="int, numpy SeedSequence or Generator: same seed, same detections.")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.lambda_target = v.positive_float("lambda_target", self.lambda_target)
        self.lambda_clutter = v.nonnegative_float("lambda_clutter", self.lambda_clutter)
        region = v.finite_array("clutter_region", self.clutter_region, (4,))
        if not (region[1] > region[0] and region[3] > region[2]):
            raise ValueError(
                "clutter_region must be (xmin, xmax, ymin, ymax) with xmin < xmax and "
                f"ymin < ymax, got {tuple(region.tolist())}"
            )
        self.clutter_region = tuple(float(r) for r in region)
        self._rows = position_rows(self.measurement_model)
        self._chol = np.linalg.cholesky(meas_cov_of(self.measurement_model))
        self._root = seeds.root(self.seed)

    @property
    def clutter_area(self) -> float:
        """The area of :attr:`clutter_region` (the model's ``A_C``)."""
        x0, x1, y0, y1 = self.clutter_region
        return (x1 - x0) * (y1 - y0)

    @BufferedGenerator.generator_method
    def detections_gen(self):
        for k, (time, paths) in enumerate(self.groundtruth):
            rng = seeds.generator(self._root, seeds.MEASUREMENTS, k)
            yield time, self._scan(rng, time, paths)

    def _scan(self, rng: np.random.Generator, time, paths) -> set:
        model = self.measurement_model
        jx, jy = self._rows
        h = np.asarray(model.matrix(), dtype=np.float64)
        detections: set = set()
        for path in sorted(paths, key=_path_key):
            n = int(rng.poisson(self.lambda_target))
            centre = h @ np.asarray(path[-1].state_vector, dtype=np.float64)[:, 0]
            pos = np.array([centre[jx], centre[jy]]) + rng.standard_normal((n, 2)) @ self._chol.T
            for m in _columns(pos, jx, jy):
                detections.add(TrueDetection(m, timestamp=time, measurement_model=model,
                                             groundtruth_path=path))
        x0, x1, y0, y1 = self.clutter_region
        n = int(rng.poisson(self.lambda_clutter))
        pos = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
        for m in _columns(pos, jx, jy):
            detections.add(Clutter(m, timestamp=time, measurement_model=model))
        return detections


def _columns(pos: np.ndarray, jx: int, jy: int):
    """The points ``(n, 2)`` as measurement vectors, state vectors ``(2, 1)`` in the model's
    row order."""
    meas = np.empty((pos.shape[0], 2, 1))
    meas[:, jx, 0] = pos[:, 0]
    meas[:, jy, 0] = pos[:, 1]
    return (m.view(StateVector) for m in meas)


def _path_key(path) -> tuple:
    return (tuple(np.asarray(path[-1].state_vector, dtype=np.float64).ravel()), str(path.id))
