"""Deterministic seed derivation.

Every random stream in smcmc is a child of one root :class:`numpy.random.SeedSequence`, named by
a path of integers (``child(root, SCAN, k)``). Children are built from the root's entropy and
spawn key rather than with ``SeedSequence.spawn``, which mutates its parent: the same root and
path give the same stream however many times, in whatever order and in whichever process they
are asked for. That is what makes serial, multi-process and cluster runs agree bit for bit.
"""

from __future__ import annotations

import numpy as np

SeedLike = int | np.random.SeedSequence | np.random.Generator | None

#: Stream names (first element of a child path).
INIT, SCAN, TRUTH, MEASUREMENTS, RUN, SETTING, METHOD = range(7)
#: The clutter cluster of a simulated scenario; numbered after the others so that adding it
#: changed no existing stream.
CLUSTER = 7


def root(seed: SeedLike) -> np.random.SeedSequence:
    """Turn a user seed into a root ``SeedSequence``.

    An ``int`` or ``SeedSequence`` is used as is (reproducible); a ``Generator`` is consumed for
    128 bits of entropy; ``None`` draws fresh entropy from the operating system.
    """
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        return np.random.SeedSequence(
            int(seed.integers(0, 2**63)) << 64 | int(seed.integers(0, 2**63))
        )
    if seed is None:
        return np.random.SeedSequence()
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(
            f"seed must be a non-negative integer, a SeedSequence or a Generator, got {seed!r}"
        )
    return np.random.SeedSequence(int(seed))


def child(seed: SeedLike, *path: int) -> np.random.SeedSequence:
    """The child of ``seed`` at ``path``, without mutating ``seed``."""
    r = root(seed)
    return np.random.SeedSequence(
        entropy=r.entropy, spawn_key=tuple(r.spawn_key) + tuple(int(p) for p in path)
    )


def generator(seed: SeedLike, *path: int) -> np.random.Generator:
    """A fresh ``Generator`` on the child stream at ``path``."""
    return np.random.default_rng(child(seed, *path))
