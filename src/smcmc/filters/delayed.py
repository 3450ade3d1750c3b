"""``method="delayed"``: exact delayed acceptance, the surrogate screen of ``variant="fast"``
with the correction on the full data; with several targets, the per-target screen of
:mod:`smcmc.kernels.multidelayed` with the correction on the indexed points."""

from __future__ import annotations

from smcmc.filters.common import PROPOSAL_COV
from smcmc.filters.multitarget import MOVES, MULTI_INDEX, MultiStepper, is_multi
from smcmc.filters.registry import register
from smcmc.filters.screened import GUARD, KAPPA, NEWTON, ORDER, RHO, SETTLE, screened_stepper
from smcmc.kernels.screened import ScreenConfig


@register(
    "delayed", (PROPOSAL_COV, ORDER, NEWTON, KAPPA, RHO, SETTLE, GUARD, MULTI_INDEX, MOVES),
    summary="exact delayed acceptance: the fast variant's screen, the correction on all points "
    "(several targets: per-target screen, correction on the indexed points)",
)
def _delayed(setup, n_iter: int, n_burn: int, opts: dict):
    if is_multi(setup):
        return MultiStepper(setup, n_iter, n_burn, opts, delayed=True)
    cfg = ScreenConfig(
        order=opts["order"], delayed=True, subsample=False, delta=0.5, gamma=2.0, p=2.0,
        first_batch=1, newton=opts["newton"], kappa=opts["kappa"], rho=opts["rho"],
        settle=opts["settle"], strata=False, cache=False, audit=False, guard=opts["guard"],
    )
    return screened_stepper(setup, n_iter, n_burn, opts, cfg)
