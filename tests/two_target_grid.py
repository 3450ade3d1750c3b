"""The exact one-scan posterior of two targets' positions on a four-dimensional grid.

The posterior of the positions ``(p_1, p_2)`` on one scan is

.. math:: \\pi(p_1, p_2) \\propto f_1(p_1)\\, f_2(p_2) \\prod_i \\big(c_i + a_{1i}(p_1)
          + a_{2i}(p_2)\\big),

``a_ti(p) = lambda_t N(z_i; p, R_t)`` the shares and ``f_t`` each target's predictive density of
its position (the superposition likelihood of :mod:`smcmc.models.superposition` times the
priors). It is summed on the product of two grids of cell midpoints, one per target, each the tensor
product of two axes made of intervals about the places a target may be (the midpoint rule
converges faster than any power of the spacing for a smooth density: cells 1.25 sd wide
over +-6 sd suffice, :data:`STEP`). The cells shrink and the intervals grow on the
posterior's own marginals until neither needs to (:func:`posterior`).

A point far from every cell of both grids changes every cell's product by the same factor; one
near one target's grid only changes that target's factor: only points near both grids need the
pairwise sum, in :func:`_pair_sums`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.special import logsumexp

#: A share below this fraction of the clutter intensity on every cell of a grid changes each
#: cell's log-likelihood by less than it: over a scan of M points, by less than M * 1e-13.
NEGLIGIBLE = 1e-13
#: Most mass allowed in an interval's end cells (:func:`posterior` widens it otherwise).
EDGE_MASS = 1e-6
#: Cells a local sd wide, times this; intervals of this many local sds about each centre to
#: start with. The midpoint rule's relative error on a Gaussian's moments at a step of ``h``
#: sds is about ``exp(-2 pi^2 / h^2)``: 3e-6 at 1.25.
STEP, WIDTH = 1.25, 6.0


@dataclass(frozen=True)
class Moments:
    """Each target's posterior mean ``(2, 2)`` and sd ``(2, 2)`` of its position."""

    mean: np.ndarray
    sd: np.ndarray


@njit(cache=True, fastmath=True)
def _pair_sums(a1: np.ndarray, a2: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``sum_i log(c_i + a1[g1, i] + a2[g2, i])`` for every pair of cells (``fastmath``: the
    sum over the points in any order, to its rounding, so that the logarithms vectorise)."""
    n1, n2, m = a1.shape[0], a2.shape[0], c.shape[0]
    out = np.empty((n1, n2))
    for g1 in range(n1):
        for g2 in range(n2):
            s = 0.0
            for i in range(m):
                s += math.log(c[i] + a1[g1, i] + a2[g2, i])
            out[g1, g2] = s
    return out


def _axis(segments: list[tuple[float, float]], step: float):
    """Midpoints and widths of cells at most ``step`` wide over a union of intervals."""
    mids, widths = [], []
    for lo, hi in segments:
        n = max(7, int(np.ceil((hi - lo) / step)))
        w = (hi - lo) / n
        mids.append(lo + w * (np.arange(n) + 0.5))
        widths.append(np.full(n, w))
    return np.concatenate(mids), np.concatenate(widths)


def _union(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1]:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return [(lo, hi) for lo, hi in out]


def _shares(cells: np.ndarray, z: np.ndarray, lam: float, cov: np.ndarray) -> np.ndarray:
    prec = np.linalg.inv(cov)
    d = z[None, :, :] - cells[:, None, :]
    q = np.einsum("gia,ab,gib->gi", d, prec, d)
    return lam / (2 * np.pi * np.sqrt(np.linalg.det(cov))) * np.exp(-0.5 * q)


def _log_posterior(grids, z, c, lams, covs, log_priors):
    """The normalised log mass of every pair of cells ``(G1, G2)``; ``grids`` each target's
    cells ``(G, 2)`` and their log areas."""
    shares = [_shares(g[0], z, lams[t], covs[t]) for t, g in enumerate(grids)]
    near = [s.max(axis=0) > NEGLIGIBLE * c for s in shares]
    both = near[0] & near[1]
    logl = _pair_sums(np.ascontiguousarray(shares[0][:, both]),
                      np.ascontiguousarray(shares[1][:, both]), np.ascontiguousarray(c[both]))
    for t in range(2):
        only = near[t] & ~both
        sep = np.log(c[only][None, :] + shares[t][:, only]).sum(axis=1)
        logl += sep[:, None] if t == 0 else sep[None, :]
    lp = [log_priors[t](g[0]) + g[1] for t, g in enumerate(grids)]
    out = logl + lp[0][:, None] + lp[1][None, :]
    return out - logsumexp(out)


def posterior(z: np.ndarray, c: np.ndarray, lams, covs, log_priors, centres: np.ndarray,
              sd: float, rounds: int = 3) -> Moments:
    """Each target's posterior mean and sd of its position.

    Parameters
    ----------
    z : (M, 2) the scan; c : (M,) its clutter intensity.
    lams, covs : each target's rate and measurement covariance.
    log_priors : two functions of cells ``(G, 2)`` -> log predictive density ``(G,)``.
    centres : (B, 2) where the targets may be.
    sd : a first guess of the posterior sd of a position.

    Notes
    -----
    Each target's grid is a tensor product of two axes, each the union of the intervals of
    ``width`` local sds about every centre's coordinate, in cells :data:`STEP` local sds
    wide. The local sd only shrinks (to the smallest sd of an interval's marginal posterior),
    the width only grows (by half where the mass reaches an interval's end cells); the result
    is the first round that changes neither, and :class:`AssertionError` if ``rounds`` do not
    reach one.
    """
    local = np.full((2, 2), float(sd))  # (target, axis)
    width = np.full((2, 2), WIDTH)
    for _ in range(rounds + 1):
        axes, segs = [], []
        for t in range(2):
            per = [_union([(ct - width[t, d] * local[t, d], ct + width[t, d] * local[t, d])
                           for ct in centres[:, d]]) for d in range(2)]
            segs.append(per)
            axes.append([_axis(per[d], STEP * local[t, d]) for d in range(2)])
        grids = []
        for t in range(2):
            (mx, wx), (my, wy) = axes[t]
            gx, gy = np.meshgrid(mx, my, indexing="ij")
            grids.append((np.column_stack([gx.ravel(), gy.ravel()]),
                          np.log(np.outer(wx, wy)).ravel()))
        logp = _log_posterior(grids, z, c, lams, covs, log_priors)
        mean, sdev = np.empty((2, 2)), np.empty((2, 2))
        stable = True
        for t in range(2):
            w = np.exp(logsumexp(logp, axis=1 - t))
            pts = grids[t][0]
            mean[t] = w @ pts
            sdev[t] = np.sqrt(w @ (pts - mean[t]) ** 2)
            nx = axes[t][0][0].size
            marg = [w.reshape(nx, -1).sum(axis=1), w.reshape(nx, -1).sum(axis=0)]
            for d in range(2):
                mids = axes[t][d][0]
                sds, edge = [], 0.0
                for lo, hi in segs[t][d]:
                    mw = marg[d][(mids > lo) & (mids < hi)]
                    mass = mw.sum()
                    edge = max(edge, mw[0], mw[-1])
                    if mass > 1e-3:
                        m = mw @ mids[(mids > lo) & (mids < hi)] / mass
                        sds.append(np.sqrt(mw @ (mids[(mids > lo) & (mids < hi)] - m) ** 2
                                           / mass))
                if edge > EDGE_MASS:
                    width[t, d] *= 1.5
                    stable = False
                if sds and min(sds) < 0.9 * local[t, d]:
                    local[t, d] = min(sds)
                    stable = False
        if stable:
            return Moments(mean, sdev)
    raise AssertionError("the grid did not settle: more rounds or a better first sd")


def gaussian_log_prior(mean: np.ndarray, cov: np.ndarray):
    """The log density of ``N(mean, cov)`` as a function of cells."""
    prec = np.linalg.inv(cov)
    norm = -np.log(2 * np.pi) - 0.5 * np.log(np.linalg.det(cov))

    def f(pts):
        d = pts - mean
        return norm - 0.5 * np.einsum("ga,ab,gb->g", d, prec, d)

    return f


def mixture_log_prior(means: np.ndarray, cov: np.ndarray):
    """The log density of the equal mixture of ``N(means[j], cov)``: a stored particle set's
    predictive density of position."""
    prec = np.linalg.inv(cov)
    norm = -np.log(2 * np.pi) - 0.5 * np.log(np.linalg.det(cov)) - np.log(means.shape[0])

    def f(pts):
        d = pts[:, None, :] - means[None, :, :]
        q = np.einsum("gja,ab,gjb->gj", d, prec, d)
        return norm + logsumexp(-0.5 * q, axis=1)

    return f
