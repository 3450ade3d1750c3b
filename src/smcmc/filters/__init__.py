"""Every filter behind :func:`smcmc.track`, one module per method, and their registry.

``standard``, ``bootstrap``, ``kalman``, ``subsampled`` (``variant="fast"`` and ``"paper"``),
``delayed`` and ``laplace`` register themselves (:func:`register`) when imported here, each with
the :class:`~smcmc.options.Option` tuple it takes. Layout:

- :mod:`smcmc.tracking.problem`: the validated inputs (:class:`Problem`, :func:`make_problem`);
- :mod:`smcmc.tracking.result`: :class:`TrackResult` and :func:`to_jsonable`;
- :mod:`smcmc.tracking.batch`: :func:`track`;
- :mod:`smcmc.filters.registry`: the registry and the README's table;
- :mod:`smcmc.tracking.warm`: the one :func:`warm_up`;
- :mod:`smcmc.filters.common`: the per-scan :class:`~smcmc.filters.common.Stepper` every
  method registers, the loop over a problem's scans (:func:`~smcmc.filters.common.run_steps`,
  what :func:`smcmc.track` runs; :class:`smcmc.Tracker` calls the steps one by one) and the
  MCMC methods' shared step and summaries;
- one module per method (``standard``, ``subsampled``, ``delayed``, ``bootstrap``, ``kalman``,
  ``laplace``); :mod:`smcmc.filters.superposition` runs the superposition kernels for
  ``standard``, ``delayed`` and the fast ``subsampled``, one target as ``K = 1``.

The names that used to live in ``smcmc/filters.py`` are importable from here as before.
"""

from smcmc.filters.registry import (
    README_BEGIN,
    README_END,
    Method,
    all_options,
    declared_options,
    defaults,
    method,
    method_options,
    methods,
    option,
    options_table,
    register,
    resolve_options,
    update_readme,
)

# Registration order is the order of methods(), --help and the README's table.
from smcmc.filters import standard  # noqa: F401  isort: skip
from smcmc.filters import bootstrap  # noqa: F401  isort: skip
from smcmc.filters import kalman  # noqa: F401  isort: skip
from smcmc.filters import subsampled  # noqa: F401  isort: skip
from smcmc.filters import delayed  # noqa: F401  isort: skip
from smcmc.filters import laplace  # noqa: F401  isort: skip
from smcmc.filters.registry import _check_consistent

_check_consistent()

# Compatibility names (formerly of smcmc/filters.py).
from smcmc.filters.bootstrap import DEFAULT_N_PARTICLES  # noqa: E402  isort: skip
from smcmc.filters.common import (  # noqa: E402  isort: skip
    DEFAULT_PROPOSAL_VAR,
    subsample_diagnostics,
)
from smcmc.filters.subsampled import VARIANTS  # noqa: E402  isort: skip
from smcmc.tracking.batch import track  # noqa: E402
from smcmc.tracking.problem import (  # noqa: E402
    Problem,
    _motion_matrices,
    initial_particles,
    make_problem,
)
from smcmc.tracking.result import TrackResult, to_jsonable  # noqa: E402
from smcmc.tracking.warm import warm_up  # noqa: E402

#: Defaults of the paper's subsampling parameters (paper, Section "Parameters").
SUBSAMPLE_DEFAULTS = {
    k: defaults("subsampled", "paper")[k] for k in ("delta", "gamma", "p", "bound")
}
#: Defaults of ``variant="fast"`` (all but ``proposal_cov``, ``variant``, ``cache``, ``audit``).
FAST_DEFAULTS = {
    k: val
    for k, val in defaults("subsampled", "fast").items()
    if k not in ("proposal_cov", "variant", "cache", "audit")
}
#: Defaults of ``method="delayed"`` (all but ``proposal_cov``).
DELAYED_DEFAULTS = {k: val for k, val in defaults("delayed").items() if k != "proposal_cov"}

__all__ = [
    "DEFAULT_N_PARTICLES", "DEFAULT_PROPOSAL_VAR", "DELAYED_DEFAULTS", "FAST_DEFAULTS",
    "README_BEGIN", "README_END", "SUBSAMPLE_DEFAULTS", "VARIANTS", "Method", "Problem",
    "TrackResult", "_motion_matrices", "all_options", "declared_options", "defaults",
    "initial_particles", "make_problem", "method", "method_options", "methods", "option",
    "options_table", "register", "resolve_options", "subsample_diagnostics", "to_jsonable",
    "track", "update_readme", "warm_up",
]
