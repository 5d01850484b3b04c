"""Counter-based noise for the Langevin thermostat.

Every deviate is a pure function of ``(seed, step, particle i, component k)``: the thread
count, the scheduling and the order of evaluation cannot change it, so parallel runs are
bit-reproducible and the whole RNG state of a run is ``(seed, step)`` (a checkpoint that
stores the step restores the noise exactly). The deviate for ``(i, k)`` is number
``counter = 3 i + k`` under the key :func:`step_key` of ``(seed, step)``.

Two distributions, both of zero mean and unit variance:

``uniform`` (:func:`uniform_pm`, the default of :class:`~mdfilm.integrate.Langevin`)
    ``sqrt(3) (2u - 1)`` with ``u`` uniform on ``(0, 1)`` (53 bits): what LAMMPS
    ``fix langevin`` draws. One SplitMix64 mix per deviate and no transcendental function, so
    the noise loop vectorises (AVX-512: eight deviates per instruction). A thermostat needs
    only the first two moments: the OU step ``v <- c1 v + sigma xi`` has the stationary
    variance ``sigma^2 / (1 - c1^2) = kT/m`` for any ``xi`` of unit variance, and the velocity,
    a sum of many such kicks, is Gaussian to a very good approximation (the fourth cumulant of
    one kick, -1.2, is divided by the ~``1/(damping dt)`` kicks in a velocity's memory).
``gaussian`` (:func:`normal`)
    Box-Muller (cosine branch) on two 53-bit uniforms from two chained SplitMix64 mixes:
    exact normal deviates, about ten times dearer (``log``, ``cos`` and ``sqrt`` are scalar
    library calls).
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
from .units import SQRT3 as _SQRT3

#: names accepted by ``Langevin(noise=...)``, and their integer codes in the kernels
NOISE_KINDS = {"uniform": 0, "gaussian": 1}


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


@nb.njit(inline="always", cache=True)
def uniform_pm(key, counter):
    """Uniform deviate of zero mean and unit variance, ``sqrt(3) (2u - 1)``, number ``counter``
    under ``key``.

    ``u = (h + 1/2) 2^-53`` with ``h`` the top 53 bits of one SplitMix64 mix of
    ``key + (counter + 1) * golden`` (SplitMix64's own stream, started at ``key``): exactly
    symmetric about 1/2, never 0 or 1, so the deviate lies in ``(-sqrt 3, sqrt 3)`` with mean
    exactly zero over the 2^53 levels.
    """
    h = splitmix64(key + np.uint64(counter) * _GOLDEN)
    u = ((h >> _S11) * 2 + np.uint64(1)) * (0.5 * _INV53)
    return _SQRT3 * (2.0 * u - 1.0)


@nb.njit(cache=True)
def _step_deviates(seed, step, n, gaussian):
    """``(n,)`` array of one step's deviates ``normal`` (``gaussian``) or ``uniform_pm`` of
    ``(step_key(seed, step), 0..n-1)``."""
    key = step_key(seed, step)
    out = np.empty(n)
    for c in range(n):
        out[c] = normal(key, c) if gaussian else uniform_pm(key, c)
    return out


def normals(seed, step, n):
    """``(n,)`` array of the deviates ``normal(step_key(seed, step), 0..n-1)`` (for tests)."""
    return _step_deviates(seed, step, n, True)


def uniforms_pm(seed, step, n):
    """``(n,)`` array of the deviates ``uniform_pm(step_key(seed, step), 0..n-1)`` (tests)."""
    return _step_deviates(seed, step, n, False)


def deviates(kind: str, seed: int, step: int, n: int) -> np.ndarray:
    """The first ``n`` deviates of one step for the noise ``kind`` (``uniform``/``gaussian``)."""
    if kind == "uniform":
        return uniforms_pm(seed, step, n)
    if kind == "gaussian":
        return normals(seed, step, n)
    raise ValueError(f"noise must be one of {sorted(NOISE_KINDS)}, got {kind!r}")
