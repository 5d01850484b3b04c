"""Counter-based Gaussian noise for the Langevin thermostat.

The normal deviate for particle ``i``, component ``k`` at step ``s`` of a run seeded ``seed`` is
a pure function of ``(seed, s, i, k)`` (SplitMix64 hashing, then Box-Muller). Consequences:
the noise does not depend on the thread count or on scheduling, so parallel runs are
bit-reproducible; and the whole RNG state of a run is ``(seed, step)``, so a checkpoint that
stores the step restores the noise exactly.
"""
from __future__ import annotations

import numba as nb
import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_S32 = np.uint64(32)
_MASK32 = np.uint64(0xFFFFFFFF)
_INV53 = 1.0 / 9007199254740992.0  # 2^-53
_INV32 = 1.0 / 4294967296.0


@nb.njit(inline="always", cache=True)
def splitmix64(x):
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@nb.njit(cache=True)
def step_key(seed, step):
    """64-bit key of one step of one run."""
    return splitmix64(splitmix64(np.uint64(seed)) ^ np.uint64(step))


@nb.njit(inline="always", cache=True)
def normal(key, counter):
    """Standard normal deviate number ``counter`` under ``key`` (Box-Muller, cosine branch)."""
    h = splitmix64(key ^ splitmix64(np.uint64(counter)))
    u1 = ((h >> _S11) + np.uint64(1)) * _INV53 * 0.9999999999999999  # (0, 1)
    h2 = splitmix64(h)
    u2 = (h2 >> _S32) * _INV32
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


@nb.njit(cache=True)
def normals(seed, step, n):
    """``(n,)`` array of the deviates ``normal(step_key(seed, step), 0..n-1)`` (for tests)."""
    key = step_key(seed, step)
    out = np.empty(n)
    for c in range(n):
        out[c] = normal(key, c)
    return out
