"""The state-space models: motion, and the measurement models with their bounds.

Every model is an immutable, validated parameter object; the kernels do the numerical work
through the record a measurement model builds for each scan.

- :mod:`smcmc.models.base`: the state layout, near-constant-velocity motion
  (:class:`ConstantVelocity`), the paper's uniform-clutter likelihood
  (:class:`PoissonClutterLikelihood`) and its bounds ``Y`` and ``T``, the measurement-model
  protocol and registry, and :class:`TrackingModel`;
- :mod:`smcmc.models.clutter_map`: a clutter intensity that varies in space
  (:class:`ClutterMap`, or one's own :class:`ClutterIntensity`) and the likelihood that uses one
  (:class:`MappedClutterLikelihood`);
- :mod:`smcmc.models.superposition`: ``K`` targets in clutter, the superposition likelihood
  (:class:`MultiTargetLikelihood`) and its kernel records;
- :mod:`smcmc.models.superposition_terms`: that likelihood's terms, derivatives and the
  remainder bounds of a one-target move in numpy, the reference the K-target kernels are
  tested against.

The names below are the models' public API; the modules of this package import one another
directly, never through it.
"""

from smcmc.models.base import (
    MEAS_DIM,
    STATE_DIM,
    ConstantVelocity,
    MeasurementModel,
    PoissonClutterLikelihood,
    TrackingModel,
    register_measurement_model,
)
from smcmc.models.clutter_map import ClutterIntensity, ClutterMap, MappedClutterLikelihood
from smcmc.models.superposition import MultiTargetLikelihood

__all__ = [
    "MEAS_DIM",
    "STATE_DIM",
    "ClutterIntensity",
    "ClutterMap",
    "ConstantVelocity",
    "MappedClutterLikelihood",
    "MeasurementModel",
    "MultiTargetLikelihood",
    "PoissonClutterLikelihood",
    "TrackingModel",
    "register_measurement_model",
]
