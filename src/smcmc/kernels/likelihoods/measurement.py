"""The measurement-model interface of the kernels: what every sampler may ask of a likelihood.

A measurement model is a typed record of its constants (a ``NamedTuple``, so that numba types it
and caches the kernels compiled for it) plus one module of compiled functions, registered here
with :func:`register`. The kernels call the functions below; each call is resolved at compile
time, by the record's type, to the registered module's function (``numba.extending.overload``),
so the interface costs nothing at run time and the kernels' on-disk cache keeps working (a
first-class function or a closure would be recompiled in every new process).

What a model provides (each module documents its formulas):

``log_term(rec, i, dx, dy)``
    ``l_i`` of point ``i`` of the scan at the offset ``(dx, dy) = z_i - Hx``.
``row_log_term(rec, row, dx, dy)``
    The same for a row of the packed points (:func:`pack_points`), which strata reorder.
``grad_term(rec, i, dx, dy)``
    ``(w_i, grad l_i)``: the target weight and the gradient in ``Hx``.
``loglik_sum(rec, zx, zy, px, py)``
    ``sum_i l_i`` at the position ``(px, py)``: the full-data samplers' hot loop.
``pack_points(rec, zx, zy)``
    The packed ``(M, W)`` rows of :mod:`smcmc.kernels.subsampling.proxy`, ``W >= PACKED_WIDTH``;
    columns from ``PACKED_WIDTH`` on hold what the model needs per point.
``expansion_row(rec, row, dx, dy)``
    ``(near, l_i - base, w_i, g_x, g_y, H_xx, H_xy, H_yy)`` of a packed row at the expansion
    point: the numbers an expansion stores (``near`` False: all of them negligible, stored as 0).
``point_bound(rec, row, d, rho, scale)``
    The third-derivative bound ``T_i`` of a row whose whitened distance to ``e`` is ``d``, over
    the ball of whitened radius ``rho`` (``scale = lambda_max(Sigma^-1)^{3/2}``).
``precision(rec)``
    ``(p00, p01, p11)``, the target density's precision ``Sigma^{-1}``.

The global bounds (the Hessian bound ``Y``, the third-derivative bound ``T``, the data-free
range of the terms) do not depend on the data and live on the model's Python object, which
also builds the record for each scan (:mod:`smcmc.models`).
"""

from __future__ import annotations

from types import FunctionType, ModuleType

from numba import types
from numba.extending import overload

#: Record class -> the module that implements the interface for it.
_MODELS: dict[type, ModuleType] = {}

FUNCTIONS = (
    "log_term", "row_log_term", "grad_term", "loglik_sum", "pack_points", "expansion_row",
    "point_bound", "precision",
)


def register(record: type, module: ModuleType) -> None:
    """Make ``module`` the implementation of the interface for records of class ``record``.

    Raises ``TypeError`` naming the first function of :data:`FUNCTIONS` the module lacks, or
    when ``record`` is defined in ``__main__``: numba's cache index of every kernel compiled for
    a record pickles its type, so the class must be importable by every later process (define
    it in a package module, not in a script or a test file).
    """
    if record.__module__ == "__main__":
        # numba's on-disk cache index pickles the types a kernel was compiled for: a record of
        # __main__ would be unpicklable in every other process that loads that index.
        raise TypeError(
            f"record: define {record.__name__} in an importable module, not in __main__ (the "
            "kernels' on-disk cache stores its type)"
        )
    missing = [name for name in FUNCTIONS if not hasattr(module, name)]
    if missing:
        raise TypeError(f"{module.__name__} does not implement {missing[0]}")
    _MODELS[record] = module


def registered() -> tuple[type, ...]:
    """The record classes with an implementation."""
    return tuple(_MODELS)


def _implementation(rec, name: str):
    cls = getattr(rec, "instance_class", None) if isinstance(
        rec, (types.NamedTuple, types.NamedUniTuple)
    ) else None
    module = _MODELS.get(cls)
    if module is None:
        return None
    key = (cls, name)
    if key not in _IMPLS:
        fn = getattr(module, name)
        _IMPLS[key] = _call(fn, CALLED[name]) if name in CALLED else _bare(fn.py_func)
    return _IMPLS[key]


def _from_python(rec, name: str):
    """The registered function ``name`` for ``rec``, to call from Python (tests, inspection)."""
    module = _MODELS.get(type(rec))
    if module is None:
        names = ", ".join(cls.__name__ for cls in _MODELS)
        raise TypeError(
            f"rec: {type(rec).__name__} is not a registered measurement-model record ({names})"
        )
    return getattr(module, name)


#: (record class, function name) -> the implementation handed to numba.
_IMPLS: dict[tuple[type, str], object] = {}


def _bare(fn):
    """``fn`` without its annotations: numba requires the implementation's parameters to equal
    the typer's, annotations included, and a model's functions are annotated."""
    out = FunctionType(fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__)
    out.__doc__ = fn.__doc__
    return out


#: Functions with a loop of their own are called as the model's own compiled (and cached)
#: functions; the per-point ones are inlined at numba IR level into the kernel loops that call
#: them (``inline="always"`` below): called as functions, they made an expansion pass 3.5x
#: slower (measured, 10^4 points).
CALLED = {"loglik_sum": 5, "pack_points": 3}


def _call(fn, n: int):
    if n == 5:
        return lambda rec, zx, zy, px, py: fn(rec, zx, zy, px, py)
    return lambda rec, zx, zy: fn(rec, zx, zy)


def log_term(rec, i, dx, dy):
    """``l_i`` of point ``i`` at the offset ``z_i - Hx`` (module docstring)."""
    return _from_python(rec, "log_term")(rec, i, dx, dy)


def row_log_term(rec, row, dx, dy):
    """``l_i`` of a packed row at the offset ``z_i - Hx`` (module docstring)."""
    return _from_python(rec, "row_log_term")(rec, row, dx, dy)


def grad_term(rec, i, dx, dy):
    """``(w_i, grad_x l_i, grad_y l_i)`` of point ``i`` (module docstring)."""
    return _from_python(rec, "grad_term")(rec, i, dx, dy)


def loglik_sum(rec, zx, zy, px, py):
    """``sum_i l_i`` at ``(px, py)`` (module docstring)."""
    return _from_python(rec, "loglik_sum")(rec, zx, zy, px, py)


def pack_points(rec, zx, zy):
    """The packed rows of the scan (module docstring)."""
    return _from_python(rec, "pack_points")(rec, zx, zy)


def expansion_row(rec, row, dx, dy):
    """What an expansion stores for a packed row (module docstring)."""
    return _from_python(rec, "expansion_row")(rec, row, dx, dy)


def point_bound(rec, row, d, rho, scale):
    """The per-point third-derivative bound ``T_i`` over a ball (module docstring)."""
    return _from_python(rec, "point_bound")(rec, row, d, rho, scale)


def precision(rec):
    """``(p00, p01, p11)`` of ``Sigma^{-1}`` (module docstring)."""
    return _from_python(rec, "precision")(rec)


# One typer per function, with the stub's own parameters: numba checks that the typer, the stub
# and the implementation it returns agree on them.
@overload(log_term, inline="always")
def _log_term(rec, i, dx, dy):
    return _implementation(rec, "log_term")


@overload(row_log_term, inline="always")
def _row_log_term(rec, row, dx, dy):
    return _implementation(rec, "row_log_term")


@overload(grad_term, inline="always")
def _grad_term(rec, i, dx, dy):
    return _implementation(rec, "grad_term")


@overload(loglik_sum)
def _loglik_sum(rec, zx, zy, px, py):
    return _implementation(rec, "loglik_sum")


@overload(pack_points)
def _pack_points(rec, zx, zy):
    return _implementation(rec, "pack_points")


@overload(expansion_row, inline="always")
def _expansion_row(rec, row, dx, dy):
    return _implementation(rec, "expansion_row")


@overload(point_bound, inline="always")
def _point_bound(rec, row, d, rho, scale):
    return _implementation(rec, "point_bound")


@overload(precision, inline="always")
def _precision(rec):
    return _implementation(rec, "precision")
