r"""Multi-target metrics: GOSPA with its parts, OSPA, per-target RMSE after the optimal
assignment, and label swaps.

A scan's truth is a set of ``n`` target states and its estimate a set of ``m``; both are arrays
whose rows are states ``[x, y, v_x, v_y]`` (only the positions, the first two columns, are
compared) or bare positions ``[x, y]``. Distances are Euclidean in position, cut at ``c``:
:math:`d^{(c)}(x, y) = \min(\|Hx - Hy\|, c)`.

GOSPA (Rahmathullah, García-Fernández & Svensson, FUSION 2017) with :math:`\alpha = 2`,

.. math:: d_p^{(c, 2)}(X, Y) = \Bigl(\min_{\gamma} \sum_{(i, j) \in \gamma} d(x_i, y_j)^p
          + \frac{c^p}{2} \bigl(|X| + |Y| - 2 |\gamma|\bigr)\Bigr)^{1/p},

the minimum over partial assignments :math:`\gamma` of pairs closer than ``c``, splits into
``localisation`` (the first sum), ``missed`` (:math:`c^p / 2` per unassigned truth) and
``false`` (:math:`c^p / 2` per unassigned estimate): ``distance**p = localisation + missed +
false``, as Stone Soup's ``GOSPAMetric`` reports them. OSPA (Schuhmacher, Vo & Vo 2008)
normalises by the larger cardinality and charges :math:`c^p` per cardinality mismatch.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment


class Gospa(NamedTuple):
    """GOSPA of one scan and its parts (module docstring).

    Attributes
    ----------
    distance : float
        ``(localisation + missed + false)^(1/p)``.
    localisation : float
        Sum of ``d^p`` over the assigned pairs.
    missed, false : float
        ``c^p / 2`` per truth left unassigned, and per estimate left unassigned.
    truth_to_estimate : ndarray (n,) int64
        The estimate assigned to each truth, ``-1`` if none.
    """

    distance: float
    localisation: float
    missed: float
    false: float
    truth_to_estimate: np.ndarray


def _positions(name: str, states) -> np.ndarray:
    a = np.asarray(states, dtype=np.float64)
    if a.ndim == 1 and a.size == 0:
        a = a.reshape(0, 2)
    if a.ndim != 2 or a.shape[1] not in (2, 4):
        raise ValueError(
            f"{name} must be an (n, 4) array of states or an (n, 2) array of positions, got "
            f"shape {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (NaN or infinite entries found)")
    return a[:, :2]


def _check_c_p(c: float, p: float) -> tuple[float, float]:
    try:
        c, p = float(c), float(p)
    except (TypeError, ValueError):
        raise ValueError(f"c and p must be numbers, got {c!r} and {p!r}") from None
    if not (math.isfinite(c) and c > 0.0):
        raise ValueError(f"c must be a finite number > 0 (the cut-off distance), got {c:g}")
    if not (math.isfinite(p) and p >= 1.0):
        raise ValueError(f"p must be a finite number >= 1, got {p:g}")
    return c, p


def _distances(truth: np.ndarray, estimates: np.ndarray, c: float) -> np.ndarray:
    """``(n, m)`` position distances, cut at ``c``."""
    d = np.sqrt(((truth[:, None, :] - estimates[None, :, :]) ** 2).sum(axis=-1))
    return np.minimum(d, c)


def gospa(truth, estimates, c: float, p: float = 2.0) -> Gospa:
    """GOSPA (``alpha = 2``) of one scan's estimates against its truth (module docstring).

    Parameters
    ----------
    truth : array_like, shape (n, 4) or (n, 2)
        True states (or positions) of the targets present at the scan; ``n`` may be 0.
    estimates : array_like, shape (m, 4) or (m, 2)
        Estimated states (or positions); ``m`` may be 0.
    c : float
        Cut-off distance (> 0): a pair farther apart than ``c`` counts as a miss and a false
        estimate.
    p : float
        Order (>= 1).

    Returns
    -------
    Gospa
    """
    c, p = _check_c_p(c, p)
    x, y = _positions("truth", truth), _positions("estimates", estimates)
    n, m = x.shape[0], y.shape[0]
    half = c**p / 2.0
    to_est = np.full(n, -1, dtype=np.int64)
    if n == 0 or m == 0:
        missed, false = half * n, half * m
        return Gospa((missed + false) ** (1.0 / p), 0.0, missed, false, to_est)
    cost = _distances(x, y, c) ** p
    rows, cols = linear_sum_assignment(cost)
    # A pair at the cut-off costs c^p, what leaving both unassigned costs: it is not a pair.
    keep = cost[rows, cols] < c**p
    rows, cols = rows[keep], cols[keep]
    to_est[rows] = cols
    localisation = float(cost[rows, cols].sum())
    missed = half * (n - rows.size)
    false = half * (m - rows.size)
    return Gospa((localisation + missed + false) ** (1.0 / p), localisation, missed, false, to_est)


def ospa(truth, estimates, c: float, p: float = 2.0) -> float:
    r"""OSPA distance of one scan (Schuhmacher, Vo & Vo 2008), 0 when both sets are empty.

    :math:`\bar d_p^{(c)} = \bigl(\frac{1}{N}(\min_\pi \sum_{i \le n'} d^{(c)}(x_i, y_{\pi(i)})^p
    + c^p (N - n'))\bigr)^{1/p}` with :math:`n' = \min(n, m)`, :math:`N = \max(n, m)`.
    Parameters as :func:`gospa`.
    """
    c, p = _check_c_p(c, p)
    x, y = _positions("truth", truth), _positions("estimates", estimates)
    n, m = x.shape[0], y.shape[0]
    big = max(n, m)
    if big == 0:
        return 0.0
    if min(n, m) == 0:
        return c
    cost = _distances(x, y, c) ** p
    rows, cols = linear_sum_assignment(cost)
    return float(((cost[rows, cols].sum() + c**p * (big - min(n, m))) / big) ** (1.0 / p))


def _tracks(name: str, a) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[1] == 4:
        arr = arr[:, None, :]  # one target: (T, 4)
    if arr.ndim != 3 or arr.shape[2] not in (2, 4):
        raise ValueError(
            f"{name} must be a (T, K, 4) array of target states (or (T, 4) for one target), got "
            f"shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (NaN or infinite entries found)")
    return arr[..., :2]


def gospa_series(truth, estimates, c: float, p: float = 2.0) -> dict[str, np.ndarray]:
    """:func:`gospa` of every scan of a run.

    Parameters
    ----------
    truth : array_like, shape (T, K, 4) (or (T, 4) for one target)
    estimates : array_like, shape (T, K', 4) (or (T, 4))
    c, p : as :func:`gospa`.

    Returns
    -------
    dict of ndarray (T,)
        ``distance``, ``localisation``, ``missed``, ``false``.
    """
    x, y = _tracks("truth", truth), _tracks("estimates", estimates)
    if x.shape[0] != y.shape[0]:
        raise ValueError(
            f"estimates must have one row per scan of truth ({x.shape[0]}), got {y.shape[0]}"
        )
    parts = [gospa(x[k], y[k], c, p) for k in range(x.shape[0])]
    return {f: np.array([getattr(g, f) for g in parts]) for f in Gospa._fields[:4]}


def _assignments(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per scan, the estimate index assigned to each truth target (optimal in summed squared
    position error); ``(T, K)``. Where the previous scan's assignment is optimal too (a tie:
    two true targets at the same point make every assignment cost the same), it is kept, so
    that a tie is not counted as a swap and back."""
    out = np.empty(x.shape[:2], dtype=np.int64)
    for k in range(x.shape[0]):
        cost = ((x[k][:, None, :] - y[k][None, :, :]) ** 2).sum(axis=-1)
        rows, cols = linear_sum_assignment(cost)
        out[k, rows] = cols
        if k > 0:
            prev = out[k - 1]
            best = cost[rows, cols].sum()
            if cost[np.arange(len(prev)), prev].sum() <= best * (1.0 + 1e-12):
                out[k] = prev
    return out


def assigned_rmse(truth, estimates) -> np.ndarray:
    """Position RMSE of each true target over the scans, each scan's estimates matched to the
    targets by the optimal assignment (``scipy.optimize.linear_sum_assignment`` on squared
    position errors), so that a label swap costs nothing here (:func:`label_swaps` counts them).

    Parameters
    ----------
    truth, estimates : array_like, shape (T, K, 4) (or (T, 4) for one target), the same ``K``.

    Returns
    -------
    ndarray (K,)
    """
    x, y = _tracks("truth", truth), _tracks("estimates", estimates)
    if x.shape[:2] != y.shape[:2]:
        raise ValueError(
            f"estimates must have the shape of truth (T, K) = {x.shape[:2]}, got {y.shape[:2]}"
        )
    a = _assignments(x, y)
    matched = np.take_along_axis(y, a[..., None], axis=1)
    return np.sqrt(((matched - x) ** 2).sum(axis=-1).mean(axis=0) / 2.0)


def label_swaps(truth, estimates) -> int:
    """Scans at which the optimal assignment of estimates to true targets differs from the
    previous scan's: how often an estimate's label changed target. 0 for one target.

    Parameters as :func:`assigned_rmse`.
    """
    x, y = _tracks("truth", truth), _tracks("estimates", estimates)
    if x.shape[:2] != y.shape[:2]:
        raise ValueError(
            f"estimates must have the shape of truth (T, K) = {x.shape[:2]}, got {y.shape[:2]}"
        )
    a = _assignments(x, y)
    return int(np.count_nonzero(np.any(a[1:] != a[:-1], axis=1)))
