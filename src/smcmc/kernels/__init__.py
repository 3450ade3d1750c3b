"""Compiled kernels: pure functions over arrays and scalars, no Python objects and no I/O.

Grouped by role: :mod:`.likelihoods` (the measurement models and their interface),
:mod:`.subsampling` (subsampled decisions and proxies), :mod:`.chain` (moves, the spatial
index, the mode search), :mod:`.scans` (one scan of each sampler) and :mod:`.filters` (the
Laplace and bootstrap filters).

Importing the package registers every measurement model's kernel module with
:mod:`smcmc.kernels.likelihoods.measurement`, so that any kernel compiled for a model's record
finds it.
"""

import warnings

from numba.core.errors import NumbaIRAssumptionWarning

# The per-point functions of the measurement interface are inlined into the kernels' loops at
# numba IR level (a call per point costs 3.5x in an expansion pass). Inlining a model's term,
# itself built on an inlined formula, into a loop trips a pedantic check of numba's SSA pass
# ("variable ... is not in scope") that its own message calls internal; the compiled kernels
# are checked bit for bit against the code before the interface (benchmarks/bit_identity.py).
# Only that message, for these functions' variables, is silenced.
warnings.filterwarnings(
    "ignore", message=r"variable '(row_)?log_term_v", category=NumbaIRAssumptionWarning
)

from smcmc.kernels.likelihoods import clutter_map as clutter_map  # noqa: E402  (registers MappedClutter)
from smcmc.kernels.likelihoods import uniform as uniform  # noqa: E402  (registers UniformClutter)
