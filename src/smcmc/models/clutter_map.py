r"""Clutter maps: a clutter intensity that varies in space, and the likelihood that uses one.

The paper's clutter is uniform, :math:`c = \lambda_C / A_C` (Section "Target and Sensor
Modelling"). A real sensor's is not: sea or ground returns, wakes and buildings make some cells
of the surveillance region far denser than others. A :class:`ClutterMap` is a grid of clutter
intensities per unit area, :math:`c(z)`, and :class:`MappedClutterLikelihood` is the paper's
likelihood with :math:`c` replaced by :math:`c(z_i)` at each point,

.. math:: \ell_i(x) = \log(\lambda_X N(z_i; Hx, \Sigma) + c(z_i)),

which is Gilholm's Poisson likelihood (eq. (genlik)) for clutter that is a Poisson process of
intensity :math:`c(z)`. The map is evaluated once per point when a scan is loaded
(:meth:`MappedClutterLikelihood.scan_record`); the kernels
(:mod:`smcmc.kernels.likelihoods.clutter_map`) read the per-point values.

Any clutter intensity of one's own (:class:`ClutterIntensity`: ``evaluate``, ``c_min``,
``c_max``, in Python) takes a map's place, in :class:`MappedClutterLikelihood` and in
:class:`smcmc.models.MultiTargetLikelihood`, and so reaches every sampler, any number of targets
and the spatial index: the kernels need its values at the points and the range in which they lie
(the derivative bounds hold over that range), nothing else.

File formats (:meth:`ClutterMap.from_file`, :meth:`ClutterMap.save`)
---------------------------------------------------------------------
``.npz``
    Arrays ``intensity`` (ny, nx) and ``extent`` (4,) = ``(xmin, xmax, ymin, ymax)``.
``.csv``
    A first line ``# extent: xmin xmax ymin ymax``, then ``ny`` lines of ``nx`` comma-separated
    intensities. Line ``j`` (0-based, after the header) is the row of cells with ``y`` in
    ``[ymin + j dy, ymin + (j + 1) dy)``: the first grid line is the *bottom* row (smallest
    ``y``), as in the array (``intensity[j, i]``, ``origin="lower"`` in matplotlib's terms).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from smcmc import _validation as v
from smcmc import limits
from smcmc.atomic import atomic_write
from smcmc.kernels.likelihoods import clutter_map as kcm
from smcmc.models.base import PoissonClutterLikelihood, register_measurement_model

#: Points of the sampled (log kappa) range at which the derivative bounds are evaluated; see
#: :attr:`MappedClutterLikelihood.hessian_bound`.
KAPPA_GRID = 9
#: Cells a map may hold (a 4096 x 4096 grid): far beyond any sensor's map, small enough that a
#: typo in a shape is an error rather than a request for gigabytes.
MAX_CELLS = 1 << 24

_EXTENT_LINE = re.compile(r"^\s*#\s*extent\s*:\s*(.*)$", re.IGNORECASE)


@runtime_checkable
class ClutterIntensity(Protocol):
    r"""What the likelihoods ask of a clutter intensity :math:`c(z)` (points per scan per unit
    area): :class:`ClutterMap` is one; a class of one's own with these three members is another.

    ``c_min`` and ``c_max`` bound every value ``evaluate`` returns, ``0 < c_min <= c_max``
    (finite): the Hessian and third-derivative bounds of the subsampling samplers are taken
    over that range, and a value outside it is refused when the scan is loaded
    (:func:`intensity_at`). Optional: ``expected_count`` (:math:`\int c\, dA`) and ``area``,
    which :attr:`MappedClutterLikelihood.lambda_clutter` and ``clutter_area`` report (NaN
    without them).
    """

    @property
    def c_min(self) -> float: ...

    @property
    def c_max(self) -> float: ...

    def evaluate(self, x: np.ndarray, y: np.ndarray) -> np.ndarray: ...


def check_intensity(name: str, obj: Any) -> ClutterIntensity:
    """``obj`` if it is a :class:`ClutterIntensity` whose range is finite with ``0 < c_min <=
    c_max``; ``ValueError`` naming ``name`` otherwise."""
    if not isinstance(obj, ClutterIntensity) or not callable(getattr(obj, "evaluate", None)):
        raise ValueError(
            f"{name} must be a ClutterMap or a clutter intensity with evaluate(x, y), c_min and "
            f"c_max, got {type(obj).__name__}"
        )
    lo, hi = obj.c_min, obj.c_max
    try:
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: c_min and c_max must be numbers, got {lo!r}, {hi!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
        raise ValueError(
            f"{name}: its range must be finite with 0 < c_min <= c_max, got c_min = {lo:g}, "
            f"c_max = {hi:g} (the bound Y on the terms' Hessians grows without limit as c -> 0)"
        )
    return obj


def intensity_at(obj: ClutterIntensity, zx: np.ndarray, zy: np.ndarray) -> np.ndarray:
    """``c(z_i)`` at every point, float64 ``(M,)``, checked: finite and within ``[c_min,
    c_max]``, or ``ValueError`` naming the first point where it is not (the samplers' bounds
    rest on that range)."""
    zx, zy = np.asarray(zx, dtype=float), np.asarray(zy, dtype=float)
    c = np.ascontiguousarray(obj.evaluate(zx, zy), dtype=np.float64)
    if c.shape != zx.shape:
        raise ValueError(
            f"clutter_map: evaluate returned shape {c.shape} for {zx.size} point(s); it must "
            "return one intensity per point"
        )
    lo, hi = float(obj.c_min), float(obj.c_max)
    bad = ~((c >= lo) & (c <= hi))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"clutter_map: evaluate returned {c[k]:g} at ({zx[k]:g}, {zy[k]:g}), outside its "
            f"range c_min .. c_max = {lo:g} .. {hi:g} ({int(bad.sum())} point(s) so); widen the "
            "range or fix evaluate"
        )
    return c


@dataclass(frozen=True, eq=False)
class ClutterMap:
    r"""A clutter intensity per unit area, piecewise constant on a regular grid.

    Parameters
    ----------
    intensity : array_like, shape (ny, nx)
        :math:`c` in each cell, points per scan per unit area; finite and > 0 everywhere.
        ``intensity[j, i]`` is the cell ``x in [xmin + i dx, xmin + (i + 1) dx)``,
        ``y in [ymin + j dy, ymin + (j + 1) dy)`` with ``dx = (xmax - xmin) / nx`` and
        ``dy = (ymax - ymin) / ny``; points on the upper edges belong to the last cells.
    extent : array_like, shape (4,)
        ``(xmin, xmax, ymin, ymax)``, finite, ``xmin < xmax`` and ``ymin < ymax``.

    Notes
    -----
    Piecewise constant, not interpolated: :math:`\int c\, dA` is then exactly the sum of the
    cells' counts, a draw from the map is exact (a cell by its count, then a uniform point in
    it), and the map's range :math:`[c_{min}, c_{max}]`, which the derivative bounds need, is
    exactly the range of the cells.

    A zero cell is refused: with :math:`c_i \to 0` the Hessian bound ``Y`` of the
    subsampling samplers grows like :math:`\log(a / c)` without limit
    (:attr:`MappedClutterLikelihood.hessian_bound`), so a map with an empty cell has no ``Y``.
    Give such cells a small floor instead (a clutter-free sensor is the uniform model with
    ``lambda_clutter = 0``).
    """

    intensity: np.ndarray
    extent: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        arr = np.asarray(self.intensity)
        if arr.dtype.kind not in "iuf" or arr.dtype == np.bool_:
            raise ValueError(
                f"clutter_map: intensity must hold real numbers, got dtype {arr.dtype}"
            )
        arr = np.array(arr, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ValueError(
                f"clutter_map: intensity must be a 2-D grid (ny, nx) with at least one cell, "
                f"got shape {arr.shape}"
            )
        if arr.size > MAX_CELLS:
            raise ValueError(
                f"clutter_map: intensity has {arr.size:,} cells, above the {MAX_CELLS:,} allowed"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError("clutter_map: intensity holds NaN or infinite values")
        if np.any(arr < 0):
            raise ValueError(
                f"clutter_map: intensity must be > 0 in every cell, got a negative value "
                f"({arr.min():g})"
            )
        if not np.any(arr > 0):
            raise ValueError("clutter_map: intensity is zero in every cell; for no clutter use "
                             "the uniform model with lambda_clutter = 0")
        if np.any(arr == 0):
            raise ValueError(
                f"clutter_map: intensity is zero in {int(np.sum(arr == 0))} cell(s); the "
                "bound on the terms' Hessians (Y) is unbounded as c -> 0, so give those cells "
                "a small positive floor"
            )
        ext = v.finite_array("clutter_map extent", np.asarray(self.extent, dtype=float), (4,))
        ext = v.bounded_array("clutter_map extent", ext)
        x0, x1, y0, y1 = (float(e) for e in ext)
        if not (x0 < x1 and y0 < y1):
            raise ValueError(
                f"clutter_map: extent must be (xmin, xmax, ymin, ymax) with xmin < xmax and "
                f"ymin < ymax, got ({x0:g}, {x1:g}, {y0:g}, {y1:g})"
            )
        area = (x1 - x0) * (y1 - y0)
        if not (math.isfinite(area) and area > 0.0):
            raise ValueError(f"clutter_map: the extent's area {area:g} is not finite")
        if not math.isfinite(self._total(arr, area)):
            raise ValueError("clutter_map: the expected clutter count overflows")
        arr.setflags(write=False)
        object.__setattr__(self, "intensity", arr)
        object.__setattr__(self, "extent", (x0, x1, y0, y1))

    @staticmethod
    def _total(arr: np.ndarray, area: float) -> float:
        return float(arr.sum() * (area / arr.size))

    # --- constructors ------------------------------------------------------------------------

    @classmethod
    def uniform(cls, c: float, extent: tuple[float, float, float, float]) -> ClutterMap:
        """A one-cell map of intensity ``c`` over ``extent``: the uniform model's clutter."""
        return cls(np.full((1, 1), float(c)), extent)

    @classmethod
    def from_function(
        cls,
        fn: Callable[[np.ndarray, np.ndarray], Any],
        extent: tuple[float, float, float, float],
        shape: tuple[int, int],
    ) -> ClutterMap:
        """Sample ``fn(x, y)`` (vectorised over arrays) at the centres of a ``shape = (ny, nx)``
        grid over ``extent``."""
        ny = v.positive_int("clutter_map shape[0]", shape[0])
        nx = v.positive_int("clutter_map shape[1]", shape[1])
        if ny * nx > MAX_CELLS:
            raise ValueError(f"clutter_map: shape {ny} x {nx} is above the {MAX_CELLS:,} cells")
        x0, x1, y0, y1 = (float(e) for e in extent)
        xs = x0 + (np.arange(nx) + 0.5) * ((x1 - x0) / nx)
        ys = y0 + (np.arange(ny) + 0.5) * ((y1 - y0) / ny)
        gx, gy = np.meshgrid(xs, ys)
        vals = np.broadcast_to(np.asarray(fn(gx, gy), dtype=float), (ny, nx))
        return cls(np.array(vals), (x0, x1, y0, y1))

    @classmethod
    def from_file(cls, path: str | Path) -> ClutterMap:
        """Read a map from ``.npz`` or ``.csv`` (formats in the module docstring).

        Raises ``ValueError`` naming the file for a missing or malformed file or bad values.
        """
        path = Path(path)
        where = f"clutter map file {str(path)!r}"
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".csv"):
            raise ValueError(f"{where}: must end in .npz or .csv")
        if not path.is_file():
            raise ValueError(f"{where} does not exist")
        try:
            if suffix == ".npz":
                limits.check_npz_file(path, where)
                with np.load(path, allow_pickle=False) as f:
                    missing = [k for k in ("intensity", "extent") if k not in f.files]
                    if missing:
                        raise ValueError(f"missing array(s) {', '.join(missing)}")
                    intensity, extent = np.asarray(f["intensity"]), np.asarray(f["extent"])
            else:
                intensity, extent = _read_csv(path)
            return cls(intensity, extent)
        except ValueError as exc:
            msg = str(exc).removeprefix("clutter_map: ")
            raise ValueError(f"{where}: {msg}") from None
        except Exception as exc:  # zip, OS and parser errors all mean "malformed file"
            raise ValueError(f"{where} could not be read: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write the map as ``.npz`` or ``.csv`` (read back bit for bit by :meth:`from_file`)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            atomic_write(
                path,
                lambda tmp: np.savez_compressed(
                    tmp, intensity=self.intensity, extent=np.array(self.extent)
                ),
            )
        elif suffix == ".csv":
            lines = ["# extent: " + " ".join(repr(e) for e in self.extent)]
            lines += [",".join(repr(float(x)) for x in row) for row in self.intensity]
            atomic_write(path, lambda tmp: tmp.write_text("\n".join(lines) + "\n"))
        else:
            raise ValueError(f"clutter map file must end in .npz or .csv; got {path.name!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values (floats written by ``repr`` round-trip exactly)."""
        return {"intensity": self.intensity.tolist(), "extent": list(self.extent)}

    @classmethod
    def from_dict(cls, data: Any) -> ClutterMap:
        """Inverse of :meth:`to_dict`."""
        if not isinstance(data, dict) or set(data) != {"intensity", "extent"}:
            raise ValueError("clutter_map: a record must have exactly the keys intensity, extent")
        return cls(np.asarray(data["intensity"], dtype=float), data["extent"])

    # --- properties --------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return self.intensity.shape  # type: ignore[return-value]

    @property
    def cell_area(self) -> float:
        x0, x1, y0, y1 = self.extent
        return (x1 - x0) * (y1 - y0) / self.intensity.size

    @property
    def area(self) -> float:
        """Area of the extent."""
        x0, x1, y0, y1 = self.extent
        return (x1 - x0) * (y1 - y0)

    @property
    def center(self) -> tuple[float, float]:
        x0, x1, y0, y1 = self.extent
        return 0.5 * (x0 + x1), 0.5 * (y0 + y1)

    @property
    def expected_count(self) -> float:
        r""":math:`\int c\, dA`, the mean number of clutter points per scan."""
        return self._total(self.intensity, self.area)

    @property
    def c_min(self) -> float:
        return float(self.intensity.min())

    @property
    def c_max(self) -> float:
        return float(self.intensity.max())

    @property
    def is_uniform(self) -> bool:
        return self.c_min == self.c_max

    # --- evaluation and simulation -----------------------------------------------------------

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which points lie in the closed extent."""
        x0, x1, y0, y1 = self.extent
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)

    def evaluate(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``c(x, y)`` at every point (float64, the shape of ``x``).

        Raises ``ValueError`` naming the first point outside the extent: the map says nothing
        about the clutter there, and guessing would bias the likelihood without a trace.
        """
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        inside = self.contains(x, y)
        if not np.all(inside):
            k = int(np.flatnonzero(~inside.ravel())[0])
            x0, x1, y0, y1 = self.extent
            raise ValueError(
                f"clutter_map: {int(np.sum(~inside))} point(s) lie outside the map's extent "
                f"x {x0:g}..{x1:g}, y {y0:g}..{y1:g}, the first at "
                f"({x.ravel()[k]:g}, {y.ravel()[k]:g}); use a map that covers the scans"
            )
        ny, nx = self.intensity.shape
        x0, x1, y0, y1 = self.extent
        ix = np.clip(np.floor((x - x0) * (nx / (x1 - x0))).astype(np.int64), 0, nx - 1)
        iy = np.clip(np.floor((y - y0) * (ny / (y1 - y0))).astype(np.int64), 0, ny - 1)
        return np.ascontiguousarray(self.intensity[iy, ix], dtype=np.float64)

    def draw_points(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` clutter points ``(n, 2)``: cells drawn with probability proportional to their
        count ``c * cell_area`` (equal areas, so to ``c``), then a uniform point in the cell."""
        ny, nx = self.intensity.shape
        p = self.intensity.ravel() / self.intensity.sum()
        cells = rng.choice(p.size, size=n, p=p)
        iy, ix = np.divmod(cells, nx)
        x0, x1, y0, y1 = self.extent
        dx, dy = (x1 - x0) / nx, (y1 - y0) / ny
        px = x0 + (ix + rng.uniform(size=n)) * dx
        py = y0 + (iy + rng.uniform(size=n)) * dy
        # Rounding may put a point a hair beyond the upper edge; the extent is closed.
        return np.column_stack([np.minimum(px, x1), np.minimum(py, y1)])

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """One scan's clutter: a Poisson count of mean :attr:`expected_count`, then
        :meth:`draw_points`."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        return self.draw_points(rng, int(rng.poisson(self.expected_count)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ClutterMap):
            return NotImplemented
        return self.extent == other.extent and np.array_equal(self.intensity, other.intensity)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        ny, nx = self.shape
        return (
            f"ClutterMap({ny}x{nx} cells over {self.extent}, c in [{self.c_min:g}, "
            f"{self.c_max:g}], {self.expected_count:g} points per scan)"
        )


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    limits.check_table_file(path, ".csv", f"clutter map file {str(path)!r}")
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines:
        raise ValueError("is empty; need a line '# extent: xmin xmax ymin ymax' and grid rows")
    m = _EXTENT_LINE.match(lines[0])
    if m is None:
        raise ValueError("first line must be '# extent: xmin xmax ymin ymax'")
    try:
        extent = np.array([float(t) for t in m.group(1).replace(",", " ").split()])
    except ValueError:
        raise ValueError("the extent line must hold 4 numbers") from None
    if extent.size != 4:
        raise ValueError(f"the extent line must hold 4 numbers, got {extent.size}")
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            rows.append([float(t) for t in line.split(",")])
        except ValueError:
            raise ValueError(f"line {k} must hold comma-separated numbers") from None
    if not rows:
        raise ValueError("holds no grid rows after the extent line")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise ValueError(f"grid rows must all hold the same number of values, got {sorted(widths)}")
    return np.array(rows), extent


def uniform_models_over(
    lambda_target: float, meas_cov: np.ndarray, c_lo: float, c_hi: float
) -> tuple[PoissonClutterLikelihood, ...]:
    """Uniform models of intensities spread geometrically over ``[c_lo, c_hi]``, the two ends
    exactly (one model when they are equal), each of area 1 so that ``c = lambda_C / A_C``
    exactly: the bounds ``Y`` and ``T`` of a term whose clutter intensity may be anywhere in
    the range are the largest of theirs (:attr:`MappedClutterLikelihood.hessian_bound`)."""
    if c_lo == c_hi:
        return (PoissonClutterLikelihood(lambda_target, c_lo, 1.0, meas_cov),)
    cs = np.geomspace(c_lo, c_hi, KAPPA_GRID)
    cs[0], cs[-1] = c_lo, c_hi
    return tuple(PoissonClutterLikelihood(lambda_target, float(c), 1.0, meas_cov) for c in cs)


@register_measurement_model
@dataclass(frozen=True, eq=False)
class MappedClutterLikelihood:
    r"""Gilholm's Poisson likelihood with a clutter map: :math:`\ell_i = \log(\lambda_X
    N(z_i; Hx, \Sigma) + c(z_i))` (paper eq. (genlik) with :math:`c` a function of the point).

    Parameters
    ----------
    lambda_target : float
        Mean number of target points per scan, :math:`\lambda_X` (> 0).
    clutter_map : ClutterMap or ClutterIntensity
        The clutter intensity :math:`c(z)`: a map, or any :class:`ClutterIntensity`.
    meas_cov : array_like, shape (2, 2)
        Covariance :math:`\Sigma` of a target point around the position.

    Notes
    -----
    The bounds the subsampling samplers need (:attr:`term_bounds`, :attr:`hessian_bound`,
    :attr:`third_derivative_bound`) hold for every point whatever its :math:`c_i`, as long as
    :math:`c_i` lies in the map's range :math:`[c_{min}, c_{max}]`: they are the uniform
    model's bounds taken over that range. With a constant map they *are* the uniform model's,
    bit for bit.
    """

    lambda_target: float
    clutter_map: ClutterIntensity
    meas_cov: np.ndarray = field(default_factory=lambda: np.eye(2))

    def __post_init__(self) -> None:
        check_intensity("clutter_map", self.clutter_map)
        # The uniform model validates lambda_target and meas_cov and owns log a and Sigma^-1.
        base = PoissonClutterLikelihood(self.lambda_target, 0.0, 1.0, self.meas_cov)
        object.__setattr__(self, "lambda_target", base.lambda_target)
        object.__setattr__(self, "meas_cov", base.meas_cov)
        object.__setattr__(self, "_base", base)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MappedClutterLikelihood):
            return NotImplemented
        return (
            self.lambda_target == other.lambda_target
            and self.clutter_map == other.clutter_map
            and np.array_equal(self.meas_cov, other.meas_cov)
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def lambda_clutter(self) -> float:
        r""":math:`\int c\, dA`, the mean clutter count per scan (for code that reads it; NaN
        for an intensity that does not state it)."""
        return float(getattr(self.clutter_map, "expected_count", math.nan))

    @property
    def clutter_area(self) -> float:
        """Area of the map's extent (NaN for an intensity that does not state it)."""
        return float(getattr(self.clutter_map, "area", math.nan))

    @property
    def precision(self) -> np.ndarray:
        """:math:`\\Sigma^{-1}`."""
        return self._base.precision  # type: ignore[attr-defined]

    @property
    def log_peak(self) -> float:
        """``log a``, with ``a = lambda_X / (2 pi sqrt|Sigma|)`` the peak target intensity."""
        return self._base.log_peak  # type: ignore[attr-defined]

    @cached_property
    def _head(self) -> tuple[float, float, float, float]:
        p = self.precision
        return float(p[0, 0]), float(p[0, 1]), float(p[1, 1]), self.log_peak

    def scan_record(self, zx: np.ndarray, zy: np.ndarray) -> kcm.MappedClutter:
        """The kernels' record for a scan: ``c(z_i)`` and ``log c(z_i)`` of every point, in the
        scan's order. ``ValueError`` if a point lies outside the map's extent, or an intensity
        outside its range (:func:`intensity_at`)."""
        c = intensity_at(self.clutter_map, zx, zy)
        log_c = kcm.log_of_each(c)
        c.setflags(write=False)
        log_c.setflags(write=False)
        return kcm.MappedClutter(*self._head, c, log_c)

    @property
    def term_bounds(self) -> tuple[float, float]:
        """Data-free bounds ``[log c_min, log(a + c_max)]`` of every term ``l_i``."""
        lo = math.log(self.clutter_map.c_min)
        hi = math.log(self.clutter_map.c_max)
        return lo, float(np.logaddexp(self.log_peak, hi))

    @cached_property
    def _kappa_models(self) -> tuple[PoissonClutterLikelihood, ...]:
        """Uniform models at intensities spread geometrically over ``[c_min, c_max]``, the two
        ends exactly (one model for a constant map)."""
        return uniform_models_over(
            self.lambda_target, self.meas_cov, self.clutter_map.c_min, self.clutter_map.c_max
        )

    @cached_property
    def hessian_bound(self) -> float:
        r"""The paper's ``Y`` for every point whose :math:`c_i` lies in the map's range.

        The uniform model's ``Y`` (:attr:`PoissonClutterLikelihood.hessian_bound`) is
        :math:`\lambda_{max}(\Sigma^{-1}) \sup_t \max(w, |w((1-w)t - 1)|)` with
        :math:`w(t) = 1 / (1 + \kappa e^{t/2})`, :math:`\kappa = c / a`. A point's Hessian
        depends on its own :math:`c_i` only, so the map's ``Y`` is the supremum of that over
        :math:`\kappa \in [c_{min}/a, c_{max}/a]`. The supremum over ``t`` is non-increasing in
        :math:`\kappa` (fewer clutter points keep ``w`` near 1 farther out, where
        :math:`w(1-w)t` grows like :math:`\log(a/c)`; checked on :math:`\log\kappa \in [-60,
        20]` by the tests), so the :math:`c_{min}` end decides; the bound is nevertheless the
        maximum over :data:`KAPPA_GRID` intensities spread over the range, both ends included,
        so that it does not rest on that monotonicity alone at the grid's resolution.
        """
        return max(m.hessian_bound for m in self._kappa_models)

    @cached_property
    def third_derivative_bound(self) -> float:
        r"""``T`` (:attr:`PoissonClutterLikelihood.third_derivative_bound`) over the map's
        range of :math:`c`, taken as :attr:`hessian_bound` takes ``Y``: the supremum of the
        third-derivative profile is non-increasing in :math:`\kappa` as well."""
        return max(m.third_derivative_bound for m in self._kappa_models)

    @classmethod
    def warm_up_model(cls, uniform: PoissonClutterLikelihood) -> MappedClutterLikelihood:
        """A model of this class whose records have the same numba type as every other's, for
        :func:`smcmc.tracking.warm.warm_up`: the uniform ``uniform`` as a one-cell map over a square
        of its clutter area, centred at the origin."""
        h = 0.5 * math.sqrt(uniform.clutter_area)
        cmap = ClutterMap.uniform(uniform.clutter_density, (-h, h, -h, h))
        return cls(uniform.lambda_target, cmap, uniform.meas_cov)

    def __repr__(self) -> str:
        return (
            f"MappedClutterLikelihood(lambda_target={self.lambda_target:g}, "
            f"clutter_map={self.clutter_map!r}, meas_cov={self.meas_cov.tolist()})"
        )

