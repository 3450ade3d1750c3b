"""``method="delayed"``: exact delayed acceptance: a second-order surrogate of the
superposition likelihood screens every move, target by target, and the moves it lets through
pay for the exact ratio on the indexed points (:mod:`smcmc.kernels.scans.delayed`); one target
is ``K = 1``."""

from __future__ import annotations

from smcmc.filters.common import PROPOSAL_COV
from smcmc.filters.registry import register
from smcmc.filters.superposition import (
    DRAW,
    EXCHANGE,
    GUARD,
    INDEX,
    MOVES,
    SuperpositionStepper,
    require_superposition,
)


@register(
    "delayed", (PROPOSAL_COV, GUARD, INDEX, MOVES, DRAW, EXCHANGE),
    summary="exact delayed acceptance: a per-target second-order screen, the correction on the "
    "indexed points",
)
def _delayed(setup, n_iter: int, n_burn: int, opts: dict):
    require_superposition(setup, "delayed")
    return SuperpositionStepper(setup, n_iter, n_burn, opts, delayed=True)
