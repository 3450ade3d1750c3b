"""Compiled kernels: pure functions over arrays and scalars, no Python objects and no I/O."""
