"""The screened sampler shared by ``method="subsampled"`` (``variant="fast"``) and
``method="delayed"``: its stepper and the options of its surrogate expansion
(:mod:`smcmc.kernels.screened`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from smcmc.filters.common import (
    ChainStepper,
    _acceptance,
    _audit_summary,
    chain_settings,
    scan_acceptance,
    scan_fraction,
    subsample_diagnostics,
)
from smcmc.kernels.screened import (
    GUARD_BIMODAL,
    GUARD_FEW_POINTS,
    GUARD_STAGE2,
    ScreenConfig,
    screened_scan,
)
from smcmc.metrics.accuracy import subsample_fraction
from smcmc.options import Option

# The surrogate's options, as ``method="delayed"`` takes them; ``variant="fast"`` of
# ``method="subsampled"`` takes the same (choices measured in benchmarks/RESULTS.md). The
# K-target kernels always screen with the second-order surrogate, search the mode to
# convergence and have no re-expansion: there order, newton, kappa, rho and settle are refused
# (``scope``).
ORDER = Option(
    "order", "int", 2, "order of the Taylor proxies and surrogate (1: first-order proxies)",
    choices=(1, 2), why="(the Taylor proxies' order)", metavar="K", scope="one-target",
)
NEWTON = Option(
    "newton", "int", 20,
    "Newton steps from the predicted mean to the first expansion point, the mode search's "
    "maximum (0: expand at the predicted mean, as the paper)",
    range="nonnegative", metavar="K", scope="one-target",
)
KAPPA = Option(
    "kappa", "float", 16.0,
    "during burn-in, re-expand at the chain's state once kappa*M points have been drawn since "
    "the last expansion and the chain is rho surrogate sds away: a safety net when the "
    "surrogate is poor (0: never)",
    range="nonnegative", metavar="K", scope="one-target",
)
RHO = Option(
    "rho", "float", 2.0, "the distance, in surrogate sds, that kappa's re-expansion needs",
    range="nonnegative", metavar="R", scope="one-target",
)
SETTLE = Option(
    "settle", "bool", False, "re-expand at the burn-in mean when burn-in ends",
    scope="one-target",
)
GUARD = Option(
    "guard", "float", 0.5,
    "switch the screen off for a scan (exact MH from then on) when its second stage accepts "
    "less than this fraction of the moves that passed it in the first half of burn-in, or the "
    "posterior looks bimodal or holds few target points (0: never)",
    range="unit", metavar="G",
)


class ScreenedStepper(ChainStepper):
    """The screened sampler's scans (:func:`smcmc.kernels.screened.screened_scan`) and their
    summary."""

    def __init__(self, setup, n_iter: int, n_burn: int, kernel, cfg: ScreenConfig) -> None:
        super().__init__(setup, n_iter, n_burn, kernel)
        self.cfg = cfg

    def summarise(self, outs, n_points) -> dict:
        n_iter, n_burn, cfg = self.n_iter, self.n_burn, self.cfg
        particles, est, covs, c = self.chain_outputs(outs)
        accepted, sizes, looks, passes = c["accepted"], c["sizes"], c["looks"], c["passes"]
        evaluations, expansion_evaluations = c["evaluations"], c["expansion_evaluations"]
        expansions, disagree, guard_state = c["expansions"], c["disagreements"], c["guard_state"]
        window_passes, window_accepts = c["window_passes"], c["window_accepts"]
        passes = passes.sum(axis=0)
        decisions = float(n_iter * len(outs))
        diagnostics: dict[str, Any] = {
            "expansion_evaluations": int(expansion_evaluations.sum()),
            "expansions": int(expansions.sum()),
            "screen_pass": {
                "joint": float(passes[0] / decisions), "refine": float(passes[1] / decisions)
            },
            "guard": _guard_summary(guard_state, window_passes, window_accepts),
            "guard_state": guard_state,
        }
        if cfg.subsample:
            diagnostics.update(subsample_diagnostics(sizes, looks, n_points, n_burn))
            diagnostics["sample_sizes"] = sizes
            diagnostics["looks"] = looks
        if cfg.audit:
            diagnostics["audit"] = _audit_summary(disagree.sum(axis=0), int(passes.sum()))
        return {
            "estimates": est, "covariances": covs, "particles": particles,
            "evaluations": int(evaluations.sum() + expansion_evaluations.sum()),
            "subsample_fraction": subsample_fraction(sizes, n_points),
            "acceptance": _acceptance(accepted, n_iter),
            "diagnostics": diagnostics,
        }

    def scan_diagnostics(self, out, m: int) -> dict:
        res = out.counters
        return {
            "acceptance": scan_acceptance(res.accepted, self.n_iter),
            "subsample_fraction": scan_fraction(res.sizes, m),
            "evaluations": int(res.evaluations) + int(res.expansion_evaluations),
        }


def screened_stepper(setup, n_iter: int, n_burn: int, opts: dict, cfg: ScreenConfig):
    """The screened sampler with ``cfg`` (the fast variant's, or exact delayed acceptance's)."""
    meas = setup.model.measurement
    bound = meas.third_derivative_bound if cfg.order == 2 else meas.hessian_bound
    chain = chain_settings(n_iter, n_burn, opts)

    def kernel(prev, scan, motion, rng):
        return screened_scan(
            prev, scan.zx, scan.zy, motion, chain, scan.record, bound, cfg, rng
        )

    return ScreenedStepper(setup, n_iter, n_burn, kernel, cfg)


def _guard_summary(state: np.ndarray, passes: np.ndarray, accepts: np.ndarray) -> dict:
    """How often the guard switched the screen off, and the second stage's acceptance rate
    over the checked windows (:mod:`smcmc.kernels.screened`)."""
    n = max(int(state.size), 1)
    return {
        "screen_off_fraction": float(np.count_nonzero(state) / n),
        "bimodal_scans": int(np.count_nonzero(state == GUARD_BIMODAL)),
        "few_points_scans": int(np.count_nonzero(state == GUARD_FEW_POINTS)),
        "stage2_scans": int(np.count_nonzero(state == GUARD_STAGE2)),
        "stage2_acceptance": float(accepts.sum() / passes.sum()) if passes.sum() else None,
    }
