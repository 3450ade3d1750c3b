"""Input checks shared by the public objects.

Every check raises ``ValueError`` whose message starts with the parameter's name, so that the
command line can print it as one line and users see at once which argument is wrong.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def positive_float(name: str, value: Any) -> float:
    """Return ``value`` as a float, rejecting non-numbers, non-finite values and values <= 0."""
    x = _as_float(name, value)
    if not x > 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return x


def nonnegative_float(name: str, value: Any) -> float:
    """Return ``value`` as a float, rejecting non-finite and negative values."""
    x = _as_float(name, value)
    if x < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return x


def open_unit_float(name: str, value: Any) -> float:
    """Return ``value`` as a float strictly inside (0, 1)."""
    x = _as_float(name, value)
    if not 0.0 < x < 1.0:
        raise ValueError(f"{name} must lie in (0, 1), got {value!r}")
    return x


def unit_float(name: str, value: Any) -> float:
    """Return ``value`` as a float in the closed interval [0, 1]."""
    x = _as_float(name, value)
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    return x


def greater_than_one(name: str, value: Any) -> float:
    """Return ``value`` as a finite float strictly greater than 1."""
    x = _as_float(name, value)
    if not x > 1.0:
        raise ValueError(f"{name} must be > 1, got {value!r}")
    return x


#: The largest integer accepted anywhere: the compiled kernels hold counts in int64.
MAX_INT = int(np.iinfo(np.int64).max)


def positive_int(name: str, value: Any) -> int:
    """Return ``value`` as an int in ``[1, 2^63 - 1]`` (booleans and non-integral floats are
    rejected)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return _int64(name, value)


def nonnegative_int(name: str, value: Any) -> int:
    """Return ``value`` as an int in ``[0, 2^63 - 1]`` (integral floats accepted, booleans
    rejected)."""
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return _int64(name, value)


def _int64(name: str, value: Any) -> int:
    if value > MAX_INT:
        raise ValueError(f"{name} must be at most 2^63 - 1 = {MAX_INT}, got {value!r}")
    return int(value)


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x


def finite_array(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """Return a read-only float64 copy of ``value`` with the given shape (``None`` = any size)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {type(value).__name__}") from None
    wrong = arr.ndim != len(shape) or any(
        s is not None and s != n for s, n in zip(shape, arr.shape, strict=True)
    )
    if wrong:
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values (found NaN or infinity)")
    arr.setflags(write=False)
    return arr


def spd_matrix(name: str, value: Any, dim: int) -> np.ndarray:
    """Return a read-only symmetric positive definite ``dim x dim`` matrix.

    Symmetry is checked to a relative tolerance of 1e-10 and then enforced exactly, so that
    Cholesky factors and inverses computed from it are reproducible.
    """
    arr = finite_array(name, value, (dim, dim)).copy()
    scale = max(1.0, float(np.max(np.abs(arr))))
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-10 * scale):
        raise ValueError(f"{name} must be symmetric")
    with np.errstate(over="ignore"):
        sym = 0.5 * (arr + arr.T)
    if not np.all(np.isfinite(sym)):
        # arr + arr.T overflowed; halving first gives the same bits wherever it did not.
        sym = 0.5 * arr + 0.5 * arr.T
    arr = sym
    try:
        with np.errstate(all="ignore"):
            chol = np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite") from None
    if not np.all(np.isfinite(chol)):
        raise ValueError(f"{name}: its Cholesky factor is not finite in floating point")
    arr.setflags(write=False)
    return arr


#: Largest magnitude of a state or of a covariance entry given by the user (prior mean and
#: covariance, initial state): beyond it the squared distances and the products of covariance
#: entries that the filters form overflow float64.
MAX_MAGNITUDE = 1e150


def bounded_array(name: str, arr: np.ndarray, limit: float = MAX_MAGNITUDE) -> np.ndarray:
    """Return ``arr`` if every entry's magnitude is at most ``limit``, else raise naming it."""
    big = float(np.max(np.abs(arr))) if arr.size else 0.0
    if big > limit:
        raise ValueError(
            f"{name}: an entry of magnitude {big:g} exceeds {limit:g}, beyond which the "
            "filters' squared distances overflow; rescale the units of the state"
        )
    return arr


def points_array(name: str, value: Any) -> np.ndarray:
    """Return an ``(M, 2)`` float64 array of finite points (``M = 0`` allowed)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric (M, 2) array of points") from None
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    return finite_array(name, arr, (None, 2))
