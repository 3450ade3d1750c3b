"""Compiled kernels: pure functions over arrays and scalars, no Python objects and no I/O.

Importing the package registers every measurement model's kernel module with
:mod:`smcmc.kernels.measurement`, so that any kernel compiled for a model's record finds it.
"""

from smcmc.kernels import clutter_map as clutter_map  # registers MappedClutter
from smcmc.kernels import likelihood as likelihood  # registers UniformClutter
