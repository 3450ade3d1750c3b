r"""How well a chain mixes: the effective sample size of its kept samples.

For a stationary chain :math:`x_1, \dots, x_n` with autocorrelations :math:`\rho_t`, the
variance of the sample mean is :math:`\sigma^2 \tau / n` with the integrated autocorrelation
time :math:`\tau = 1 + 2 \sum_{t \ge 1} \rho_t`, and the effective sample size is
:math:`n / \tau`. :func:`effective_sample_size` estimates :math:`\tau` with Geyer's (1992)
initial monotone sequence: the sums of adjacent pairs :math:`\Gamma_m = \rho_{2m} +
\rho_{2m+1}` of a reversible chain are positive and decreasing, so the sum is truncated at the
first non-positive :math:`\Gamma_m` and each :math:`\Gamma_m` is lowered to the smallest before
it. This is the estimator of Stan and ArviZ for one chain, without their rank normalisation.
The autocovariances come from one FFT per chain (zero-padded, so they are the ordinary
circular-free sums), with the biased ``1 / n`` normalisation that keeps the sequence positive
definite.

An antithetic chain (negative lag-1 correlation) can have :math:`\tau < 1`; the estimate is
capped at :math:`n \log_{10} n`, as Stan caps it, so that a short chain never reports an
absurd figure. A constant chain (every kept sample the same state, as a chain that never
accepts) has one effective sample.
"""

from __future__ import annotations

import numpy as np


def effective_sample_size(chains: np.ndarray) -> np.ndarray:
    """The effective sample size of every chain along the last axis.

    Parameters
    ----------
    chains : array_like (..., n)
        One or more chains of ``n >= 4`` draws each (finite).

    Returns
    -------
    ndarray (...)
        ``n / tau`` for each chain (module docstring), in ``[1, n log10 n]``.
    """
    x = np.asarray(chains, dtype=np.float64)
    if x.ndim < 1 or x.shape[-1] < 4:
        raise ValueError(f"chains must hold at least 4 draws along the last axis, got shape "
                         f"{x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("chains must be finite")
    n = x.shape[-1]
    lead = x.shape[:-1]
    x = x.reshape(-1, n)
    centred = x - x.mean(axis=1, keepdims=True)
    size = 1 << int(np.ceil(np.log2(2 * n)))  # padding to 2n: no wrap-around in the sums
    spec = np.fft.rfft(centred, n=size, axis=1)
    acov = np.fft.irfft(spec * np.conj(spec), n=size, axis=1)[:, :n] / n
    var = acov[:, 0]
    out = np.ones(x.shape[0])
    live = var > 0.0
    rho = acov[live] / var[live, None]
    pairs = n // 2
    gamma = rho[:, 0 : 2 * pairs : 2] + rho[:, 1 : 2 * pairs : 2]  # Gamma_m, m = 0 .. pairs-1
    # Initial positive sequence: up to (not including) the first Gamma_m <= 0.
    positive = np.cumprod(gamma > 0.0, axis=1).astype(bool)
    # Initial monotone sequence: each Gamma_m no larger than those before it.
    gamma = np.minimum.accumulate(np.where(positive, gamma, np.inf), axis=1)
    gamma = np.where(positive, gamma, 0.0)
    tau = -1.0 + 2.0 * gamma.sum(axis=1)
    cap = n * np.log10(n)
    with np.errstate(divide="ignore"):
        ess = np.where(tau > 0.0, n / tau, cap)
    out[live] = np.clip(ess, 1.0, cap)
    return out.reshape(lead)


def chain_mixing(kept: np.ndarray) -> dict[str, np.ndarray]:
    """The effective sample sizes of one scan's kept samples, per target.

    Parameters
    ----------
    kept : ndarray (n, 4) or (n, K, 4)
        The kept states ``[x, y, vx, vy]`` (of each target), in chain order.

    Returns
    -------
    dict
        ``ess_position`` and ``ess_velocity``, each ``(K,)``: the smaller of the two
        coordinates' effective sample sizes (the worse-mixed axis decides).
    """
    x = np.asarray(kept, dtype=np.float64)
    x = x.reshape(x.shape[0], -1, 4)
    ess = effective_sample_size(np.moveaxis(x, 0, -1))
    return {"ess_position": ess[:, :2].min(axis=1), "ess_velocity": ess[:, 2:].min(axis=1)}


def run_mixing(particles: np.ndarray) -> dict:
    """The mixing of every scan of a run, from its kept samples ``(T, n, 4)`` or ``(T, n, K,
    4)``.

    Returns
    -------
    dict
        ``mixing``: ``ess_position`` and ``ess_velocity``, the median over scans of each scan's
        effective sample size, itself the smallest over the targets (:func:`chain_mixing`), and
        ``kept``, ``n``; and the per-scan figures ``ess_position_scans`` and
        ``ess_velocity_scans`` ``(T,)``. Empty when a scan keeps fewer than 4 samples.
    """
    x = np.asarray(particles, dtype=np.float64)
    t, n = x.shape[0], x.shape[1]
    if t == 0 or n < 4:
        return {}
    ess = effective_sample_size(np.moveaxis(x.reshape(t, n, -1, 4), 1, -1))  # (T, K, 4)
    pos = ess[:, :, :2].min(axis=(1, 2))
    vel = ess[:, :, 2:].min(axis=(1, 2))
    return {
        "mixing": {
            "ess_position": float(np.median(pos)),
            "ess_velocity": float(np.median(vel)),
            "kept": int(n),
        },
        "ess_position_scans": pos,
        "ess_velocity_scans": vel,
    }
