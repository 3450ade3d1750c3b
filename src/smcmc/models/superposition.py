r"""The measurement model of ``K`` targets in clutter: the superposition likelihood.

Target ``t`` returns Poisson(:math:`\lambda_t`) points around :math:`Hx_t` with covariance
:math:`\Sigma_t`; the clutter has intensity :math:`c(z)`, uniform (:math:`\lambda_C / A_C`) or a
clutter map. Per point (Gilholm et al. 2005),

.. math:: \ell_i(x) = \log\Big(c(z_i) + \sum_t \lambda_t N(z_i; Hx_t, \Sigma_t)\Big),

and with the rates known :math:`e^{-\sum_t \lambda_t - \lambda_C}` is a constant. With one
target this is the paper's eq. (genlik). The derivatives and the one-target bounds are in
:mod:`smcmc.models.superposition_terms`; the kernels' record is
:class:`smcmc.kernels.likelihoods.targets.Targets`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from smcmc import _validation as v
from smcmc.kernels.likelihoods import targets as kt
from smcmc.models.base import MEAS_DIM, PoissonClutterLikelihood, register_measurement_model
from smcmc.models.clutter_map import (
    ClutterIntensity,
    MappedClutterLikelihood,
    check_intensity,
    intensity_at,
)


def per_target(name: str, value, k: int, shape: tuple[int, ...] = ()) -> np.ndarray:
    """``value`` as ``(k, *shape)`` floats: one entry per target, or one for all (broadcast).
    ``ValueError`` naming ``name`` if it is neither."""
    arr = np.asarray(value, dtype=float)
    if arr.shape == shape:
        arr = np.broadcast_to(arr, (k, *shape))
    if arr.shape != (k, *shape):
        want = f"{shape}" if shape else "a scalar"
        raise ValueError(
            f"{name} must be {want} (the same for every target) or one per target, shape "
            f"{(k, *shape)}, got shape {arr.shape}"
        )
    return np.array(arr)


@register_measurement_model
@dataclass(frozen=True, eq=False)
class MultiTargetLikelihood:
    r"""The superposition likelihood of ``K`` targets and clutter (module docstring).

    Parameters
    ----------
    lambda_targets : array_like (K,)
        Mean points per scan of each target, :math:`\lambda_t > 0`; ``K = len(lambda_targets)``.
    meas_covs : array_like (2, 2) or (K, 2, 2)
        :math:`\Sigma_t` (symmetric positive definite), one for all targets or one each.
    lambda_clutter, clutter_area : float
        Uniform clutter :math:`c = \lambda_C / A_C` (``lambda_clutter = 0``: none). Ignored
        with a ``clutter_map``.
    clutter_map : ClutterMap or ClutterIntensity, optional
        A clutter map :math:`c(z)`, or any :class:`~smcmc.models.clutter_map.ClutterIntensity`,
        instead of the uniform intensity.
    """

    lambda_targets: np.ndarray
    meas_covs: np.ndarray = field(default_factory=lambda: np.eye(2))
    lambda_clutter: float = 2000.0
    clutter_area: float = 4.0e4
    clutter_map: ClutterIntensity | None = None

    def __post_init__(self) -> None:
        lam = np.atleast_1d(np.asarray(self.lambda_targets, dtype=float))
        if lam.ndim != 1 or lam.size < 1:
            raise ValueError(
                f"lambda_targets must hold one rate per target (K >= 1), got shape {lam.shape}"
            )
        k = lam.size
        covs = per_target("meas_covs", self.meas_covs, k, (MEAS_DIM, MEAS_DIM))
        if self.clutter_map is not None:
            check_intensity("clutter_map", self.clutter_map)
        # One target's uniform model validates its rate, covariance and constants.
        singles = tuple(
            PoissonClutterLikelihood(
                v.positive_float(f"lambda_targets[{t}]", lam[t]), self.lambda_clutter,
                self.clutter_area, _named(f"meas_covs[{t}]", covs[t]),
            )
            for t in range(k)
        )
        lam.setflags(write=False)
        covs = np.stack([s.meas_cov for s in singles])
        covs.setflags(write=False)
        set_ = object.__setattr__
        set_(self, "lambda_targets", lam)
        set_(self, "meas_covs", covs)
        set_(self, "lambda_clutter", singles[0].lambda_clutter)
        set_(self, "clutter_area", singles[0].clutter_area)
        set_(self, "_singles", singles)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MultiTargetLikelihood):
            return NotImplemented
        same_map = (self.clutter_map is None and other.clutter_map is None) or (
            self.clutter_map is not None and self.clutter_map == other.clutter_map
        )
        return (
            np.array_equal(self.lambda_targets, other.lambda_targets)
            and np.array_equal(self.meas_covs, other.meas_covs)
            and self.lambda_clutter == other.lambda_clutter
            and self.clutter_area == other.clutter_area
            and same_map
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def n_targets(self) -> int:
        return int(self.lambda_targets.size)

    def target(self, t: int) -> PoissonClutterLikelihood:
        """Target ``t`` alone in the uniform clutter (its one-target model)."""
        return self._singles[t]  # type: ignore[attr-defined]

    @cached_property
    def _constants(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        singles = self._singles  # type: ignore[attr-defined]
        prec = np.array([[s.precision[0, 0], s.precision[0, 1], s.precision[1, 1]]
                         for s in singles])
        a = np.array([math.exp(s.log_peak) for s in singles])
        big = np.array([float(np.linalg.eigvalsh(c)[-1]) for c in self.meas_covs])
        return prec, a, big

    def clutter_at(self, zx: np.ndarray, zy: np.ndarray) -> np.ndarray:
        """``c(z_i)`` at every point; ``ValueError`` for a point outside a clutter map, or an
        intensity outside its range (:func:`~smcmc.models.clutter_map.intensity_at`)."""
        if self.clutter_map is not None:
            return intensity_at(self.clutter_map, zx, zy)
        return np.full(np.shape(zx), self.lambda_clutter / self.clutter_area)

    def scan_record(self, zx: np.ndarray, zy: np.ndarray, index: bool = True) -> kt.Targets:
        """The kernels' record of a scan. ``index=False``: no cut-off (every share exact, as
        the full-data sums need); ``True``: the cut-offs of
        :func:`smcmc.kernels.likelihoods.targets.cutoffs` for this scan's size and smallest
        clutter intensity."""
        prec, a, big = self._constants
        c = np.ascontiguousarray(self.clutter_at(zx, zy), dtype=float)
        m = c.size
        if index:
            cut2 = kt.cutoffs(a, float(c.min()) if m else 0.0, m)
        else:
            cut2 = np.full(a.shape, math.inf)
        radius = np.sqrt(cut2 * big)
        for arr in (prec, a, cut2, radius, c):
            arr.setflags(write=False)
        return kt.Targets(prec, a, radius, cut2, c)

    @classmethod
    def warm_up_model(cls, uniform: PoissonClutterLikelihood) -> MultiTargetLikelihood:
        """A model of this class for :func:`smcmc.tracking.warm.warm_up`'s tiny one-target problem:
        ``uniform`` as one target. The kernels' numba types do not depend on ``K`` (records of
        arrays, particles ``(N, K, 4)``), so what it compiles serves every ``K``."""
        return cls([uniform.lambda_target], uniform.meas_cov, uniform.lambda_clutter,
                   uniform.clutter_area)

    def __repr__(self) -> str:
        where = f"clutter_map={self.clutter_map!r}" if self.clutter_map is not None else (
            f"lambda_clutter={self.lambda_clutter:g}, clutter_area={self.clutter_area:g}"
        )
        return (
            f"MultiTargetLikelihood(lambda_targets={self.lambda_targets.tolist()}, "
            f"meas_covs={self.meas_covs.tolist()}, {where})"
        )


def _named(name: str, cov: np.ndarray) -> np.ndarray:
    return v.spd_matrix(name, cov, MEAS_DIM)


def indexable(meas) -> bool:
    """Whether the multi-target kernels (and their index) compute ``meas``'s likelihood: the
    superposition model, and the one-target models it contains (uniform clutter, a clutter
    map). Another registered measurement model has formulas of its own, reached only through
    the measurement interface."""
    return type(meas) in (MultiTargetLikelihood, PoissonClutterLikelihood,
                          MappedClutterLikelihood)


def targets_record(meas, zx: np.ndarray, zy: np.ndarray, index: bool) -> kt.Targets:
    """The :class:`~smcmc.kernels.likelihoods.targets.Targets` record of a scan under ``meas``: its
    own for a :class:`MultiTargetLikelihood`, and for a one-target model (uniform clutter or a
    clutter map) that of the same model as one target, so that the multi-target kernels (and their
    index) serve one target too. ``ValueError`` for a model they do not compute
    (:func:`indexable`)."""
    if not indexable(meas):
        raise ValueError(
            f"the multi-target kernels do not compute the likelihood of "
            f"{type(meas).__name__}; track it with index=False"
        )
    if not isinstance(meas, MultiTargetLikelihood):
        meas = _as_one_target(meas)
    return meas.scan_record(zx, zy, index=index)


def _as_one_target(meas) -> MultiTargetLikelihood:
    cmap = getattr(meas, "clutter_map", None)
    if cmap is not None:
        return MultiTargetLikelihood([meas.lambda_target], meas.meas_cov, clutter_map=cmap)
    return MultiTargetLikelihood(
        [meas.lambda_target], meas.meas_cov, meas.lambda_clutter, meas.clutter_area
    )
