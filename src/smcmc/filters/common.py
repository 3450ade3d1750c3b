"""Pieces shared by the runners: the per-scan step every method implements (:class:`Stepper`)
and the outer loop over a problem (:func:`run_steps`), the MCMC methods' step
(:class:`ChainStepper`), sample moments, acceptance rates, subsample and audit summaries, and
the refinement proposal's option."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from smcmc import seeds
from smcmc.kernels.chain.moves import Chain, default_moves
from smcmc.metrics.mixing import chain_mixing, run_mixing
from smcmc.models.base import STATE_DIM
from smcmc.options import Option
from smcmc.tracking.problem import Problem, _motion_matrices, initial_particles, target_blocks

#: Default refinement random-walk covariance, ``Sigma_q = 0.01 I`` (paper, Section "Parameters").
DEFAULT_PROPOSAL_VAR = 0.01

PROPOSAL_COV = Option(
    "proposal_cov", "cov", DEFAULT_PROPOSAL_VAR,
    "refinement random-walk covariance Sigma_q: a variance V (Sigma_q = V I) or a 4x4 matrix "
    "(paper, Section 'Parameters'); with draw='guided', a target with a guide for the scan "
    "and no other target sharing its points does not refine",
    flag="--proposal-var", metavar="V",
    cli_help="refinement random-walk variance, Sigma_q = V I",
)


def _sample_moments(kept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of samples ``(n, 4)``; of ``(n, K, 4)``, per target ``(K, 4)`` and
    ``(K, 4, 4)``."""
    if kept.ndim == 3:
        moments = [_sample_moments(kept[:, t]) for t in range(kept.shape[1])]
        return np.stack([m for m, _ in moments]), np.stack([c for _, c in moments])
    if kept.shape[0] < 2:  # one kept sample: no spread to estimate
        return kept.mean(axis=0), np.zeros((STATE_DIM, STATE_DIM))
    return kept.mean(axis=0), np.cov(kept, rowvar=False)


class ScanInput(NamedTuple):
    """What one scan's step is given: the scan's points as two contiguous columns, the
    measurement model's kernel record of the scan (:mod:`smcmc.kernels.likelihoods.measurement`,
    built outside the timed part) and the interval ``T_s`` before it."""

    zx: np.ndarray
    zy: np.ndarray
    record: Any
    dt: float


class StepOut(NamedTuple):
    """What one scan's step returns beside the next state: the posterior mean and covariance
    (per target for ``K``), the kept samples in the public layout (``(n, 4)`` or
    ``(n, K, 4)``; ``None`` for the Gaussian filters) and the method's per-scan counters (the
    kernel's result record, or a record of the method's own), which the summariser stacks."""

    mean: np.ndarray
    cov: np.ndarray
    samples: np.ndarray | None
    counters: Any


class Stepper:
    """One method's filter, scan by scan.

    A method registers a factory ``make(setup, n_iter, n_burn, opts) -> Stepper``
    (:func:`smcmc.filters.register`); ``setup`` holds ``model``, ``prior_mean``, ``prior_cov``
    and ``n_targets`` (a :class:`~smcmc.tracking.problem.Problem` does). :func:`run_steps` is
    the outer loop over a whole problem (what :func:`smcmc.track` runs) and
    :class:`smcmc.Tracker` calls :meth:`step` one scan at a time: both give the same
    numbers, since a scan's randomness is its own stream ``seeds.generator(base, SCAN, k)``.

    The state between scans is a dict of float64 arrays (the particles, or a Gaussian's mean
    and covariance), which a checkpoint stores as it is.
    """

    def initial(self, base: np.random.SeedSequence) -> dict[str, np.ndarray]:
        """The state before the first scan (drawn from the prior on the ``INIT`` stream)."""
        raise NotImplementedError

    def step(
        self, state: dict[str, np.ndarray], scan: ScanInput, rng: np.random.Generator
    ) -> tuple[dict[str, np.ndarray], StepOut]:
        """Filter one scan from ``state``: the next state and the scan's output."""
        raise NotImplementedError

    def summarise(self, outs: Sequence[StepOut], n_points: np.ndarray) -> dict:
        """The runner's result dict (as :func:`smcmc.track` reads it) from every scan's
        output, in order; ``n_points`` holds ``M_k``."""
        raise NotImplementedError

    def scan_diagnostics(self, out: StepOut, m: int) -> dict[str, Any]:
        """One scan's diagnostics: ``evaluations`` and, where the method has them,
        ``acceptance`` and ``subsample_fraction`` (``D`` of this scan, ``M_k = m``)."""
        raise NotImplementedError

    def particles(self, state: dict[str, np.ndarray]) -> np.ndarray | None:
        """The state's particles in the public layout, or ``None`` (Gaussian filters)."""
        return None

    def mixing(self, outs: Sequence[StepOut]) -> dict[str, Any]:
        """The diagnostics of a run's chains' mixing (:func:`smcmc.metrics.mixing.run_mixing`);
        empty for a method without a chain."""
        return {}

    def scan_mixing(self, out: StepOut) -> dict[str, Any]:
        """One scan's ``ess_position`` and ``ess_velocity`` (the smallest over the targets);
        empty for a method without a chain."""
        return {}


def run_steps(stepper: Stepper, problem: Problem, base, tick) -> dict:
    """The outer loop of Algorithm 1 (and of every other method): ``stepper`` over every scan
    of ``problem``, each scan with its own seed stream; ``tick(k + 1)`` after scan ``k``."""
    state = stepper.initial(base)
    outs = []
    for k in range(problem.n_steps):
        scan = ScanInput(problem.zx[k], problem.zy[k], problem.records[k], float(problem.dts[k]))
        state, out = stepper.step(state, scan, seeds.generator(base, seeds.SCAN, k))
        outs.append(out)
        tick(k + 1)
    result = stepper.summarise(outs, problem.n_points)
    mixing = stepper.mixing(outs)
    if mixing:
        result.setdefault("diagnostics", {}).update(mixing)
    return result


class ChainStepper(Stepper):
    """The MCMC methods' step: ``kernel(prev, scan, motion, rng)`` runs one scan from the
    particles ``prev`` (the kernels' layout, ``(n, K, 4)``) with the interval's
    :class:`~smcmc.kernels.chain.moves.Motion` and returns a kernel's result record (a NamedTuple
    with a ``kept`` field); the kept samples become the next scan's particles. The public ones
    are ``(n, 4)`` for one target (a view of the kernels' ``(n, 1, 4)``) and ``(n, K, 4)`` for
    ``K``. Subclasses summarise (:meth:`chain_outputs` stacks the scans)."""

    def __init__(self, setup, n_iter: int, n_burn: int, kernel: Callable) -> None:
        self.setup = setup
        self.model = setup.model
        self.n_iter, self.n_burn = n_iter, n_burn
        self.n_keep = n_iter - n_burn
        self.blocks = () if setup.prior_mean.ndim == 1 else (setup.n_targets,)
        self.kernel = kernel

    def initial(self, base) -> dict[str, np.ndarray]:
        return {"particles": target_blocks(initial_particles(self.setup, base, self.n_keep))}

    def step(self, state, scan, rng):
        motion = _motion_matrices(self.model, scan.dt)
        res = self.kernel(state["particles"], scan, motion, rng)
        kept = res.kept.reshape(self.n_keep, *self.blocks, STATE_DIM)
        mean, cov = _sample_moments(kept)
        return {"particles": res.kept}, StepOut(mean, cov, kept, res)

    def particles(self, state):
        return state["particles"].reshape(self.n_keep, *self.blocks, STATE_DIM)

    def mixing(self, outs):
        return run_mixing(np.stack([o.samples for o in outs])) if outs else {}

    def scan_mixing(self, out):
        if out.samples.shape[0] < 4:
            return {}
        m = chain_mixing(out.samples)
        return {"ess_position": float(m["ess_position"].min()),
                "ess_velocity": float(m["ess_velocity"].min())}

    @staticmethod
    def chain_outputs(outs: Sequence[StepOut]) -> tuple:
        """The particles ``(T, n, ...)``, the estimates, the covariances (per target for
        ``K``) and a dict of every other field of the kernels' records stacked over the scans
        (``(T, ...)`` arrays), by field name."""
        particles = np.stack([o.samples for o in outs])
        est = np.stack([o.mean for o in outs])
        covs = np.stack([o.cov for o in outs])
        return particles, est, covs, stack_counters([o.counters for o in outs])


def stack_counters(records: Sequence) -> dict[str, np.ndarray]:
    """Every field but ``kept`` of the kernels' per-scan records, stacked: ``(T, ...)``."""
    names = [f for f in records[0]._fields if f != "kept"]
    return {f: np.stack([np.asarray(getattr(o, f)) for o in records]) for f in names}


def chain_settings(n_iter: int, n_burn: int, opts: dict, moves: np.ndarray | None = None) -> Chain:
    """The kernels' :class:`~smcmc.kernels.chain.moves.Chain` record: ``N``, ``N_burn``,
    ``chol(Sigma_q)`` of the refinement proposal (option ``proposal_cov``) and the move list,
    by default Algorithm 1's for one target (a joint draw, then a refinement)."""
    moves = default_moves(1) if moves is None else moves
    return Chain(n_iter, n_burn, np.linalg.cholesky(opts["proposal_cov"]), moves)


def _acceptance(accepted: np.ndarray, n_iter: int) -> dict[str, float]:
    """Acceptance rate per move type from the ``(T, 2)`` accepted counts."""
    rate = accepted.sum(axis=0) / float(n_iter * accepted.shape[0])
    return {"joint": float(rate[0]), "refine": float(rate[1])}


def scan_acceptance(accepted: np.ndarray, n_iter: int) -> dict[str, float]:
    """One scan's acceptance rate per move type from its ``(2,)`` accepted counts: the value
    :func:`_acceptance` gives for a single scan, without its array reductions."""
    n = float(n_iter)
    return {"joint": int(accepted[0]) / n, "refine": int(accepted[1]) / n}


def scan_fraction(sizes: np.ndarray, m: int) -> float:
    """One scan's ``D`` from its ``(N, 2)`` sample sizes: the value
    :func:`smcmc.metrics.subsample_fraction` gives for a single scan (integer sums are exact,
    whatever their order), ``nan`` without points."""
    if m <= 0:
        return float("nan")
    return int(np.sum(sizes)) / (2.0 * sizes.shape[0] * m)


def subsample_diagnostics(
    sizes: np.ndarray, looks: np.ndarray, n_points: np.ndarray, n_burn: int
) -> dict[str, Any]:
    """Summaries of ``S`` and of the looks per decision, by move type and phase.

    ``S / M_k`` is summarised rather than ``S`` so that scans of different sizes are comparable;
    scans with no points are left out.
    """
    keep = n_points > 0
    frac = sizes[keep] / n_points[keep, None, None]
    out: dict[str, Any] = {}
    for move, name in enumerate(("joint", "refine")):
        for phase, sl in (("burn_in", slice(0, n_burn)), ("after", slice(n_burn, None))):
            f = frac[:, sl, move]
            key = f"{name}_{phase}"
            if f.size == 0:
                continue
            out[f"mean_fraction_{key}"] = float(f.mean())
            q = np.quantile(f, [0.1, 0.5, 0.9])
            out[f"quantiles_fraction_{key}"] = {"q10": q[0], "q50": q[1], "q90": q[2]}
        lk_ = looks[keep][:, :, move]
        if lk_.size:
            out[f"mean_looks_{name}"] = float(lk_.mean())
            out[f"exact_fraction_{name}"] = float(np.mean(frac[:, :, move] >= 1.0))
    return out


def _audit_summary(disagree: np.ndarray, decisions: int) -> dict[str, Any]:
    return {
        "decisions": decisions,
        "disagreements": {"joint": int(disagree[0]), "refine": int(disagree[1])},
        "disagreement_fraction": float(disagree.sum() / max(decisions, 1)),
    }
