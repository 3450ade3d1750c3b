"""``method="standard"``: sequential MCMC on the full data (paper, Algorithm 1); with several
targets, the moves of Septier et al. (2009) on cached intensities, and for any number of targets
the spatial index (option ``index``; :mod:`smcmc.filters.multitarget`)."""

from __future__ import annotations

from smcmc.filters.common import (
    PROPOSAL_COV,
    ChainStepper,
    StepOut,
    _acceptance,
    chain_settings,
    scan_acceptance,
)
from smcmc.filters.multitarget import INDEX, MOVES, MultiStepper, is_multi
from smcmc.filters.registry import register
from smcmc.kernels.smcmc import standard_scan
from smcmc.models.superposition import indexable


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
    "standard", (PROPOSAL_COV, INDEX, MOVES),
    summary="sequential MCMC on the full data (Algorithm 1), current terms cached; several "
    "targets; spatial index",
)
def _standard(setup, n_iter: int, n_burn: int, opts: dict):
    if is_multi(setup) or (opts["index"] and indexable(setup.model.measurement)):
        return MultiStepper(setup, n_iter, n_burn, opts, delayed=False)
    # One target without the index, or a measurement model the index does not know (whose
    # formulas only the measurement interface reaches): Algorithm 1 on every point.
    chain = chain_settings(n_iter, n_burn, opts)

    def kernel(prev, scan, motion, rng):
        return standard_scan(prev, scan.zx, scan.zy, motion, chain, scan.record, rng)

    return StandardStepper(setup, n_iter, n_burn, kernel)
