"""A spatial index of one scan's points: a uniform grid of square cells, built in O(M).

The points are bucketed once per scan by a counting sort on their cell. A query asks for the
points that may lie within a radius ``r`` of a position: the cells that meet the square
``[p - r, p + r]^2``. With cells at least ``r`` wide that is at most 3 x 3 cells, and a move of
one target visits the union of two such blocks (around its current and its proposed position),
each cell once (:func:`union_cells`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

#: Most cells per point: a scan spread far wider than the cut-off (an outlier) gets wider cells
#: rather than a grid that outgrows the scan.
CELLS_PER_POINT = 4
#: Most cells in the union of two 3 x 3 blocks (:func:`union_cells`): the size of its buffer.
UNION_CELLS = 18


class Grid(NamedTuple):
    """Cells of width ``cell`` from ``(x0, y0)``, ``nx`` by ``ny``; the points of cell ``j``
    (``j = iy nx + ix``) are ``order[start[j]:start[j + 1]]``."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    start: np.ndarray
    order: np.ndarray


@njit(cache=True)
def build_grid(zx: np.ndarray, zy: np.ndarray, width: float) -> Grid:
    """Bucket the points into cells at least ``width`` wide (``inf``: one cell holds all)."""
    m = zx.shape[0]
    x0, y0, x1, y1 = 0.0, 0.0, 0.0, 0.0
    if m > 0:
        x0, x1 = zx.min(), zx.max()
        y0, y1 = zy.min(), zy.max()
    cell = width
    nx, ny = 1, 1
    if math.isfinite(width) and width > 0.0:
        cap = max(CELLS_PER_POINT * m, 1)
        # Counted in floating point first: a far outlier would overflow integer counts.
        while ((x1 - x0) / cell + 1.0) * ((y1 - y0) / cell + 1.0) > cap:
            cell *= 2.0
        nx = int((x1 - x0) / cell) + 1
        ny = int((y1 - y0) / cell) + 1
    else:
        cell = math.inf
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    which = np.empty(m, dtype=np.int64)
    for i in range(m):
        j = _cell_of(zx[i], zy[i], x0, y0, cell, nx, ny)
        which[i] = j
        start[j + 1] += 1
    for j in range(nx * ny):
        start[j + 1] += start[j]
    fill = start[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    for i in range(m):
        j = which[i]
        order[fill[j]] = i
        fill[j] += 1
    return Grid(x0, y0, cell, nx, ny, start, order)


@njit(inline="always")
def _cell_of(x: float, y: float, x0: float, y0: float, cell: float, nx: int, ny: int) -> int:
    if nx == 1 and ny == 1:
        return 0
    ix = min(int((x - x0) / cell), nx - 1)
    iy = min(int((y - y0) / cell), ny - 1)
    return iy * nx + ix


@njit(inline="always")
def cell_span(grid: Grid, px: float, py: float, r: float) -> tuple[int, int, int, int]:
    """``(ix0, ix1, iy0, iy1)``: the cells meeting ``[px - r, px + r] x [py - r, py + r]``
    (empty when ``ix1 < ix0`` or ``iy1 < iy0``). An infinite radius, or a single cell, spans
    the whole grid."""
    if not (math.isfinite(r) and math.isfinite(grid.cell)):
        return 0, grid.nx - 1, 0, grid.ny - 1
    lo_x = (px - r - grid.x0) / grid.cell
    hi_x = (px + r - grid.x0) / grid.cell
    lo_y = (py - r - grid.y0) / grid.cell
    hi_y = (py + r - grid.y0) / grid.cell
    # A non-finite position (never a state the samplers reach) spans nothing.
    if not (hi_x >= 0.0 and lo_x < grid.nx and hi_y >= 0.0 and lo_y < grid.ny):
        return 0, -1, 0, -1
    ix0 = max(math.floor(lo_x), 0)
    ix1 = min(math.floor(hi_x), grid.nx - 1)
    iy0 = max(math.floor(lo_y), 0)
    iy1 = min(math.floor(hi_y), grid.ny - 1)
    return ix0, ix1, iy0, iy1


@njit(inline="always")
def union_cells(
    grid: Grid, ax: float, ay: float, bx: float, by: float, r: float, out: np.ndarray
) -> int:
    """Write the cells near ``(ax, ay)`` or ``(bx, by)`` (:func:`cell_span`) into ``out``, each
    once, and return their number. ``out`` needs :data:`UNION_CELLS` entries when the cells
    are at least ``r`` wide."""
    a0, a1, a2, a3 = cell_span(grid, ax, ay, r)
    b0, b1, b2, b3 = cell_span(grid, bx, by, r)
    n = 0
    for iy in range(a2, a3 + 1):
        for ix in range(a0, a1 + 1):
            out[n] = iy * grid.nx + ix
            n += 1
    for iy in range(b2, b3 + 1):
        for ix in range(b0, b1 + 1):
            if a0 <= ix <= a1 and a2 <= iy <= a3:
                continue
            out[n] = iy * grid.nx + ix
            n += 1
    return n
