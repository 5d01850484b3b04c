"""Numba helpers shared by the triangle terms (:mod:`.area_liquid`, :mod:`.tension_field`).

The blocked triangle loop. A triangle's force formula is some 90 floating-point operations on
six numbers (its two edge vectors), so a loop that gathers, computes and scatters one triangle
at a time is bound by that scalar arithmetic. The kernels instead take the triangles
``BLOCK`` at a time, in three passes over the block:

1. :func:`gather_edges`: the edge vectors ``r_1 - r_0, r_2 - r_0`` of each triangle into the
   columns of ``G`` (6, BLOCK);
2. the term's element formula, column by column, ``G`` -> ``F`` (6, BLOCK) (the forces on
   vertices 1 and 2): no indirect access, so LLVM vectorises it (SIMD across triangles);
3. :func:`scatter_block`: ``F`` into the chunk's force buffer, minus their sum on vertex 0,
   and the virial when asked.

Each chunk allocates its ``G`` and ``F`` once per call (:func:`chunk_blocks`); they stay in L1.
Results equal the one-at-a-time loop's to rounding (the energy's summation order differs).

The Hessian (:meth:`~mdfilm.forces.base.Term.hessian_sparse`): each term's numba function
returns the 9x9 blocks of a range of triangles, :func:`hessian_coo` turns them into COO
triplets (the kernels add only their diagonal 3x3 blocks into an (N, 3, 3) array for
``hessian_blocks``); :class:`TriangleTerm` holds that plumbing and ``compute``.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from ._kernels import add_virial, chunk_bounds, min_image
from .base import Term, virial_args

#: Triangles per block: ``G`` and ``F`` of one block are 2 x 6 KiB (docs/PERFORMANCE.md)
BLOCK = 128


@nb.njit(inline="always", cache=True)
def box_lengths(box):
    """``(Lx, Ly, 1/Lx, 1/Ly)`` of the periodic box (2,)."""
    return box[0], box[1], 1.0 / box[0], 1.0 / box[1]


@nb.njit(inline="always", cache=True)
def edge_vectors(pos, p0, p1, p2, Lx, Ly, iLx, iLy):
    """``(r_1 - r_0, r_2 - r_0)`` as six floats, minimum image in x and y (z is not periodic)."""
    return (min_image(pos[p1, 0] - pos[p0, 0], Lx, iLx),
            min_image(pos[p1, 1] - pos[p0, 1], Ly, iLy),
            pos[p1, 2] - pos[p0, 2],
            min_image(pos[p2, 0] - pos[p0, 0], Lx, iLx),
            min_image(pos[p2, 1] - pos[p0, 1], Ly, iLy),
            pos[p2, 2] - pos[p0, 2])


@nb.njit(inline="always", cache=True)
def cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@nb.njit(inline="always", cache=True)
def unit_normal(ax, ay, az, bx, by, bz):
    """``(n_x, n_y, n_z, |m|)`` of ``m = a x b`` (``|m|`` = twice the triangle's area)."""
    mx, my, mz = cross(ax, ay, az, bx, by, bz)
    mm = np.sqrt(mx * mx + my * my + mz * mz)
    return mx / mm, my / mm, mz / mm, mm


@nb.njit(inline="always", cache=True)
def times_2x2(ux, uy, uz, vx, vy, vz, m00, m01, m10, m11):
    """The 3x2 matrix with columns ``u, v`` times ``[[m00, m01], [m10, m11]]``: its two columns
    ``u m00 + v m10`` and ``u m01 + v m11`` as six floats."""
    return (ux * m00 + vx * m10, uy * m00 + vy * m10, uz * m00 + vz * m10,
            ux * m01 + vx * m11, uy * m01 + vy * m11, uz * m01 + vz * m11)


@nb.njit(inline="always", cache=True)
def chunk_blocks(c, nchunk, nt):
    """``(lo, hi, G, F)``: chunk ``c``'s triangles ``[lo, hi)`` (of ``nt`` in ``nchunk``
    static chunks) and its scratch, (6, BLOCK) float64 each (uninitialised)."""
    lo, hi = chunk_bounds(c, nchunk, nt)
    return lo, hi, np.empty((6, BLOCK)), np.empty((6, BLOCK))


@nb.njit(inline="always", cache=True)
def gather_edges(pos, tris, t0, hi, G, Lx, Ly, iLx, iLy):
    """``G[:, j]`` = the edge vectors ``(r_1 - r_0, r_2 - r_0)`` (``a``) of triangle
    ``t0 + j``, for the ``n = min(BLOCK, hi - t0)`` triangles of the block from ``t0``;
    returns ``n``."""
    n = min(BLOCK, hi - t0)
    for j in range(n):
        t = t0 + j
        ax, ay, az, bx, by, bz = edge_vectors(pos, tris[t, 0], tris[t, 1], tris[t, 2],
                                              Lx, Ly, iLx, iLy)
        G[0, j] = ax
        G[1, j] = ay
        G[2, j] = az
        G[3, j] = bx
        G[4, j] = by
        G[5, j] = bz
    return n


@nb.njit(inline="always", cache=True)
def scatter_block(fbuf, vbuf, c, tris, t0, n, G, F, want_virial):
    """Add triangle ``t0 + j``'s forces (``j < n``) into chunk ``c``: ``F[0:3, j]`` on vertex 1,
    ``F[3:6, j]`` on vertex 2, minus their sum on vertex 0 (an internal force). With
    ``want_virial``: its virial ``(r_1 - r_0) f_1 + (r_2 - r_0) f_2`` (``G``), a third to each
    vertex."""
    third = 1.0 / 3.0
    for j in range(n):
        t = t0 + j
        p0 = tris[t, 0]
        p1 = tris[t, 1]
        p2 = tris[t, 2]
        f1x, f1y, f1z = F[0, j], F[1, j], F[2, j]
        f2x, f2y, f2z = F[3, j], F[4, j], F[5, j]
        fbuf[c, p0, 0] -= f1x + f2x
        fbuf[c, p0, 1] -= f1y + f2y
        fbuf[c, p0, 2] -= f1z + f2z
        fbuf[c, p1, 0] += f1x
        fbuf[c, p1, 1] += f1y
        fbuf[c, p1, 2] += f1z
        fbuf[c, p2, 0] += f2x
        fbuf[c, p2, 1] += f2y
        fbuf[c, p2, 2] += f2z
        if want_virial:
            for p in (p0, p1, p2):
                add_virial(vbuf, c, p, third, G[0, j], G[1, j], G[2, j], f1x, f1y, f1z)
                add_virial(vbuf, c, p, third, G[3, j], G[4, j], G[5, j], f2x, f2y, f2z)


# ------------------------------------------------------------------ Hessian assembly
#: Triangles per call of a term's block function in :func:`hessian_coo` (bounds the
#: (m, 9, 9) scratch: 5 MiB)
HESSIAN_CHUNK = 8192


@nb.njit(cache=True)
def _emit_blocks(rows, cols, vals, at, tris, lo, K):
    """Write the triplets of the nonzero blocks ``K`` (m, 9, 9) of triangles ``lo..lo+m-1``
    from position ``at``; return the new ``at``."""
    for k in range(K.shape[0]):
        nz = False
        for i in range(9):
            for j in range(9):
                if K[k, i, j] != 0.0:
                    nz = True
        if not nz:
            continue
        for i in range(9):
            ri = 3 * tris[lo + k, i // 3] + i % 3
            for j in range(9):
                rows[at] = ri
                cols[at] = 3 * tris[lo + k, j // 3] + j % 3
                vals[at] = K[k, i, j]
                at += 1
    return at


def hessian_coo(tris: np.ndarray, blocks) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """COO triplets ``(rows, cols, vals)`` (int64, int64, float64) of per-triangle 9x9 blocks,
    dof ``3 p + c`` (vertex-major within a block).

    ``blocks(lo, hi)`` returns the blocks of triangles ``lo..hi-1``, shape (hi - lo, 9, 9),
    in the units of the term's Hessian; triangles whose block is all zero are left out.
    Duplicates (shared vertices) are left for the caller to sum."""
    tris = np.asarray(tris, np.int64)
    nt = len(tris)
    rows = np.empty(81 * nt, np.int64)
    cols = np.empty(81 * nt, np.int64)
    vals = np.empty(81 * nt)
    at = 0
    for lo in range(0, nt, HESSIAN_CHUNK):
        at = _emit_blocks(rows, cols, vals, at, tris, lo,
                          blocks(lo, min(lo + HESSIAN_CHUNK, nt)))
    return rows[:at], cols[:at], vals[:at]


@nb.njit(inline="always", cache=True)
def add_diagonal_blocks(H, p0, p1, p2, Kt):
    """``H[p_v] += Kt[3v:3v+3, 3v:3v+3]``: a triangle's 9x9 block's diagonal blocks into
    ``H`` (N, 3, 3)."""
    ps = (p0, p1, p2)
    for v in range(3):
        for i in range(3):
            for j in range(3):
                H[ps[v], i, j] += Kt[3 * v + i, 3 * v + j]


#: "no diagonal": the block kernels' ``H`` argument when they are to return the full blocks
NO_DIAGONAL = np.zeros((0, 3, 3))


class TriangleTerm(Term):
    """What the triangle terms share: ``compute`` through the blocked force kernel, and the
    Hessian's diagonal blocks from the per-triangle 9x9 blocks (each term documents its own
    :meth:`hessian_sparse`, ``hessian_coo(self.triangles, self._blocks(pos, box))``).

    A subclass sets ``triangles`` (nt, 3) int64 and the numba kernels ``kernel`` (called
    ``kernel(pos, box, triangles, *self._kernel_args(), fbuf, ebuf, vbuf, want_virial)``) and
    ``block_kernel`` (``block_kernel(pos, box, triangles, *self._block_args(), lo, hi)`` ->
    (hi - lo, 9, 9) in gamma), as staticmethods."""

    triangles: np.ndarray

    def _kernel_args(self) -> tuple:
        raise NotImplementedError(f"{type(self).__name__}._kernel_args")

    def _block_args(self) -> tuple:
        raise NotImplementedError(f"{type(self).__name__}._block_args")

    def _kernel_triangles(self) -> np.ndarray:
        """``triangles`` as uint32 for the force kernel (kept while ``triangles`` is the same
        array): unsigned indices carry no negative-index check, and half the bytes (the kernel
        is memory-bound at large N; docs/PERFORMANCE.md)."""
        cached = getattr(self, "_u32", None)
        if cached is None or cached[0] is not self.triangles:
            assert len(self.triangles) == 0 or self.triangles.max() < 2**32
            cached = (self.triangles, np.ascontiguousarray(self.triangles, dtype=np.uint32))
            self._u32 = cached
        return cached[1]

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        if len(self.triangles) == 0:
            return 0.0
        v, want = virial_args(vbuf)
        self.kernel(pos, box, self._kernel_triangles(), *self._kernel_args(), fbuf, ebuf, v,
                    want)
        return float(ebuf.sum())

    def _blocks(self, pos, box, H=NO_DIAGONAL, args=None):
        """``blocks(lo, hi)`` for :func:`hessian_coo` at ``pos`` (N, 3), ``box`` (2,); with
        ``H`` (N, 3, 3) the block kernel adds only the diagonal blocks into it instead.
        ``args``: the kernel's arguments when not :meth:`_block_args`'s."""
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        box = np.asarray(box, dtype=np.float64)
        args = self._block_args() if args is None else args
        return lambda lo, hi: self.block_kernel(pos, box, self.triangles, *args, lo, hi, H)

    def hessian_blocks(self, pos, box, H):
        """The 3x3 diagonal blocks of :meth:`hessian_sparse`, added into ``H`` (N, 3, 3)."""
        self._blocks(pos, box, H)(0, len(self.triangles))
