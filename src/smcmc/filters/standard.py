"""``method="standard"``: sequential MCMC on the full data (paper, Algorithm 1), for any number
of targets the moves of Septier et al. (2009) on cached intensities, with the spatial index
(option ``index``; :mod:`smcmc.filters.superposition`); one target without the index, and a
measurement model with kernel formulas of its own (``index=False`` required), run Algorithm 1
on every point through the measurement interface."""

from __future__ import annotations

from smcmc.filters.common import (
    PROPOSAL_COV,
    ChainStepper,
    StepOut,
    _acceptance,
    chain_settings,
    scan_acceptance,
)
from smcmc.filters.registry import register
from smcmc.filters.superposition import EXCHANGE, INDEX, MOVES, SuperpositionStepper
from smcmc.kernels.scans.paper import standard_scan
from smcmc.models.superposition import indexable
from smcmc.tracking.problem import is_k_target_model


class StandardStepper(ChainStepper):
    """Algorithm 1 on every point of a scan (one target)."""

    def summarise(self, outs, n_points) -> dict:
        particles, est, covs, c = self.chain_outputs(outs)
        return {
            "estimates": est,
            "covariances": covs,
            "particles": particles,
            "evaluations": int(c["evaluations"].sum()),
            "acceptance": _acceptance(c["accepted"], self.n_iter),
        }

    def scan_diagnostics(self, out: StepOut, m: int) -> dict:
        res = out.counters
        return {
            "acceptance": scan_acceptance(res.accepted, self.n_iter),
            "evaluations": int(res.evaluations),
        }


@register(
    "standard", (PROPOSAL_COV, INDEX, MOVES, EXCHANGE),
    summary="sequential MCMC on the full data (Algorithm 1), current terms cached; K targets; "
    "spatial index",
)
def _standard(setup, n_iter: int, n_burn: int, opts: dict):
    meas = setup.model.measurement
    if is_k_target_model(setup.model) or (opts["index"] and indexable(meas)):
        return SuperpositionStepper(setup, n_iter, n_burn, opts, delayed=False)
    if opts["index"]:
        raise ValueError(
            f"index: the spatial index rests on the superposition likelihood (uniform clutter, "
            f"clutter maps or a clutter intensity of one's own, K targets), not on the formulas "
            f"of {type(meas).__name__}: pass index=False to sum over every point"
        )
    # One target on every point (index=False), or a measurement model of one's own, whose
    # formulas only the measurement interface reaches: Algorithm 1 as the paper states it, the
    # full-data reference. On every point it is 6x faster than the superposition kernel
    # without its index, which keeps K shares and their sum per point.
    chain = chain_settings(n_iter, n_burn, opts)

    def kernel(prev, scan, motion, rng):
        return standard_scan(prev, scan.zx, scan.zy, motion, chain, scan.record, rng)

    return StandardStepper(setup, n_iter, n_burn, kernel)
