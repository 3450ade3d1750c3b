r"""Several targets in one scan: the superposition likelihood's terms, derivatives and the
remainder bounds of a one-target move (numpy; the reference for multi-target kernels).

With ``K`` targets the points of a scan are the superposition of ``K + 1`` Poisson processes
(Gilholm et al. 2005): target ``t`` returns Poisson(``lambda_t``) points around ``H x_t`` with
covariance ``Sigma_t``, the clutter has intensity ``c_i = c(z_i)``. Up to a constant,

.. math:: \ell_i = \log S_i, \qquad S_i = c_i + \sum_t u_{it}, \qquad
          u_{it} = a_t e^{-q_{it}/2}, \quad a_t = \frac{\lambda_t}{2\pi\sqrt{|\Sigma_t|}},

with :math:`q_{it} = (z_i - Hx_t)^T \Sigma_t^{-1} (z_i - Hx_t)`. With the responsibilities
:math:`w_{it} = u_{it} / S_i` and :math:`g_{it} = \Sigma_t^{-1}(z_i - Hx_t)`, in the positions
:math:`p_t = Hx_t`:

.. math:: \frac{\partial \ell_i}{\partial p_t} = w_{it} g_{it}, \qquad
          \frac{\partial^2 \ell_i}{\partial p_t^2} = w_{it}(1 - w_{it}) g_{it} g_{it}^T
          - w_{it} \Sigma_t^{-1}, \qquad
          \frac{\partial^2 \ell_i}{\partial p_t \partial p_s} = -w_{it} w_{is} g_{it} g_{is}^T
          \ (t \ne s),

the cross blocks non-zero only where two targets' points overlap.

**A one-target move.** Seen as a function of :math:`p_t` alone, the term is the one-target
term with the clutter intensity :math:`c_i^{(t)} = c_i + \sum_{s \ne t} u_{is}`: the other
targets act as clutter. :math:`c_i^{(t)}` lies in :math:`[c_{min}, c_{max} + \sum_{s \ne t}
a_s]` whatever the other targets' positions, so the bounds ``Y`` (Hessian) and ``T`` (third
derivative) of target ``t``'s one-target moves are those of the one-target model over that range
of intensities (:func:`one_target_bounds`), exactly as a clutter map's are over its range
(:class:`smcmc.models.MappedClutterLikelihood`). ``c_min > 0`` is needed: as the
intensity goes to 0 the one-target ``Y`` grows like ``log(a / c)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp

from smcmc import _validation as v
from smcmc.models.clutter_map import uniform_models_over


class SuperpositionTerms(NamedTuple):
    """The terms of a scan under ``K`` targets (module docstring).

    Attributes
    ----------
    terms : (M,)
        ``l_i = log S_i``.
    weights : (M, K)
        Responsibilities ``w_it``.
    gradients : (M, K, 2)
        ``d l_i / d p_t``.
    hessians : (M, 2K, 2K)
        ``d^2 l_i / d p d p^T`` with ``p = (p_1, ..., p_K)``: the blocks of every pair of targets.
    """

    terms: np.ndarray
    weights: np.ndarray
    gradients: np.ndarray
    hessians: np.ndarray


def _targets(lambda_targets, meas_covs, k: int) -> tuple[np.ndarray, np.ndarray]:
    lam = np.asarray(lambda_targets, dtype=float)
    if lam.shape not in ((), (k,)):
        raise ValueError(f"lambda_targets must be one rate or {k}, one per target, got shape "
                         f"{lam.shape}")
    lam = np.broadcast_to(lam, (k,)).copy()
    for t in range(k):
        v.positive_float(f"lambda_targets[{t}]", lam[t])
    covs = np.asarray(meas_covs, dtype=float)
    if covs.shape == (2, 2):
        covs = np.broadcast_to(covs, (k, 2, 2))
    if covs.shape != (k, 2, 2):
        raise ValueError(f"meas_covs must be (2, 2) or ({k}, 2, 2), got shape {covs.shape}")
    precs = np.stack([np.linalg.inv(v.spd_matrix(f"meas_covs[{t}]", covs[t], 2)) for t in range(k)])
    log_a = np.log(lam) - np.log(2 * np.pi) - 0.5 * np.log(np.linalg.det(covs))
    return log_a, precs


def superposition_terms(
    points, positions, lambda_targets, meas_covs, clutter
) -> SuperpositionTerms:
    """Every term, responsibility, gradient and Hessian block of a scan under ``K`` targets.

    Parameters
    ----------
    points : array_like (M, 2)
    positions : array_like (K, 2)
        The targets' positions ``H x_t``.
    lambda_targets : float or array_like (K,)
        ``lambda_t`` (> 0).
    meas_covs : array_like (2, 2) or (K, 2, 2)
        ``Sigma_t`` (symmetric positive definite).
    clutter : float or array_like (M,)
        ``c_i`` (>= 0), one intensity or one per point.

    Returns
    -------
    SuperpositionTerms
    """
    z = v.points_array("points", points)
    p = np.atleast_2d(v.finite_array("positions", np.atleast_2d(positions), (None, 2)))
    k, m = p.shape[0], z.shape[0]
    log_a, precs = _targets(lambda_targets, meas_covs, k)
    c = np.broadcast_to(np.asarray(clutter, dtype=float), (m,))
    if not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError("clutter must be finite and >= 0 at every point")
    d = z[:, None, :] - p[None, :, :]  # (M, K, 2): z_i - H x_t
    g = np.einsum("kab,mkb->mka", precs, d)  # Sigma_t^-1 (z_i - H x_t)
    q = np.einsum("mka,mka->mk", d, g)
    log_u = log_a[None, :] - 0.5 * q
    with np.errstate(divide="ignore"):
        log_c = np.log(c)
    log_s = logsumexp(np.concatenate([log_c[:, None], log_u], axis=1), axis=1)
    w = np.exp(log_u - log_s[:, None])
    grads = w[..., None] * g
    hess = np.zeros((m, 2 * k, 2 * k))
    for t in range(k):
        for s in range(k):
            block = -(w[:, t] * w[:, s])[:, None, None] * np.einsum("ma,mb->mab", g[:, t], g[:, s])
            if t == s:
                block += w[:, t, None, None] * (
                    np.einsum("ma,mb->mab", g[:, t], g[:, t]) - precs[t][None]
                )
            hess[:, 2 * t : 2 * t + 2, 2 * s : 2 * s + 2] = block
    return SuperpositionTerms(log_s, w, grads, hess)


def one_target_bounds(
    lambda_targets, meas_covs, c_min: float, c_max: float, target: int
) -> tuple[float, float]:
    """``(Y, T)`` for the one-target moves of ``target``, holding whatever the other targets'
    positions and for every point whose clutter intensity lies in ``[c_min, c_max]`` (module
    docstring: the others act as clutter of intensity up to ``c_max + sum_{s != t} a_s``).

    Parameters
    ----------
    lambda_targets, meas_covs : as :func:`superposition_terms` (the number of targets is
        ``len(lambda_targets)``, or 1 for a scalar).
    c_min, c_max : float
        The range of the clutter intensity, ``0 < c_min <= c_max``.
    target : int
        The moved target, ``0 <= target < K``.
    """
    k = np.size(lambda_targets)
    if not (isinstance(target, (int, np.integer)) and 0 <= target < k):
        raise ValueError(f"target must be an integer in 0 .. {k - 1}, got {target!r}")
    c_min, c_max = v.positive_float("c_min", c_min), v.positive_float("c_max", c_max)
    if c_max < c_min:
        raise ValueError(f"c_max must be >= c_min, got {c_max:g} < {c_min:g}")
    log_a, _ = _targets(lambda_targets, meas_covs, k)
    covs = np.broadcast_to(np.asarray(meas_covs, dtype=float), (k, 2, 2))
    lam = np.broadcast_to(np.asarray(lambda_targets, dtype=float), (k,))
    others = float(np.exp(np.delete(log_a, target)).sum())
    models = uniform_models_over(float(lam[target]), covs[target], c_min, c_max + others)
    return (
        max(mdl.hessian_bound for mdl in models),
        max(mdl.third_derivative_bound for mdl in models),
    )
