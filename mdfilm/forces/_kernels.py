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

from ..units import SQRT3  # noqa: F401  (re-exported for the kernels)


@nb.njit(inline="always", cache=True)
def min_image(d, L, invL):
    """Minimum-image displacement along one periodic axis."""
    return d - L * np.floor(d * invL + 0.5)


@nb.njit(inline="always", cache=True)
def chunk_bounds(c, nchunk, n):
    """``[lo, hi)`` of chunk ``c`` of ``nchunk`` static, contiguous chunks of ``n`` items."""
    return (c * n) // nchunk, ((c + 1) * n) // nchunk


@nb.njit(inline="always", cache=True)
def sum_chunk_pairs(sbuf):
    """``(sum_c sbuf[c, 0], sum_c sbuf[c, 1])`` in chunk order: the serial tail of a
    two-sum reduction over static chunks (a fixed order, so the sums round the same way for
    any thread count)."""
    s0 = 0.0
    s1 = 0.0
    for c in range(sbuf.shape[0]):
        s0 += sbuf[c, 0]
        s1 += sbuf[c, 1]
    return s0, s1


@nb.njit(inline="always", cache=True)
def pair_vector(pos, i, j, Lx, Ly, iLx, iLy):
    """``r_j - r_i``, minimum-imaged in x and y (z is not periodic)."""
    return (min_image(pos[j, 0] - pos[i, 0], Lx, iLx), min_image(pos[j, 1] - pos[i, 1], Ly, iLy),
            pos[j, 2] - pos[i, 2])


@nb.njit(inline="always", cache=True)
def pair_of(pos, pairs, b, Lx, Ly, iLx, iLy):
    """Pair ``b`` of ``pairs`` (n, 2): its particles ``i, j``, ``d = r_j - r_i``
    (:func:`pair_vector`) and ``|d|^2``."""
    i = pairs[b, 0]
    j = pairs[b, 1]
    dx, dy, dz = pair_vector(pos, i, j, Lx, Ly, iLx, iLy)
    return i, j, dx, dy, dz, dx * dx + dy * dy + dz * dz


@nb.njit(inline="always", cache=True)
def cross(ax, ay, az, bx, by, bz):
    """``a x b``."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@nb.njit(inline="always", cache=True)
def scatter_pair(fbuf, vbuf, c, i, j, dx, dy, dz, fx, fy, fz, want_virial):
    """Force ``f`` on ``j`` and ``-f`` on ``i`` into chunk ``c``'s buffer; with
    ``want_virial``, the pair's virial ``d (x) f`` (``d = r_j - r_i``) split between them."""
    fbuf[c, j, 0] += fx
    fbuf[c, j, 1] += fy
    fbuf[c, j, 2] += fz
    fbuf[c, i, 0] -= fx
    fbuf[c, i, 1] -= fy
    fbuf[c, i, 2] -= fz
    if want_virial:
        add_virial(vbuf, c, i, 0.5, dx, dy, dz, fx, fy, fz)
        add_virial(vbuf, c, j, 0.5, dx, dy, dz, fx, fy, fz)


@nb.njit(inline="always", cache=True)
def add_virial(vbuf, c, i, share, rx, ry, rz, fx, fy, fz):
    vbuf[c, i, 0] += share * rx * fx
    vbuf[c, i, 1] += share * ry * fy
    vbuf[c, i, 2] += share * rz * fz
    vbuf[c, i, 3] += share * rx * fy
    vbuf[c, i, 4] += share * rx * fz
    vbuf[c, i, 5] += share * ry * fz


@nb.njit(inline="always", cache=True)
def add_block(H, p, xx, yy, zz, xy, xz, yz):
    """Add the symmetric 3x3 block ``[[xx xy xz] [xy yy yz] [xz yz zz]]`` to ``H[p]``
    (``H`` (N, 3, 3): the diagonal Hessian blocks of :meth:`Term.hessian_blocks`)."""
    H[p, 0, 0] += xx
    H[p, 1, 1] += yy
    H[p, 2, 2] += zz
    H[p, 0, 1] += xy
    H[p, 1, 0] += xy
    H[p, 0, 2] += xz
    H[p, 2, 0] += xz
    H[p, 1, 2] += yz
    H[p, 2, 1] += yz


@nb.njit(inline="always", cache=True)
def add_bond_block(H, p, k_par, k_perp, ex, ey, ez):
    """``k_par e e^T + k_perp (I - e e^T)`` into ``H[p]`` (a central pair along unit ``e``)."""
    a = k_par - k_perp
    add_block(H, p, k_perp + a * ex * ex, k_perp + a * ey * ey, k_perp + a * ez * ez,
              a * ex * ey, a * ex * ez, a * ey * ez)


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
