"""Small numba helpers shared by the force kernels.

Race-free parallel accumulation: every kernel splits its list of interactions into
``nchunk = fbuf.shape[0]`` contiguous, statically assigned chunks and chunk ``c`` adds its
forces into its own buffer ``fbuf[c]`` (shape ``(nchunk, N, 3)``). :func:`reduce_chunks` then
sums the buffers per particle. The assignment depends only on ``nchunk``, not on thread
scheduling, so a run is reproducible for a given thread count; ``nchunk = 1`` is the serial path
(same code, one buffer), and differs from the parallel one only by floating-point summation
order.

Per-particle virial (for stresses): ``vbuf`` of shape ``(nchunk, N, 6)`` holds
``W_i^{ab} = sum over the interactions of i of (1/n) sum_k r_k^a f_k^b`` in the LAMMPS order
``xx, yy, zz, xy, xz, yz`` — an interaction of ``n`` particles splits its virial equally among
them, with positions taken relative to its first particle (minimum image), which is exact for
internal (force-free) interactions. Kernels skip it when ``want_virial`` is false (then a dummy
``(1, 1, 6)`` array is passed).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange


@nb.njit(inline="always", cache=True)
def min_image(d, L, invL):
    """Minimum-image displacement along one periodic axis."""
    return d - L * np.floor(d * invL + 0.5)


@nb.njit(inline="always", cache=True)
def chunk_bounds(c, nchunk, n):
    return (c * n) // nchunk, ((c + 1) * n) // nchunk


@nb.njit(inline="always", cache=True)
def add_virial(vbuf, c, i, share, rx, ry, rz, fx, fy, fz):
    vbuf[c, i, 0] += share * rx * fx
    vbuf[c, i, 1] += share * ry * fy
    vbuf[c, i, 2] += share * rz * fz
    vbuf[c, i, 3] += share * rx * fy
    vbuf[c, i, 4] += share * rx * fz
    vbuf[c, i, 5] += share * ry * fz


@nb.njit(parallel=True, cache=True)
def reduce_chunks(fbuf, out):
    """``out[i] = sum_c fbuf[c, i]`` for a (nchunk, N, k) buffer; parallel over particles."""
    nchunk, n, k = fbuf.shape
    for i in prange(n):
        for a in range(k):
            s = 0.0
            for c in range(nchunk):
                s += fbuf[c, i, a]
            out[i, a] = s


@nb.njit(parallel=True, cache=True)
def zero3(buf):
    """Set a (nchunk, N, k) buffer to zero, in parallel."""
    nchunk, n, k = buf.shape
    for i in prange(n):
        for c in range(nchunk):
            for a in range(k):
                buf[c, i, a] = 0.0


DUMMY_VIRIAL = np.zeros((1, 1, 6))
