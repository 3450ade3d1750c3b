"""``method="delayed"``: exact delayed acceptance, the surrogate screen of ``variant="fast"``
with the correction on the full data."""

from __future__ import annotations

from smcmc.filters.common import PROPOSAL_COV
from smcmc.filters.registry import register
from smcmc.filters.screened import GUARD, KAPPA, NEWTON, ORDER, RHO, SETTLE, _run_screened
from smcmc.kernels.screened import ScreenConfig
from smcmc.problem import Problem


@register(
    "delayed", (PROPOSAL_COV, ORDER, NEWTON, KAPPA, RHO, SETTLE, GUARD),
    summary="exact delayed acceptance: the fast variant's screen, the correction on all points",
)
def _run_delayed(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    cfg = ScreenConfig(
        order=opts["order"], delayed=True, subsample=False, delta=0.5, gamma=2.0, p=2.0,
        first_batch=1, newton=opts["newton"], kappa=opts["kappa"], rho=opts["rho"],
        settle=opts["settle"], strata=False, cache=False, audit=False, guard=opts["guard"],
    )
    return _run_screened(problem, base, n_iter, n_burn, opts, cfg, tick)
