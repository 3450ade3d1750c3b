"""The tracking model of the paper: near-constant-velocity motion and the Poisson likelihood.

Each class is an immutable, validated parameter object (in the spirit of Stone Soup's
transition and measurement models); the numerical work is done by :mod:`smcmc.kernels`.
The other measurement models (:mod:`smcmc.models.clutter_map`,
:mod:`smcmc.models.superposition`) build on the uniform-clutter one and register with
:func:`register_measurement_model`, which is what :class:`TrackingModel` accepts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

import numpy as np
from scipy import optimize

from smcmc import _validation as v
from smcmc.kernels.likelihoods import terms
from smcmc.kernels.likelihoods import uniform as lk

#: The state is ``[x, y, vx, vy]``; only the position is observed (``H = [I_2 0]``).
STATE_DIM = 4
MEAS_DIM = 2


@dataclass(frozen=True)
class ConstantVelocity:
    r"""Near-constant-velocity motion, ``p(x_k | x_{k-1}) = N(x_k; A x_{k-1}, Q)``.

    Parameters
    ----------
    dt : float
        Sampling interval :math:`T_s = t_k - t_{k-1}` (> 0).
    sigma_x : float
        Process noise intensity :math:`\sigma_x` (> 0).

    Notes
    -----
    Paper, Section "Target and Sensor Modelling":
    :math:`A = [[I, T_s I], [0, I]]` and
    :math:`Q = \sigma_x^2 [[T_s^3/3 I, T_s^2/2 I], [T_s^2/2 I, T_s I]]`.
    """

    dt: float = 1.0
    sigma_x: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", v.positive_float("dt", self.dt))
        object.__setattr__(self, "sigma_x", v.positive_float("sigma_x", self.sigma_x))
        _check_interval(self.dt, self.sigma_x, "dt")

    def check_intervals(self, dts: np.ndarray, name: str) -> None:
        """Raise ``ValueError`` naming ``name`` unless ``Q`` is finite and invertible for every
        interval of ``dts`` (the entries of ``Q`` and ``Q^{-1}`` are monotone in ``T_s``, so the
        shortest and the longest decide)."""
        dts = np.asarray(dts, dtype=np.float64)
        if dts.size:
            for ts in {float(dts.min()), float(dts.max())}:
                _check_interval(ts, self.sigma_x, name)

    def transition_matrix(self, dt: float | None = None) -> np.ndarray:
        """``A`` for the interval ``dt`` (default: :attr:`dt`)."""
        ts = self.dt if dt is None else v.positive_float("dt", dt)
        a = np.eye(STATE_DIM)
        a[0, 2] = a[1, 3] = ts
        return a

    def noise_covariance(self, dt: float | None = None) -> np.ndarray:
        """``Q`` for the interval ``dt`` (default: :attr:`dt`).

        Raises ``ValueError`` naming ``dt`` when ``Q`` or its inverse is not finite in floating
        point for that interval.
        """
        if dt is None:
            ts = self.dt
        else:
            ts = v.positive_float("dt", dt)
            _check_interval(ts, self.sigma_x, "dt")
        i2 = np.eye(2)
        return self.sigma_x**2 * np.block(
            [[ts**3 / 3.0 * i2, ts**2 / 2.0 * i2], [ts**2 / 2.0 * i2, ts * i2]]
        )


@dataclass(frozen=True)
class PoissonClutterLikelihood:
    r"""Gilholm's Poisson target + uniform clutter likelihood (paper eq. (genlik)).

    Parameters
    ----------
    lambda_target : float
        Mean number of target points per scan, :math:`\lambda_X` (> 0).
    lambda_clutter : float
        Mean number of clutter points per scan, :math:`\lambda_C` (>= 0; 0 means no clutter).
    clutter_area : float
        Area :math:`A_C` of the region over which clutter is uniform (> 0).
    meas_cov : array_like, shape (2, 2)
        Covariance :math:`\Sigma` of a target point around the position (symmetric positive
        definite).

    Notes
    -----
    Per point, :math:`\ell_i(x) = \log(\lambda_X N(z_i; Hx, \Sigma) + c)` with
    :math:`c = \lambda_C / A_C`. Every term lies in :attr:`term_bounds`, and the spectral norm of
    its Hessian in :math:`Hx` never exceeds :attr:`hessian_bound` (the paper's ``Y``), whatever
    the point.
    """

    lambda_target: float = 500.0
    lambda_clutter: float = 2000.0
    clutter_area: float = 4.0e4
    meas_cov: np.ndarray = field(default_factory=lambda: np.eye(2))

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "lambda_target", v.positive_float("lambda_target", self.lambda_target))
        set_(self, "lambda_clutter", v.nonnegative_float("lambda_clutter", self.lambda_clutter))
        set_(self, "clutter_area", v.positive_float("clutter_area", self.clutter_area))
        set_(self, "meas_cov", v.spd_matrix("meas_cov", self.meas_cov, MEAS_DIM))
        self._check_constants()

    def _check_constants(self) -> None:
        """Every constant computed from the parameters must be a finite number: ``c`` (and
        ``log c`` when there is clutter), ``|Sigma|``, ``Sigma^{-1}``, ``log a`` and ``a`` itself
        (the kernels compute ``a e^{-q/2}``), and the scale ``lambda_max(Sigma^{-1})^{3/2}`` of
        :attr:`third_derivative_bound`."""
        lam_c, area = self.lambda_clutter, self.clutter_area
        c = lam_c / area
        if not math.isfinite(c) or (lam_c > 0.0 and c == 0.0):
            what = "overflows" if not math.isfinite(c) else "underflows to 0"
            raise ValueError(
                f"lambda_clutter / clutter_area: the clutter density c = {lam_c:g} / {area:g} "
                f"{what} in floating point; rescale the units of the clutter area"
            )
        with np.errstate(all="ignore"):
            det = float(np.linalg.det(self.meas_cov))
            eig = np.linalg.eigvalsh(self.meas_cov)
        if not (math.isfinite(det) and det > 0.0):
            raise ValueError(
                f"meas_cov: its determinant |Sigma| = {det:g} is not a finite positive number in "
                "floating point; rescale the units of the measurements"
            )
        if not (eig[0] >= 1.0 / MAX_SCALE and eig[-1] <= MAX_SCALE):
            # Sigma^-1 and the bounds Y ~ lambda_max(Sigma^-1), T ~ lambda_max(Sigma^-1)^1.5
            # are then finite, and so are the products of two precision entries.
            raise ValueError(
                f"meas_cov: its eigenvalues ({eig[0]:g}, {eig[-1]:g}) must lie in 1e-150 .. "
                "1e150, where its inverse and the bounds on the derivatives of the terms are "
                "finite; rescale the units of the measurements"
            )
        log_a = self.log_peak
        if not log_a < _LOG_MAX_FLOAT:
            raise ValueError(
                f"lambda_target: the peak target intensity a = lambda_target / (2 pi "
                f"sqrt|Sigma|) = e^{log_a:.6g} overflows in floating point (lambda_target "
                f"{self.lambda_target:g}, |Sigma| = {det:g}); lower lambda_target or rescale "
                "meas_cov"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PoissonClutterLikelihood):
            return NotImplemented
        return (
            self.lambda_target == other.lambda_target
            and self.lambda_clutter == other.lambda_clutter
            and self.clutter_area == other.clutter_area
            and np.array_equal(self.meas_cov, other.meas_cov)
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def clutter_density(self) -> float:
        """:math:`c = \\lambda_C / A_C`, the clutter intensity per unit area."""
        return self.lambda_clutter / self.clutter_area

    @cached_property
    def precision(self) -> np.ndarray:
        """:math:`\\Sigma^{-1}`."""
        p = np.linalg.inv(self.meas_cov)
        p = 0.5 * (p + p.T)
        p.setflags(write=False)
        return p

    @property
    def log_peak(self) -> float:
        """``log a``, with ``a = lambda_X / (2 pi sqrt|Sigma|)`` the peak target intensity."""
        return (
            math.log(self.lambda_target)
            - math.log(2.0 * math.pi)
            - 0.5 * math.log(float(np.linalg.det(self.meas_cov)))
        )

    @cached_property
    def kernel_record(self) -> lk.UniformClutter:
        """The constants as the kernels' record
        (:class:`~smcmc.kernels.likelihoods.uniform.UniformClutter`)."""
        c = self.clutter_density
        p = self.precision
        log_c = lk.log_of(c) if c > 0 else -math.inf
        return lk.UniformClutter(
            float(p[0, 0]), float(p[0, 1]), float(p[1, 1]), self.log_peak, c, float(log_c)
        )

    def scan_record(self, zx: np.ndarray, zy: np.ndarray) -> lk.UniformClutter:
        """The record the kernels use for a scan with points ``(zx, zy)``: with uniform clutter
        the same for every scan, :attr:`kernel_record`."""
        return self.kernel_record

    @property
    def _log_kappa(self) -> float:
        rec = self.kernel_record
        return rec.log_c - rec.log_a  # log(c / a)

    @property
    def term_bounds(self) -> tuple[float, float]:
        """Data-free bounds ``[log c, log(a + c)]`` of every term ``l_i`` (``-inf`` if c = 0)."""
        c = self.clutter_density
        lo = math.log(c) if c > 0 else -math.inf
        return lo, float(np.logaddexp(self.log_peak, lo))

    @cached_property
    def hessian_bound(self) -> float:
        r"""The paper's ``Y``: an upper bound on :math:`\|\nabla^2 \ell_i\|_2` over all points.

        With :math:`u = \Sigma^{-1/2}(z - Hx)` and :math:`t = \|u\|^2`, the Hessian is
        :math:`\Sigma^{-1/2}(-w I + w(1-w) u u^T)\Sigma^{-1/2}` where
        :math:`w(t) = 1 / (1 + (c/a) e^{t/2})`. The inner matrix has eigenvalues :math:`-w` and
        :math:`w((1-w)t - 1)`, so

        .. math:: Y = \lambda_{max}(\Sigma^{-1}) \sup_{t \ge 0} \max(w, |w((1-w)t - 1)|),

        attained along the leading eigenvector of :math:`\Sigma^{-1}`. The supremum over
        ``t`` is found on a dense grid, refined by a bounded scalar search, and inflated by a
        relative 1e-9 so that rounding never puts a point above it. It depends on the model only,
        not on the data (paper, Section "Implementation Considerations").
        """
        lam_max = float(np.linalg.eigvalsh(self.precision)[-1])
        return _finite_bound("Y", lam_max * sup_over_radius(self._log_kappa, hessian_profile))

    @cached_property
    def third_derivative_bound(self) -> float:
        r"""``T``: an upper bound on :math:`|\nabla^3 \ell_i(x)[u, u, u]| / \|u\|^3` over all
        points, positions and directions.

        It bounds the remainder of the second-order Taylor proxies (Bardenet, Doucet & Holmes
        2017, Section 7): :math:`|\ell_i(x) - T_2(x)| \le T \|h\|^3 / 6` with ``h`` the offset
        from the expansion point, and, by Banach's theorem on symmetric trilinear forms, the
        remainder's gradient is at most :math:`T \|h\|^2 / 2`.

        Notes
        -----
        Write :math:`\ell_i = \phi(s)`, :math:`s = q/2`, :math:`\phi(s) = \log(a e^{-s} + c)`.
        Then :math:`\phi' = -w`, :math:`\phi'' = w(1-w)` and :math:`\phi''' = -w(1-w)(1-2w)`.
        In whitened coordinates :math:`y = \Sigma^{-1/2}(x - z)`, with :math:`\tau = y^T v`
        and :math:`\|v\| = 1`,

        .. math:: D^3 \ell[v, v, v] = \phi''' \tau^3 + 3 \phi'' \tau
                  = w(1-w)\, \tau\, (3 - (1 - 2w) \tau^2), \qquad |\tau| \le r = \|y\|.

        Over :math:`\tau \in [0, r]` the modulus peaks at :math:`\tau = r`, or at the stationary
        point :math:`\tau = (1-2w)^{-1/2}` (value :math:`2 (1-2w)^{-1/2}`) when it lies inside.
        A direction :math:`u` in position space maps to :math:`v = \Sigma^{-1/2} u`, whose
        length is at most :math:`\lambda_{max}(\Sigma^{-1})^{1/2} \|u\|`, so
        :math:`T = \lambda_{max}(\Sigma^{-1})^{3/2} \sup_r(\cdot)`. The supremum over ``r`` is
        found as for :attr:`hessian_bound`. Without clutter ``w = 1`` and ``T = 0``: the terms
        are quadratic and the second-order proxies are exact.
        """
        if self.clutter_density == 0.0:
            return 0.0
        lam_max = float(np.linalg.eigvalsh(self.precision)[-1])
        return _finite_bound("T", lam_max**1.5 * sup_over_radius(self._log_kappa, third_profile))


#: ``log`` of the largest float64: ``a = exp(log a)`` must stay below it.
_LOG_MAX_FLOAT = math.log(np.finfo(np.float64).max)


#: Entries of ``Q``, ``Q^{-1}`` and eigenvalues of ``Sigma`` must lie in
#: ``[1 / MAX_SCALE, MAX_SCALE]``: the samplers multiply two of them (the 2 x 2 determinants of
#: their blocks, quadratic forms), and such a product of numbers in this range stays finite and
#: non-zero in float64.
MAX_SCALE = 1e150


def _check_interval(ts: float, sigma_x: float, name: str) -> None:
    """Raise ``ValueError`` unless every entry of ``Q(T_s)`` and of ``Q(T_s)^{-1}`` lies in
    ``[1 / MAX_SCALE, MAX_SCALE]``.

    The entries of ``Q`` are ``sigma_x^2 T_s^3 / 3``, ``sigma_x^2 T_s^2 / 2`` and
    ``sigma_x^2 T_s``, those of ``Q^{-1}`` ``12 / (sigma_x^2 T_s^3)``, ``6 / (sigma_x^2 T_s^2)``
    and ``4 / (sigma_x^2 T_s)``. The culprit named is ``name`` (``dt``, or the source of the
    intervals) when ``T_s^3`` alone leaves the range, ``sigma_x`` when ``sigma_x^2`` does, and
    both otherwise.
    """

    def ok(x: float) -> bool:
        return math.isfinite(x) and 1.0 / MAX_SCALE <= x <= MAX_SCALE

    def power(x: float, k: int) -> float:
        try:
            return x**k
        except OverflowError:
            return math.inf

    ts3, s2 = power(ts, 3), power(sigma_x, 2)
    try:
        entries = [s2 * ts3 / 3.0, s2 * ts * ts / 2.0, s2 * ts]
        # Q^-1 per axis: [[12 / (s2 T^3), -6 / (s2 T^2)], [., 4 / (s2 T)]] = [4/a, 3/b, 4/c].
        entries += [4.0 / entries[0], 3.0 / entries[1], 4.0 / entries[2]]
    except ZeroDivisionError:
        entries = [0.0]
    if all(ok(x) for x in entries):
        return
    if not ok(ts3):
        culprit = name
    elif not ok(s2):
        culprit = "sigma_x"
    else:
        culprit = f"{name} and sigma_x"
    raise ValueError(
        f"{culprit}: the process noise covariance Q = sigma_x^2 [[T^3/3, T^2/2], [T^2/2, T]] "
        f"or its inverse has an entry outside 1e-150 .. 1e150 for T = {ts:g} and sigma_x = "
        f"{sigma_x:g}, where the products the samplers form overflow or underflow; rescale "
        "the units of time or of the state"
    )


def _finite_bound(symbol: str, value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(
            f"meas_cov: the bound {symbol} on the derivatives of the log-likelihood terms is not "
            "finite in floating point; rescale the units of the measurements"
        )
    return value


def hessian_profile(t: np.ndarray | float, w: np.ndarray | float) -> np.ndarray | float:
    return np.maximum(w, np.abs(w * ((1.0 - w) * t - 1.0)))


def third_profile(t: np.ndarray | float, w: np.ndarray | float) -> np.ndarray | float:
    """``sup_{|tau| <= r} |w(1-w) tau (3 - (1-2w) tau^2)|`` at ``r^2 = t``."""
    r = np.sqrt(t)
    k = 1.0 - 2.0 * w
    at_edge = np.abs(r * (3.0 - k * t))
    # The interior stationary point exists only when k > 0 and r >= k^{-1/2}, i.e. k t >= 1.
    inside = np.where(k * t >= 1.0, 2.0 / np.sqrt(np.maximum(k, 1e-300)), 0.0)
    return w * (1.0 - w) * np.maximum(at_edge, inside)


def sup_over_radius(log_kappa: float, profile) -> float:
    """``sup_{t >= 0} profile(t, w(t))`` for a profile that vanishes as ``w`` does, with
    ``w(t) = 1 / (1 + kappa e^{t/2})`` and ``log_kappa = log(c / a)``."""

    def weight(t):
        return 1.0 / (1.0 + np.exp(np.minimum(log_kappa + 0.5 * t, 700.0)))

    # w falls from ~1 to ~0 around t* = -2 log(c/a); beyond t* + 200 every profile is < 1e-40.
    t_hi = max(0.0, -2.0 * log_kappa) + 200.0 if np.isfinite(log_kappa) else 200.0
    grid = np.linspace(0.0, t_hi, 200_001)
    vals = profile(grid, weight(grid))
    k = int(np.argmax(vals))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = optimize.minimize_scalar(
        lambda t: -profile(t, weight(t)),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-12},
    )
    best = max(float(vals[k]), float(-res.fun))
    return best * (1.0 + 1e-9)


class MeasurementModel(Protocol):
    """What the filters ask of a measurement model's Python object; the kernels reach its
    formulas through the record that :meth:`scan_record` returns
    (:mod:`smcmc.kernels.likelihoods.measurement`). Register a new class with
    :func:`register_measurement_model`."""

    lambda_target: float
    meas_cov: np.ndarray

    def scan_record(self, zx: np.ndarray, zy: np.ndarray) -> tuple: ...

    @property
    def term_bounds(self) -> tuple[float, float]: ...

    @property
    def hessian_bound(self) -> float: ...

    @property
    def third_derivative_bound(self) -> float: ...


#: The measurement models :class:`TrackingModel` accepts.
MEASUREMENT_MODELS: tuple[type, ...] = (PoissonClutterLikelihood,)


def register_measurement_model(cls: type) -> type:
    """Let :class:`TrackingModel` accept measurement models of class ``cls`` (a decorator)."""
    global MEASUREMENT_MODELS
    if cls not in MEASUREMENT_MODELS:
        MEASUREMENT_MODELS = (*MEASUREMENT_MODELS, cls)
    return cls


@dataclass(frozen=True)
class TrackingModel:
    """The whole state-space model: motion and measurement likelihood together.

    Parameters
    ----------
    motion : ConstantVelocity
    measurement : MeasurementModel
        A registered measurement model: :class:`PoissonClutterLikelihood` (uniform clutter)
        or :class:`smcmc.models.MappedClutterLikelihood` (a clutter map).
    """

    motion: ConstantVelocity = field(default_factory=ConstantVelocity)
    measurement: MeasurementModel = field(default_factory=PoissonClutterLikelihood)

    def __post_init__(self) -> None:
        if not isinstance(self.motion, ConstantVelocity):
            raise ValueError(f"motion must be a ConstantVelocity, got {type(self.motion).__name__}")
        if not isinstance(self.measurement, MEASUREMENT_MODELS):
            names = ", ".join(cls.__name__ for cls in MEASUREMENT_MODELS)
            raise ValueError(
                f"measurement must be one of the registered measurement models ({names}), got "
                f"{type(self.measurement).__name__}"
            )

    def _kernel_args(self, points: np.ndarray, state: np.ndarray) -> tuple:
        z = v.points_array("points", points)
        pos = v.finite_array("state", np.asarray(state, dtype=float)[:2], (2,))
        zx, zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
        return self.measurement.scan_record(zx, zy), zx, zy, float(pos[0]), float(pos[1])

    def log_terms(self, points: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Every ``l_i`` of ``points`` ``(M, 2)`` at ``state`` (4,) or position (2,)."""
        return terms.log_terms(*self._kernel_args(points, state))

    def log_likelihood(self, points: np.ndarray, state: np.ndarray) -> float:
        """``log p(z_k | x_k)`` up to the constant of eq. (genlik): ``sum_i l_i``."""
        return float(terms.log_likelihood(*self._kernel_args(points, state)))

    def gradients(self, points: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Per-point gradients in the position, ``(M, 2)`` (paper eq. (gradient))."""
        return terms.gradients(*self._kernel_args(points, state))

    def hessians(self, points: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Per-point Hessians in the position, ``(M, 2, 2)`` (paper eq. (Hessian))."""
        return terms.hessians(*self._kernel_args(points, state))

    def third_derivatives(self, points: np.ndarray, state: np.ndarray) -> np.ndarray:
        r"""Per-point third-derivative tensors in the position, ``(M, 2, 2, 2)``.

        With :math:`g = \Sigma^{-1}(Hx - z)` and the notation of
        :attr:`PoissonClutterLikelihood.third_derivative_bound`:
        :math:`\partial^3 \ell_i / \partial x_a \partial x_b \partial x_c = \phi''' g_a g_b g_c
        + \phi'' (P_{ab} g_c + P_{ac} g_b + P_{bc} g_a)`.
        """
        return terms.third_derivatives(*self._kernel_args(points, state))
