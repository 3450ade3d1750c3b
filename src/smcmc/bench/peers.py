"""Peer implementations of our filters, written with other people's libraries, for benchmarks.

:func:`particles_bootstrap` is the bootstrap particle filter of Nicolas Chopin's ``particles``
library (``pip install particles``, or the extra ``smcmc[bench]``) run on the same model,
scans and prior as ``smcmc.track(..., method="bootstrap")``. It is written the way a user of
``particles`` would write it: a ``StateSpaceModel`` with ``PX0``, ``PX`` and ``PY``, the
likelihood in plain numpy, and ``particles.SMC`` doing the filtering. Nothing here calls
smcmc's compiled kernels, so a benchmark measures ``particles``, not us.

Timing convention
-----------------
``particles`` weights its first particles ``X_0`` by the first observation, whereas our prior
is on ``x_0`` one interval *before* the first scan. So the peer's ``X_t`` is our ``x_{t+1}``,
the state at scan ``t``, and its ``PX0`` is the prior pushed through one transition,
``N(A_0 m, A_0 P A_0^T + Q_0)``: the law our bootstrap filter samples from when it draws
``x_0`` and predicts. Each later step resamples, predicts and weights; ours predicts, weights
and resamples, which is the same sequence shifted by a half step (the only difference is that
``particles`` never resamples after the last scan, which no estimate depends on). Estimates are
the weighted means straight after weighting, as ours are, so both filters target the same
posterior ``p(x_k | z_1..z_k)``.
"""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from smcmc import _validation as v
from smcmc import seeds
from smcmc.data.scenario import Scenario
from smcmc.filters.bootstrap import DEFAULT_N_PARTICLES
from smcmc.metrics.accuracy import position_rmse
from smcmc.models.base import TrackingModel
from smcmc.tracking.problem import Problem, make_problem

#: Elements per block of the (particles x points) work arrays of the likelihood: 2**16 float64
#: is 512 KiB per array, which bounds memory whatever N and M_k are and keeps the three work
#: arrays in cache.
CHUNK_ELEMENTS = 2**16

_INSTALL_HINT = (
    "smcmc.bench.peers needs Nicolas Chopin's 'particles' library: pip install particles "
    "(or pip install 'smcmc[bench]')"
)


@dataclass(frozen=True)
class PeerResult:
    """What a peer filter run returns.

    Attributes
    ----------
    estimates : ndarray (T, 4)
        Filtering mean of ``x_k`` per scan (weighted mean of the particles after weighting).
    variances : ndarray (T, 4)
        Filtering variance of each component per scan (``particles`` reports only the
        diagonal).
    rmse : ndarray (T,) or None
        Position RMSE per scan, as :attr:`smcmc.tracking.result.TrackResult.rmse`; ``None`` without
        truth.
    seconds : float
        Wall time of the filtering alone (building and running ``particles.SMC``); includes the
        library's just-in-time compilation on its first call in a process.
    n_particles : int
    ess : ndarray (T,)
        Effective sample size ``1 / sum W^2`` of the weights at each scan.
    """

    estimates: np.ndarray
    variances: np.ndarray
    rmse: np.ndarray | None
    seconds: float
    n_particles: int
    ess: np.ndarray

    @property
    def mean_rmse(self) -> float | None:
        """RMSE averaged over scans, or ``None`` without truth."""
        return None if self.rmse is None else float(np.mean(self.rmse))


def scan_log_likelihood(
    positions: np.ndarray, points: np.ndarray, rec: tuple, chunk: int = CHUNK_ELEMENTS
) -> np.ndarray:
    r"""``sum_i log(a exp(-q_i / 2) + c)`` for every row of ``positions``, in numpy.

    Parameters
    ----------
    positions : ndarray (N, 2)
        Particle positions ``Hx``.
    points : ndarray (M, 2)
        The scan; ``M`` may be 0.
    rec : the scan's measurement-model record (:mod:`smcmc.kernels.likelihoods.measurement`)
        Its fields ``p00, p01, p11, log_a`` and ``c``, the clutter intensity, one number or one
        per point (a clutter map's), are read here; the formulas are numpy's.
    chunk : int
        At most this many (particle, point) pairs are held at once.

    Returns
    -------
    ndarray (N,)
        The log-likelihoods, up to the constant of the Poisson likelihood (the same constant
        as :meth:`smcmc.models.TrackingModel.log_likelihood`).
    """
    n, m = positions.shape[0], points.shape[0]
    out = np.zeros(n)
    if m == 0:
        return out
    p00, p01, p11, log_a = float(rec.p00), float(rec.p01), float(rec.p11), float(rec.log_a)
    c = np.asarray(rec.c, dtype=np.float64)
    clutter = bool(np.all(c > 0.0))
    a = np.exp(log_a)
    zx, zy = points[:, 0], points[:, 1]
    rows = max(1, chunk // m)
    for lo in range(0, n, rows):
        hi = min(lo + rows, n)
        dx = zx - positions[lo:hi, 0:1]
        dy = zy - positions[lo:hi, 1:2]
        # In place: the temporaries of the naive expression cost more than the arithmetic.
        cross = dx * dy
        cross *= 2.0 * p01
        dx *= dx
        dx *= p00
        dy *= dy
        dy *= p11
        q = dx
        q += dy
        q += cross
        if clutter:
            # A far point underflows exp to 0 and gives log c, its exact value in doubles.
            q *= -0.5
            np.exp(q, out=q)
            q *= a
            q += c
            np.log(q, out=q)
            out[lo:hi] = q.sum(axis=1)
        else:
            # Without clutter the term is log a - q/2; log(a exp(-q/2)) would underflow to -inf.
            out[lo:hi] = m * log_a - 0.5 * q.sum(axis=1)
    return out


class _Library(NamedTuple):
    smc: Any
    bootstrap: Any
    moments: Any
    scan_likelihood: type
    tracking_ssm: type


@functools.cache
def _library() -> _Library:
    """The parts of ``particles`` used here, and our classes built on it, on first use.

    The classes derive from the library's, so they can only exist once it is imported; building
    them lazily keeps ``import smcmc.bench.peers`` working without the library.
    """
    try:
        from particles import SMC
        from particles import collectors as col
        from particles import distributions as dists
        from particles import state_space_models as ssms
    except ImportError as exc:
        raise ImportError(_INSTALL_HINT) from exc

    class ScanLikelihood(dists.ProbDist):
        """Law of one scan given N particles: ``logpdf(points)`` is the (N,) log-likelihoods.

        Only ``logpdf`` is defined, which is all a bootstrap filter asks of ``PY``.
        """

        def __init__(self, positions: np.ndarray, rec: tuple) -> None:
            self.positions = positions
            self.rec = rec

        def logpdf(self, x: np.ndarray) -> np.ndarray:
            return scan_log_likelihood(self.positions, x, self.rec)

    class TrackingSSM(ssms.StateSpaceModel):
        """Near-constant velocity with the Poisson target + clutter likelihood.

        Parameters (keyword arguments, as ``particles`` models take them): ``x1_mean`` and
        ``x1_cov``, the law of the state at the first scan; ``transitions`` and
        ``noise_covs``, ``(T, 4, 4)`` ``A`` and ``Q`` of the interval before each scan (entry
        0 is already folded into ``x1_*``); ``records``, the measurement-model record of each scan.
        """

        def PX0(self):
            return dists.MvNormal(loc=self.x1_mean, cov=self.x1_cov)

        def PX(self, t, xp):
            return dists.MvNormal(loc=xp @ self.transitions[t].T, cov=self.noise_covs[t])

        def PY(self, t, xp, x):
            return ScanLikelihood(x[:, :2], self.records[t])

    return _Library(SMC, ssms.Bootstrap, col.Moments, ScanLikelihood, TrackingSSM)


def tracking_ssm(problem: Problem):
    """The ``particles`` state-space model of ``problem`` (see the module's timing notes).

    Parameters
    ----------
    problem : Problem

    Returns
    -------
    particles.state_space_models.StateSpaceModel
    """
    tracking = _library().tracking_ssm
    motion = problem.model.motion
    dts = [float(dt) for dt in problem.dts]
    transitions = np.stack([motion.transition_matrix(dt) for dt in dts])
    noise_covs = np.stack([motion.noise_covariance(dt) for dt in dts])
    a0 = transitions[0]
    x1_cov = a0 @ problem.prior_cov @ a0.T + noise_covs[0]
    return tracking(
        x1_mean=a0 @ problem.prior_mean,
        x1_cov=0.5 * (x1_cov + x1_cov.T),
        transitions=transitions,
        noise_covs=noise_covs,
        records=problem.records,
    )


@contextlib.contextmanager
def legacy_global_seed(seed: seeds.SeedLike) -> Iterator[None]:
    """Seed numpy's global legacy generator for the block, then put back its previous state.

    ``particles`` takes no generator: its samplers call ``numpy.random`` and
    ``scipy.stats.*.rvs`` without a ``random_state``, which both draw from the one global
    ``RandomState``. Seeding that and restoring it afterwards is the only way to make a run
    reproducible without disturbing the caller. It is a constraint of the library, not of
    smcmc, and it is not thread-safe: another thread drawing from ``numpy.random`` meanwhile
    changes the run and is changed by it.

    Parameters
    ----------
    seed : int, SeedSequence or Generator
        Mapped through :func:`smcmc.seeds.root` to 128 bits for ``RandomState.seed``.
    """
    words = seeds.root(seed).generate_state(4, np.uint32)
    # The legacy global API is the point here: it is what ``particles`` draws from.
    saved = np.random.get_state()  # noqa: NPY002
    np.random.seed(words)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def particles_bootstrap(
    scenario: Scenario | Problem | None = None,
    n_particles: int = DEFAULT_N_PARTICLES,
    seed: seeds.SeedLike = 0,
    *,
    scans: Sequence[np.ndarray] | None = None,
    model: TrackingModel | None = None,
    prior_mean: np.ndarray | None = None,
    prior_cov: np.ndarray | None = None,
    truth: np.ndarray | None = None,
    times: np.ndarray | None = None,
) -> PeerResult:
    """Run the bootstrap particle filter of ``particles`` on a tracking problem.

    Parameters
    ----------
    scenario : Scenario or Problem, optional
        The problem; or pass ``scans``, ``model``, ``prior_mean`` and ``prior_cov`` (and
        optionally ``truth`` and ``times``) as for :func:`smcmc.track`.
    n_particles : int
        Number of particles (>= 1).
    seed : int, SeedSequence or Generator
        Same seed, same estimates. ``particles`` draws from numpy's global legacy generator,
        which is seeded for the run and restored afterwards (:func:`legacy_global_seed`). The
        streams differ from ``track(method="bootstrap")``'s for the same seed.

    Returns
    -------
    PeerResult

    Raises
    ------
    ValueError
        For invalid inputs, naming the parameter.
    ImportError
        If ``particles`` is not installed.

    Notes
    -----
    Resampling is systematic and happens at every scan (``ESSrmin=1``), as in ours; a scan
    with no points leaves the weights equal, and then ``particles`` skips the resampling,
    which changes no distribution.
    """
    n_particles = v.positive_int("n_particles", n_particles)
    data_args = (scans, model, prior_mean, prior_cov, truth, times)
    if isinstance(scenario, Problem):
        if any(x is not None for x in data_args):
            raise ValueError("scenario: pass either a Problem or your own data, not both")
        problem = scenario
    else:
        problem = make_problem(scenario, *data_args)
    lib = _library()
    ssm = tracking_ssm(problem)
    data = [problem.points(k) for k in range(problem.n_steps)]
    with legacy_global_seed(seed):
        start = time.perf_counter()
        pf = lib.smc(
            fk=lib.bootstrap(ssm=ssm, data=data),
            N=n_particles,
            resampling="systematic",
            ESSrmin=1.0,
            collect=[lib.moments()],
        )
        pf.run()
        seconds = time.perf_counter() - start
    est = np.array([mom["mean"] for mom in pf.summaries.moments])
    rmse = None if problem.truth is None else position_rmse(est, problem.truth)
    return PeerResult(
        estimates=est,
        variances=np.array([mom["var"] for mom in pf.summaries.moments]),
        rmse=rmse,
        seconds=seconds,
        n_particles=n_particles,
        ess=np.asarray(pf.summaries.ESSs, dtype=float),
    )
