"""Fused gather kernels for the periodic triangular lattice (the hot path of :class:`System`).

The lattice of :mod:`mdfilm.lattice` is a perfect periodic grid with a fixed topology: particle
``p = R nx + C`` (row ``R``, column ``C``) has its six neighbours at fixed index offsets,

====  ======  =====================  ====  ======  =====================
slot  name    (row, column)          slot  name    (row, column)
====  ======  =====================  ====  ======  =====================
0     E       (R, C+1)               3     W       (R, C-1)
1     NE      (R+1, C+o)             4     SW      (R-1, C+o-1)
2     NW      (R+1, C+o-1)           5     SE      (R-1, C+o)
====  ======  =====================  ====  ======  =====================

(periodic in both; ``o = (R + ny/2) mod 2`` the row's parity), and its six triangles are
``up(q) = (q, E(q), NE(q))`` and ``down(q) = (q, NE(q), NW(q))`` of ``q`` in
``{p, W(p), SW(p)}`` and ``{p, SW(p), SE(p)}``. So instead of looping over interaction lists and
scattering forces into per-thread buffers, every particle *gathers* its own force:

* bonds (stretch and liquid springs in one pass): for each of its six slots, the bond type
  (two bits per particle and slot: none, stretch, liquid) selects ``k`` and ``r0``. Each bond is
  evaluated twice (once from each end), its energy counted once (slots E, NE, NW). Particles
  whose six bonds are all liquid springs (most of the bath) take a linear kernel (no square
  root). Rows are split into runs of one kind (none / all liquid / mixed);
* bending (``C (1 - n_a . n_b)`` per hinge) in three gather steps: (1) unit normal ``n_t`` and
  ``1/|m_t|`` of every active triangle; (2) per triangle ``G_t = C/|m_t| sum_{hinges of t}
  (n_s - (n_t . n_s) n_t)`` over its edge neighbours ``s`` (each hinge twice, its energy once);
  (3) per particle ``f_p = sum_t (r_next(p) - r_prev(p)) x G_t`` over its six triangles (the
  exact gradient of the normals: ``dm/dr_p`` for the cyclic ``m = sum r_q x r_q+1``), with the
  edge vectors taken from the six bond vectors of the bond step;
* tilted-triangle gravity: per triangle ``(h, q)`` (:func:`_tilt_row`), then per particle the
  six triangles' vertex forces, gathered with the bonds (:func:`_tilt_six`);
* linear gravity and the indenter (per particle) and the sum of any other (scatter) term's
  per-chunk buffers, when the row's forces are written out.

The physics is not written here: each formula (the bond coefficients, the hinge term, the
tilted-triangle gradient, the indenter's push, linear gravity) is a small
``@njit(inline="always")`` function in its term's module, which its scatter kernel calls too;
these kernels only gather the geometry and call them. (numba's cache would not notice a change
in such an imported helper: :mod:`mdfilm._numba_cache` keys it on the kernel sources.)

No scatter, no per-thread force buffer, no reduction pass; a particle's force is the same sum
in the same order whatever the thread count (so serial and parallel forces agree bitwise);
energies are summed per static chunk of rows (deterministic for a given thread count).

One pass, one parallel region. Each thread takes a static, cost-balanced chunk of rows and
streams through it with small private ring buffers (:func:`fused_forces`): before the forces
of row R it copies row R + 2 of the (N, 3) positions into a structure-of-arrays ring (the
kernels vectorise over the columns of a row: AVX-512 on the development machine), computes the
normals of row R + 1 and the G of row R; so the whole working set of a thread is a few rows
(~100 kB for nx = 224). A ring row is ``[nx + 2 + PAD]`` wide: one ghost column on each side
(column ``nx - 1`` again on the left, column ``0`` on the right), so that every column, the
periodic ones included, sees its neighbours at the same offsets, then zero padding for the
rounded loops. Differences are minimum-imaged in x and y exactly as in the scatter kernels
(positions may be unwrapped or wrapped).

Getting LLVM to vectorise from numba (each point measured, see docs/PERFORMANCE.md): loops run
``k = 0..n`` over views (numba's negative-index wraparound check otherwise blocks the
vectoriser); ``error_model="numpy"`` (the ZeroDivisionError check of ``1/x`` does too); no
reduction next to many stores in the mixed kernel; the row kernels are compiled ``noalias``
(:func:`_register_noalias`: without it the runtime overlap checks keep short loops scalar);
runs are rounded to whole vectors (:data:`VSTEP`) and mixed runs widened to whole unrolled
blocks (:data:`~mdfilm.forces.stencil.plan.MIXED_BLOCK`) so that no run falls into a long
scalar remainder.

:func:`~mdfilm.forces.stencil.plan.build_plan` recognises the lattice from ``N`` and the box (``nx = Lx``,
``ny = Ly / (sqrt3/2)``, lengths in ``a``) and checks every bond and hinge of the terms against
the stencil; anything it cannot represent (another topology, a bond listed twice or in two
terms, a hinge that is not a pair of lattice triangles, ...) is left to the terms' own scatter
kernels, which remain the reference implementation (and the virial path).
"""
from __future__ import annotations

import types

import numba as nb
import numpy as np
from numba import prange

from .._kernels import cross, min_image
from ..bending import hinge_term
from ..gravity_linear import gravity_force
from ..indenter import indenter_push
from ..liquid_springs import liquid_bond
from ..stretch import stretch_bond
from ..tilted_gravity import THIRD, signed_area, tilt_coefficients, tilt_vertex_force


def _register_noalias() -> bool:
    """Let ``@njit(noalias=True)`` reach numba's (unexposed) ``Flags.noalias``, which marks
    every pointer argument of the compiled function ``noalias``. Without it LLVM must check at
    run time that the row buffers a column loop writes do not overlap the arrays it reads, and
    it then runs the loop vectorised only above a trip count of 32-64 (the checks are costly):
    most runs of a row are shorter or leave a long scalar remainder. Returns False (kernels
    compiled without it: correct, slower on short rows) if this numba cannot take it."""
    try:
        from numba.core import cpu
        from numba.core.options import TargetOptions

        if not hasattr(cpu.CPUTargetOptions, "noalias"):
            cpu.CPUTargetOptions.noalias = TargetOptions.Mapping("noalias")
        return True
    except Exception:  # pragma: no cover - another numba
        return False


#: Only for the row kernels below, whose array arguments are always distinct arrays (views
#: are taken inside them): noalias promises that no two pointer arguments overlap.
NOALIAS = {"noalias": True} if _register_noalias() else {}

#: No flag that assumes finite values (a blow-up must still show as NaN/inf); reassociation
#: and contraction let the column loops vectorise (sums, FMA); "afn" only lets the float32
#: ``1/sqrt`` of :func:`_rsqrt` become the hardware estimate (no other library function is
#: called in these kernels: ``floor`` and double ``sqrt`` stay exact).
FASTMATH = {"reassoc", "contract", "nsz", "arcp", "afn"}

# segment kinds
SEG_NONE, SEG_LIQUID, SEG_MIXED = 0, 1, 2
# bond types per slot
BT_NONE, BT_STRETCH, BT_LIQUID = 0, 1, 2
# energy slots in the per-chunk energy buffer
E_STRETCH, E_LIQUID, E_BENDING, E_GRAVITY, E_INDENTER, E_TILTED = 0, 1, 2, 3, 4, 5
NE_SLOTS = 6
#: the parameter record of :func:`fused_forces`, a float64 vector with these named slots (set
#: by :meth:`StencilPlan.run` from the terms; the ``*_ON`` slots are 1.0 or 0.0). The
#: indenter's five are contiguous (``fp[P_CX:P_K + 1]``, read by the row kernels as ``ic``).
(P_LX, P_LY, P_KS, P_R0, P_KL, P_CB, P_KG, P_IND_ON, P_CX, P_CY, P_CZ, P_RADIUS, P_K, P_BEND_ON,
 P_RHO_G, P_TILT_ON) = range(16)
N_PARAMS = 16
#: indices into ``ic = fp[P_CX:P_K + 1]``
IC_CX, IC_CY, IC_CZ, IC_RADIUS, IC_K = range(5)
#: per-chunk accumulator slots (a 16-double row per chunk, 128 bytes: no false sharing)
A_GRAVITY, A_INDENTER, A_RX, A_RY, A_RZ = range(5)
N_ACC = 16

#: The passes a term can be fused into (its :attr:`~mdfilm.forces.base.Term.stencil` names one
#: by its ``kind``), each a formula these kernels gather: ``kind -> (the parameter-record
#: slots its parameters go to, in order; its energy slot)``. ``"spring"``: a rest-length
#: spring on lattice bonds (bond type :data:`BT_STRETCH`); ``"zero_spring"``: a zero-rest-length
#: spring on lattice bonds (:data:`BT_LIQUID`, and the all-liquid runs); ``"hinge"``: the
#: hinge energy on pairs of lattice triangles; ``"height_spring"``: ``k w z^2 / 2`` per listed
#: particle; ``"sphere"``: a sphere's push (its reaction is the term's ``reaction``);
#: ``"tilted_triangle"``: the weight of lattice triangles by their projected area and mean
#: height. :data:`SITE` is the open one: any per-particle function (:func:`fused_with_sites`).
KINDS = {
    "spring": ((P_KS, P_R0), E_STRETCH),
    "zero_spring": ((P_KL,), E_LIQUID),
    "hinge": ((P_CB,), E_BENDING),
    "height_spring": ((P_KG,), E_GRAVITY),
    "sphere": ((P_CX, P_CY, P_CZ, P_RADIUS, P_K), E_INDENTER),
    "tilted_triangle": ((P_RHO_G,), E_TILTED),
}
SITE = "site"


# ---------------------------------------------------------------------------------------------
# small helpers
@nb.njit(inline="always", cache=True)
def _rsqrt(x):
    """``1/sqrt(x)`` to ~2 ulp: the float32 hardware estimate (vrsqrt14ps + one Newton step
    under fastmath) refined by two Newton steps in double (error 1e-7 -> 1e-14 -> 1e-16).
    About twice as fast as ``1.0 / np.sqrt(x)`` in a vectorised loop (no division)."""
    y = np.float64(np.float32(1.0) / np.sqrt(np.float32(x)))
    h = 0.5 * x
    y = y * (1.5 - h * y * y)
    return y * (1.5 - h * y * y)


#: The column loops of the liquid, normals, G and tilted-gravity kernels run over a multiple of
#: VSTEP columns (one AVX-512 vector of doubles), so that a run never ends in LLVM's scalar
#: remainder loop (4-5 times slower per column); the extra columns read the rows' padding
#: (PAD zero columns after the right ghost), write only into places that are rewritten later
#: or never read (the next run's columns of the row buffer, padding), and their energies are
#: masked out. (Larger steps cost more than they save; the mixed kernel, whose masked
#: reductions would not vectorise, gets whole blocks by widening its runs at plan time:
#: :data:`~mdfilm.forces.stencil.plan.MIXED_BLOCK`.)
VSTEP = 8
PAD = VSTEP + 8


@nb.njit(inline="always", cache=True)
def _rounded(n):
    return ((n + VSTEP - 1) // VSTEP) * VSTEP


@nb.njit(inline="always", cache=True)
def _views(A, s, start):
    """``A[0..2, s, start:]``: three components of ring slot ``s`` from column ``start``."""
    return A[0, s, start:], A[1, s, start:], A[2, s, start:]


@nb.njit(inline="always", cache=True)
def _buffer_views(F):
    """``F[0..2, 1:]``: the three components of the row buffer ``F[3, W]`` from its first
    real column (column 0 is the left ghost), indexed by the row's column ``C``."""
    return F[0, 1:], F[1, 1:], F[2, 1:]


@nb.njit(inline="always", cache=True)
def _views4(A, s, start):
    """``A[0..3, s, start:]``: four components of ring slot ``s`` from column ``start``."""
    return A[0, s, start:], A[1, s, start:], A[2, s, start:], A[3, s, start:]


@nb.njit(inline="always", cache=True)
def _row_views(X, R, Ru, Rd, b, o):
    """Position views (x, y, z) of this row (slot ``R``, from column ``b``) and of the rows
    above (``Ru``) and below (``Rd``) (from ``b + o``), as the row kernels index them."""
    rx, ry, rz = _views(X, R, b)
    ux, uy, uz = _views(X, Ru, b + o)
    dx, dy, dz = _views(X, Rd, b + o)
    return rx, ry, rz, ux, uy, uz, dx, dy, dz


@nb.njit(inline="always", cache=True)
def _row_span(q, ny, half, c0, c1):
    """(R, P0, P1, o, slot) of the unwrapped row ``q``: its row, the padded column range
    ``[P0, P1)`` of a stage (``c0``/``c1`` per row), its parity and its ring slot."""
    R = q % ny
    return R, c0[R], c1[R], (R + half) % 2, q & 3


@nb.njit(inline="always", cache=True)
def _finish_slot(A, sl, P0, P1, nx):
    """Ring slot ``sl`` of ``A[k, slot, W]`` after a stage wrote columns ``[P0, P1)``: the
    periodic ghosts of a whole row, else zeros outside (the slot held another row)."""
    if P1 - P0 == nx:
        _ghost_copy(A, sl, nx)
    else:
        W = A.shape[2]
        for k in range(A.shape[0]):
            for P in range(P0):
                A[k, sl, P] = 0.0
            for P in range(P1, W):
                A[k, sl, P] = 0.0


# ---------------------------------------------------------------------------------------------
# positions into the padded structure-of-arrays ring
#
# Indexing note: numba checks for negative indices (wraparound) unless it can prove an index
# non-negative, and that check stops LLVM from vectorising. Every column loop below therefore
# runs k = 0, 1, ... over views that start one column left of the run, so that the padded
# column P = P0 + k is k + 1 and its left neighbour k.
@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _transpose_row(pos, X, nx, R, sl):
    """Row ``R`` of the (N, 3) positions into slot ``sl`` of the ring ``X[3, slots, W]``, with
    the periodic ghost columns."""
    pr = pos[R * nx:(R + 1) * nx]
    xr, yr, zr = _views(X, sl, 1)
    for C in range(nx):
        xr[C] = pr[C, 0]
        yr[C] = pr[C, 1]
        zr[C] = pr[C, 2]
    for a in range(3):
        X[a, sl, 0] = X[a, sl, nx]
        X[a, sl, nx + 1] = X[a, sl, 1]


# ---------------------------------------------------------------------------------------------
# triangle normals
@nb.njit(inline="always", cache=True)
def _edges_up(rx, ry, rz, ux, uy, uz, k, Lx, Ly, iLx, iLy):
    """The bond vectors ``d_s = r_s - r_p`` of column ``k`` to E, NE and NW (this row ``r``,
    the row above ``u``; views as the row kernels take them): the edges of up(p) =
    (p, E, NE) and down(p) = (p, NE, NW), 9 numbers, minimum-imaged in x and y."""
    xi = rx[k + 1]
    yi = ry[k + 1]
    zi = rz[k + 1]
    return (min_image(rx[k + 2] - xi, Lx, iLx), min_image(ry[k + 2] - yi, Ly, iLy), rz[k + 2] - zi,
            min_image(ux[k + 1] - xi, Lx, iLx), min_image(uy[k + 1] - yi, Ly, iLy), uz[k + 1] - zi,
            min_image(ux[k] - xi, Lx, iLx), min_image(uy[k] - yi, Ly, iLy), uz[k] - zi)


@nb.njit(inline="always", cache=True)
def _unit_normal(ax, ay, az, bx, by, bz):
    """``(n, 1/|m|)`` of ``m = a x b``: four numbers (:func:`_rsqrt`)."""
    mx, my, mz = cross(ax, ay, az, bx, by, bz)
    im = _rsqrt(mx * mx + my * my + mz * mz)
    return mx * im, my * im, mz * im, im


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _normals_row(X, NU, ND, R, Ru, t, o, P0, P1, Lx, Ly, iLx, iLy):
    b = P0 - 1
    rx, ry, rz = _views(X, R, b)
    ux, uy, uz = _views(X, Ru, b + o)
    nux, nuy, nuz, imu = _views4(NU, t, P0)
    ndx, ndy, ndz, imd = _views4(ND, t, P0)
    for k in range(_rounded(P1 - P0)):
        ex, ey, ez, ax, ay, az, bx, by, bz = _edges_up(rx, ry, rz, ux, uy, uz, k, Lx, Ly, iLx,
                                                       iLy)
        # up = (p, E, NE): m = e x a; down = (p, NE, NW): m = a x b
        nux[k], nuy[k], nuz[k], imu[k] = _unit_normal(ex, ey, ez, ax, ay, az)
        ndx[k], ndy[k], ndz[k], imd[k] = _unit_normal(ax, ay, az, bx, by, bz)


# ---------------------------------------------------------------------------------------------
# per-triangle gradient vectors G
@nb.njit(inline="always", cache=True)
def _hinge_term(on, n1x, n1y, n1z, qx, qy, qz):
    """:func:`~mdfilm.forces.bending.hinge_term` of a triangle (normal ``n1``) and its edge
    neighbour (normal ``q``), zero where that hinge is not in the term (``on`` false)."""
    gx, gy, gz, e = hinge_term(n1x, n1y, n1z, qx, qy, qz)
    return (gx if on else 0.0), (gy if on else 0.0), (gz if on else 0.0), (e if on else 0.0)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _g_up_row(NU, ND, GU, HM, t, td, th, tg, o, P0, P1, Cb):
    """G of the up triangles of one row into ``GU[:, tg]``, from the normals of this row
    (``NU/ND[:, t]``) and of the row below (``ND[:, td]``) and the hinge bits ``HM[th]``.
    Neighbours of up(p): e0 down(SE) (row below, P+o), e1 down(E) (P+1), e2 down(p) (P).
    Returns the energy of those hinges (each hinge is seen from exactly one up triangle)."""
    b = P0 - 1
    nux, nuy, nuz, imu = NU[0, t, P0:], NU[1, t, P0:], NU[2, t, P0:], NU[3, t, P0:]
    ndx, ndy, ndz = ND[0, t, P0:], ND[1, t, P0:], ND[2, t, P0:]
    # down normals of the row below: SE at P+o -> [k+1]
    bdx, bdy, bdz = ND[0, td, b + o:], ND[1, td, b + o:], ND[2, td, b + o:]
    hm = HM[th, P0:]
    gux, guy, guz = GU[0, tg, P0:], GU[1, tg, P0:], GU[2, tg, P0:]
    e = 0.0
    nv = P1 - P0
    for k in range(_rounded(nv)):
        m = hm[k]
        n1x, n1y, n1z = nux[k], nuy[k], nuz[k]
        ax, ay, az, ea = _hinge_term((m & 1) != 0, n1x, n1y, n1z, bdx[k + 1], bdy[k + 1],
                                     bdz[k + 1])
        bx, by, bz, eb = _hinge_term((m & 2) != 0, n1x, n1y, n1z, ndx[k + 1], ndy[k + 1],
                                     ndz[k + 1])
        cx, cy, cz, ec = _hinge_term((m & 4) != 0, n1x, n1y, n1z, ndx[k], ndy[k], ndz[k])
        e += ((ea + eb) + ec) if k < nv else 0.0
        s = Cb * imu[k]
        act = (m & 7) != 0
        gux[k] = s * ((ax + bx) + cx) if act else 0.0
        guy[k] = s * ((ay + by) + cy) if act else 0.0
        guz[k] = s * ((az + bz) + cz) if act else 0.0
    return Cb * e


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _g_down_row(NU, ND, GD, HM, t, tu, th, tg, o, P0, P1, Cb):
    """G of the down triangles of one row into ``GD[:, tg]`` (normals of this row ``t`` and
    of the row above ``tu``); neighbours of down(p): f0 up(p) (P), f1 up(NW) (row above,
    P+o-1), f2 up(W) (P-1)."""
    b = P0 - 1
    nux, nuy, nuz = NU[0, t, b:], NU[1, t, b:], NU[2, t, b:]
    ndx, ndy, ndz, imd = ND[0, t, P0:], ND[1, t, P0:], ND[2, t, P0:], ND[3, t, P0:]
    # up normals of the row above: NW at P+o-1 -> [k]
    aux, auy, auz = NU[0, tu, b + o:], NU[1, tu, b + o:], NU[2, tu, b + o:]
    hm = HM[th, P0:]
    gdx, gdy, gdz = GD[0, tg, P0:], GD[1, tg, P0:], GD[2, tg, P0:]
    for k in range(_rounded(P1 - P0)):
        m = hm[k]
        n1x, n1y, n1z = ndx[k], ndy[k], ndz[k]
        ax, ay, az, ea = _hinge_term((m & 8) != 0, n1x, n1y, n1z, nux[k + 1], nuy[k + 1],
                                     nuz[k + 1])
        bx, by, bz, eb = _hinge_term((m & 16) != 0, n1x, n1y, n1z, aux[k], auy[k], auz[k])
        cx, cy, cz, ec = _hinge_term((m & 32) != 0, n1x, n1y, n1z, nux[k], nuy[k], nuz[k])
        s = Cb * imd[k]
        act = (m & 56) != 0
        gdx[k] = s * ((ax + bx) + cx) if act else 0.0
        gdy[k] = s * ((ay + by) + cy) if act else 0.0
        gdz[k] = s * ((az + bz) + cz) if act else 0.0


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _ghost_copy(A, t, nx):
    """Periodic ghost columns of row ``t`` of every component of ``A[k, t, :]``."""
    for k in range(A.shape[0]):
        A[k, t, 0] = A[k, t, nx]
        A[k, t, nx + 1] = A[k, t, 1]


# ---------------------------------------------------------------------------------------------
# per-particle forces of one row into the row buffer F[3, W]
@nb.njit(inline="always", cache=True)
def _tilt_add(sx, sy, sz, vx, vy, h, q):
    """``s +`` :func:`~mdfilm.forces.tilted_gravity.tilt_vertex_force` (``v`` the next
    vertex minus the previous one)."""
    fx, fy, fz = tilt_vertex_force(vx, vy, h, q)
    return sx + fx, sy + fy, sz + fz


@nb.njit(inline="always", cache=True)
def _bond_vectors(rx, ry, rz, ux, uy, uz, dx, dy, dz, k, Lx, Ly, iLx, iLy):
    """The six bond vectors ``d_s = r_s - r_p`` of column ``k`` (views of this row ``r``, the
    row above ``u`` and below ``d``, as the row kernels take them), in slot order E, NE, NW,
    W, SW, SE: 18 numbers ``(x, y, z)`` per slot, minimum-imaged in x and y."""
    xi = rx[k + 1]
    yi = ry[k + 1]
    zi = rz[k + 1]
    return _edges_up(rx, ry, rz, ux, uy, uz, k, Lx, Ly, iLx, iLy) + (
            min_image(rx[k] - xi, Lx, iLx), min_image(ry[k] - yi, Ly, iLy), rz[k] - zi,
            min_image(dx[k] - xi, Lx, iLx), min_image(dy[k] - yi, Ly, iLy), dz[k] - zi,
            min_image(dx[k + 1] - xi, Lx, iLx), min_image(dy[k + 1] - yi, Ly, iLy),
            dz[k + 1] - zi)


@nb.njit(inline="always", cache=True)
def _tilt_six(sx, sy, sz, ex, ey, nex, ney, nwx, nwy, wx, wy, swx, swy, sex, sey, hu, qu, hd, qd,
              hu1, qu1, hd1, qd1, k):
    """``s +`` the tilted-gravity forces of the particle's six triangles: up(p) = (p, E, NE),
    down(p) = (p, NE, NW), up(W) = (W, p, NW) (this row's (h, q) at ``[k + 1]``, ``[k]``),
    down(SW) = (SW, p, W), up(SW) = (SW, SE, p), down(SE) = (SE, E, p) (the row below's, at
    ``[k]``, ``[k + 1]``); ``v`` of each is the in-plane difference of the particle's two
    bond vectors in that triangle."""
    sx, sy, sz = _tilt_add(sx, sy, sz, ex - nex, ey - ney, hu[k + 1], qu[k + 1])
    sx, sy, sz = _tilt_add(sx, sy, sz, nex - nwx, ney - nwy, hd[k + 1], qd[k + 1])
    sx, sy, sz = _tilt_add(sx, sy, sz, nwx - wx, nwy - wy, hu[k], qu[k])
    sx, sy, sz = _tilt_add(sx, sy, sz, wx - swx, wy - swy, hd1[k], qd1[k])
    sx, sy, sz = _tilt_add(sx, sy, sz, swx - sex, swy - sey, hu1[k], qu1[k])
    return _tilt_add(sx, sy, sz, sex - ex, sey - ey, hd1[k + 1], qd1[k + 1])


@nb.njit(inline="always", cache=True)
def _tilt_views(TG, t0, t1, b, o):
    """(h, q) views of the up and down triangles of this row (``TG[:, t0]``) and of the row
    below (``TG[:, t1]``), aligned as :func:`_tilt_six` reads them."""
    return (TG[0, t0, b:], TG[1, t0, b:], TG[2, t0, b:], TG[3, t0, b:],
            TG[0, t1, b + o:], TG[1, t1, b + o:], TG[2, t1, b + o:], TG[3, t1, b + o:])


@nb.njit(inline="always", cache=True)
def _liquid_body(X, F, TG, R, Ru, Rd, t0, t1, o, P0, P1, kl, Lx, Ly, iLx, iLy, tilt):
    """All six bonds liquid springs (:func:`~mdfilm.forces.liquid_springs.liquid_bond`
    factored: ``f = kl sum_s d_s``), plus (``tilt``) the tilted-gravity forces of the six
    triangles (``TG[:, t0]`` this row's, ``TG[:, t1]`` the row below's: :func:`_tilt_row`);
    returns the energy of the bonds E, NE, NW (each bond once)."""
    b = P0 - 1
    rx, ry, rz, ux, uy, uz, dx, dy, dz = _row_views(X, R, Ru, Rd, b, o)
    hu, qu, hd, qd, hu1, qu1, hd1, qd1 = _tilt_views(TG, t0, t1, b, o)
    fx, fy, fz = F[0, P0:], F[1, P0:], F[2, P0:]
    e = 0.0
    nv = P1 - P0
    for k in range(_rounded(nv)):
        (ex, ey, ez, nex, ney, nez, nwx, nwy, nwz, wx, wy, wz, swx, swy, swz, sex, sey,
         sez) = _bond_vectors(rx, ry, rz, ux, uy, uz, dx, dy, dz, k, Lx, Ly, iLx, iLy)
        sx = kl * (((ex + nex) + (nwx + wx)) + (swx + sex))
        sy = kl * (((ey + ney) + (nwy + wy)) + (swy + sey))
        sz = kl * (((ez + nez) + (nwz + wz)) + (swz + sez))
        if tilt:
            sx, sy, sz = _tilt_six(sx, sy, sz, ex, ey, nex, ney, nwx, nwy, wx, wy, swx, swy,
                                   sex, sey, hu, qu, hd, qd, hu1, qu1, hd1, qd1, k)
        fx[k] = sx
        fy[k] = sy
        fz[k] = sz
        en = ((ex * ex + nex * nex + nwx * nwx) + (ey * ey + ney * ney + nwy * nwy)
              + (ez * ez + nez * nez + nwz * nwz))
        e += en if k < nv else 0.0
    return 0.5 * kl * e


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _liquid_run(X, F, TG, R, Ru, Rd, o, P0, P1, kl, Lx, Ly, iLx, iLy):
    """All six bonds liquid springs (see :func:`_liquid_body`; ``TG`` is not read)."""
    return _liquid_body(X, F, TG, R, Ru, Rd, 0, 0, o, P0, P1, kl, Lx, Ly, iLx, iLy, False)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _liquid_run_tilt(X, F, TG, R, Ru, Rd, t0, t1, o, P0, P1, kl, Lx, Ly, iLx, iLy):
    """All six bonds liquid springs and the tilted-gravity gather (see :func:`_liquid_body`)."""
    return _liquid_body(X, F, TG, R, Ru, Rd, t0, t1, o, P0, P1, kl, Lx, Ly, iLx, iLy, True)


@nb.njit(inline="always", cache=True)
def _bond_coef(t, r2, ks, r0, kl):
    """(force coefficient along d, stretch energy, liquid energy) of one bond of type t seen
    from one end: :func:`~mdfilm.forces.stretch.stretch_bond` or
    :func:`~mdfilm.forces.liquid_springs.liquid_bond`."""
    cs, es = stretch_bond(r2, _rsqrt(r2), ks, r0)
    cl, el = liquid_bond(r2, kl)
    coef = cs if t == BT_STRETCH else (cl if t == BT_LIQUID else 0.0)
    return coef, (es if t == BT_STRETCH else 0.0), (el if t == BT_LIQUID else 0.0)


@nb.njit(inline="always", cache=True)
def _cross_add(sx, sy, sz, ax, ay, az, gx, gy, gz):
    cx, cy, cz = cross(ax, ay, az, gx, gy, gz)
    return sx + cx, sy + cy, sz + cz


@nb.njit(inline="always", cache=True)
def _bond_sum(btr, k, ks, r0, kl, ex, ey, ez, nex, ney, nez, nwx, nwy, nwz, wx, wy, wz, swx,
              swy, swz, sex, sey, sez):
    """``f_p = sum_s coef_s d_s`` over the six slots (slot s's bond type: bits 2s, 2s+1 of
    ``btr[k]``) and the (stretch, liquid) energies of the bonds E, NE, NW (each bond once)."""
    bt = np.int32(btr[k])
    c0, en0, eq0 = _bond_coef(bt & 3, ex * ex + ey * ey + ez * ez, ks, r0, kl)
    c1, en1, eq1 = _bond_coef((bt >> 2) & 3, nex * nex + ney * ney + nez * nez, ks, r0, kl)
    c2, en2, eq2 = _bond_coef((bt >> 4) & 3, nwx * nwx + nwy * nwy + nwz * nwz, ks, r0, kl)
    c3, _, _ = _bond_coef((bt >> 6) & 3, wx * wx + wy * wy + wz * wz, ks, r0, kl)
    c4, _, _ = _bond_coef((bt >> 8) & 3, swx * swx + swy * swy + swz * swz, ks, r0, kl)
    c5, _, _ = _bond_coef((bt >> 10) & 3, sex * sex + sey * sey + sez * sez, ks, r0, kl)
    return (((c0 * ex + c1 * nex) + (c2 * nwx + c3 * wx)) + (c4 * swx + c5 * sex),
            ((c0 * ey + c1 * ney) + (c2 * nwy + c3 * wy)) + (c4 * swy + c5 * sey),
            ((c0 * ez + c1 * nez) + (c2 * nwz + c3 * wz)) + (c4 * swz + c5 * sez),
            (en0 + en1) + en2, (eq0 + eq1) + eq2)


@nb.njit(inline="always", cache=True, fastmath=FASTMATH, error_model="numpy")
def _mixed_body(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0, kl,
                bend, tilt, Lx, Ly, iLx, iLy):
    """Any bond types per slot, bending from G (rows t0 = this row's triangles, t1 = the row
    below's) when ``bend``, tilted gravity from TG (rows s0, s1) when ``tilt``. Returns
    (stretch energy, liquid energy) of the bonds E, NE, NW."""
    b = P0 - 1
    rx, ry, rz, ux, uy, uz, dx, dy, dz = _row_views(X, R, Ru, Rd, b, o)
    btr = BT[Rb, P0:]
    # G of this row's triangles (up(p), down(p) at P -> [k+1], up(W) at P-1 -> [k]) and of
    # the row below's (down(SW), up(SW) at P+o-1 -> [k], down(SE) at P+o -> [k+1])
    gux, guy, guz = _views(GU, t0, b)
    gdx, gdy, gdz = _views(GD, t0, b)
    hux, huy, huz = _views(GU, t1, b + o)
    hdx, hdy, hdz = _views(GD, t1, b + o)
    thu, tqu, thd, tqd, thu1, tqu1, thd1, tqd1 = _tilt_views(TG, s0, s1, b, o)
    fx, fy, fz = F[0, P0:], F[1, P0:], F[2, P0:]
    es = 0.0
    el = 0.0
    for k in range(P1 - P0):
        (ex, ey, ez, nex, ney, nez, nwx, nwy, nwz, wx, wy, wz, swx, swy, swz, sex, sey,
         sez) = _bond_vectors(rx, ry, rz, ux, uy, uz, dx, dy, dz, k, Lx, Ly, iLx, iLy)
        sfx, sfy, sfz, e1, e2 = _bond_sum(btr, k, ks, r0, kl, ex, ey, ez, nex, ney, nez, nwx,
                                          nwy, nwz, wx, wy, wz, swx, swy, swz, sex, sey, sez)
        es += e1
        el += e2
        if bend:
            # bending: sum over the six triangles of (r_next - r_prev) x G_t
            # up(p) = (p, E, NE): (d_E - d_NE) x G
            sfx, sfy, sfz = _cross_add(sfx, sfy, sfz, ex - nex, ey - ney, ez - nez,
                                       gux[k + 1], guy[k + 1], guz[k + 1])
            # down(p) = (p, NE, NW): (d_NE - d_NW) x G
            sfx, sfy, sfz = _cross_add(sfx, sfy, sfz, nex - nwx, ney - nwy, nez - nwz,
                                       gdx[k + 1], gdy[k + 1], gdz[k + 1])
            # up(W) = (W, p, NW): (d_NW - d_W) x G
            sfx, sfy, sfz = _cross_add(sfx, sfy, sfz, nwx - wx, nwy - wy, nwz - wz,
                                       gux[k], guy[k], guz[k])
            # down(SW) = (SW, p, W): (d_W - d_SW) x G
            sfx, sfy, sfz = _cross_add(sfx, sfy, sfz, wx - swx, wy - swy, wz - swz,
                                       hdx[k], hdy[k], hdz[k])
            # up(SW) = (SW, SE, p): (d_SW - d_SE) x G
            sfx, sfy, sfz = _cross_add(sfx, sfy, sfz, swx - sex, swy - sey, swz - sez,
                                       hux[k], huy[k], huz[k])
            # down(SE) = (SE, E, p): (d_SE - d_E) x G
            sfx, sfy, sfz = _cross_add(sfx, sfy, sfz, sex - ex, sey - ey, sez - ez,
                                       hdx[k + 1], hdy[k + 1], hdz[k + 1])
        if tilt:
            sfx, sfy, sfz = _tilt_six(sfx, sfy, sfz, ex, ey, nex, ney, nwx, nwy, wx, wy, swx,
                                      swy, sex, sey, thu, tqu, thd, tqd, thu1, tqu1, thd1, tqd1,
                                      k)
        fx[k] = sfx
        fy[k] = sfy
        fz[k] = sfz
    return es, el


def _mixed_run_kernel(bend: bool, tilt: bool):
    """The row kernel of the mixed runs with bending (``bend``) and tilted gravity (``tilt``)
    on or off: :func:`_mixed_body` compiled on its own (``noalias``) for one pair of flags.
    The flags are closure constants, which numba freezes: each kernel is specialised at
    compile time, the parts it does not run compiled out (a run-time flag would keep them
    in the vectorised loop). Without tilt its ``s0``/``s1`` are unused (taken as 0)."""

    @nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
    def run(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0, kl, Lx, Ly,
            iLx, iLy):
        return _mixed_body(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0 if tilt else 0,
                           s1 if tilt else 0, o, P0, P1, ks, r0, kl, bend, tilt, Lx, Ly, iLx,
                           iLy)

    return run


_mixed_run_flat = _mixed_run_kernel(False, False)
_mixed_run_bend = _mixed_run_kernel(True, False)
_mixed_run_flat_tilt = _mixed_run_kernel(False, True)
_mixed_run_bend_tilt = _mixed_run_kernel(True, True)


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _zero_run(F, P0, P1):
    for a in range(3):
        fa = F[a, P0:]
        for k in range(P1 - P0):
            fa[k] = 0.0


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _gravity_row(X, F, gwr, kg, R, nx, ic, ind, Lx, Ly, iLx, iLy):
    """:func:`~mdfilm.forces.gravity_linear.gravity_force` with ``k_g w`` over the row (w =
    membership count); returns (energy, number of particles inside the indenter's sphere)."""
    xr, yr, zr = _views(X, R, 1)
    fz = F[2, 1:]
    cx, cy, cz = ic[IC_CX], ic[IC_CY], ic[IC_CZ]
    R2 = ic[IC_RADIUS] * ic[IC_RADIUS] if ind else -1.0
    e = 0.0
    hits = 0
    for C in range(nx):
        z = zr[C]
        f, eg = gravity_force(z, kg * gwr[C])
        fz[C] += f
        e += eg
        dxx = min_image(xr[C] - cx, Lx, iLx)
        dyy = min_image(yr[C] - cy, Ly, iLy)
        dz = z - cz
        hits += 1 if dxx * dxx + dyy * dyy + dz * dz < R2 else 0
    return e, hits


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _indenter_row(X, F, R, nx, ic, Lx, Ly, iLx, iLy, acc):
    """:func:`~mdfilm.forces.indenter.indenter_push` on the row's particles inside the
    sphere; energy and reaction into ``acc``."""
    cx, cy, cz, rad, K = ic[IC_CX], ic[IC_CY], ic[IC_CZ], ic[IC_RADIUS], ic[IC_K]
    R2 = rad * rad
    xr, yr, zr = _views(X, R, 1)
    fxr, fyr, fzr = _buffer_views(F)
    for C in range(nx):
        dz = zr[C] - cz
        if dz * dz >= R2:
            continue
        dxx = min_image(xr[C] - cx, Lx, iLx)
        dyy = min_image(yr[C] - cy, Ly, iLy)
        r2 = dxx * dxx + dyy * dyy + dz * dz
        if r2 >= R2:
            continue
        s, en = indenter_push(r2, rad, K)
        acc[A_INDENTER] += en
        fxr[C] += s * dxx
        fyr[C] += s * dyy
        fzr[C] += s * dz
        acc[A_RX] -= s * dxx
        acc[A_RY] -= s * dyy
        acc[A_RZ] -= s * dz


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _store_row(F, out, fbuf, add_fbuf, nx, R):
    """Row buffer (+ the scatter terms' chunk buffers) -> ``out`` rows (N, 3)."""
    base = R * nx
    orow = out[base:base + nx]
    fx, fy, fz = _buffer_views(F)
    if add_fbuf:
        for c in range(fbuf.shape[0]):
            fb = fbuf[c, base:base + nx]
            for C in range(nx):
                fx[C] += fb[C, 0]
                fy[C] += fb[C, 1]
                fz[C] += fb[C, 2]
    for C in range(nx):
        orow[C, 0] = fx[C]
        orow[C, 1] = fy[C]
        orow[C, 2] = fz[C]


# ---------------------------------------------------------------------------------------------
# tilted-triangle gravity: U = (1/2) rho g A_xy zbar^2 per triangle (forces/tilted_gravity.py)
@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _tilt_row(X, TG, TGM, sR, sRu, tg, th, o, P0, P1, rg, Lx, Ly, iLx, iLy):
    """Per triangle of one row, ``h = rho g zbar^2 / 4`` and ``q = rho g A zbar / 3`` into
    ``TG[0:2, tg]`` (up) and ``TG[2:4, tg]`` (down) (zero for a triangle not in the term,
    bits 1/2 of ``TGM[th]``); returns the energy ``sum (1/2) rho g A zbar^2`` of the row.
    ``A`` is the signed projected area (the z part of the cross product of the minimum-imaged
    edges, halved), ``zbar`` the mean height."""
    b = P0 - 1
    rx, ry, rz = _views(X, sR, b)
    ux, uy, uz = _views(X, sRu, b + o)
    mk = TGM[th, P0:]
    hu, qu, hd, qd = _views4(TG, tg, P0)
    e = 0.0
    nv = P1 - P0
    for k in range(_rounded(nv)):
        ex, ey, _, ax, ay, _, bx, by, _ = _edges_up(rx, ry, rz, ux, uy, uz, k, Lx, Ly, iLx, iLy)
        z0 = rz[k + 1]
        h1, q1, e1 = tilt_coefficients(rg, signed_area(ex, ey, ax, ay),
                                       (z0 + rz[k + 2] + uz[k + 1]) * THIRD)
        h2, q2, e2 = tilt_coefficients(rg, signed_area(ax, ay, bx, by),
                                       (z0 + uz[k + 1] + uz[k]) * THIRD)
        on_u = (mk[k] & 1) != 0
        on_d = (mk[k] & 2) != 0
        hu[k] = h1 if on_u else 0.0
        qu[k] = q1 if on_u else 0.0
        hd[k] = h2 if on_d else 0.0
        qd[k] = q2 if on_d else 0.0
        e += ((e1 if on_u else 0.0) + (e2 if on_d else 0.0)) if k < nv else 0.0
    return e


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _tilt_gather(X, TG, F, sR, sU, sD, t0, t1, o, P0, P1, Lx, Ly, iLx, iLy):
    """Add the tilted-gravity forces of each particle's six triangles to the row buffer
    (their h, q from :func:`_tilt_row`: ``TG[:, t0]`` this row's, ``TG[:, t1]`` the row
    below's), with the in-plane edge vectors from the minimum-imaged neighbours."""
    b = P0 - 1
    rx, ry, rz, ux, uy, uz, dx, dy, dz = _row_views(X, sR, sU, sD, b, o)
    hu, qu, hd, qd, hu1, qu1, hd1, qd1 = _tilt_views(TG, t0, t1, b, o)
    fx, fy, fz = F[0, P0:], F[1, P0:], F[2, P0:]
    for k in range(_rounded(P1 - P0)):
        ex, ey, _, nex, ney, _, nwx, nwy, _, wx, wy, _, swx, swy, _, sex, sey, _ = \
            _bond_vectors(rx, ry, rz, ux, uy, uz, dx, dy, dz, k, Lx, Ly, iLx, iLy)
        fx[k], fy[k], fz[k] = _tilt_six(fx[k], fy[k], fz[k], ex, ey, nex, ney, nwx, nwy, wx,
                                        wy, swx, swy, sex, sey, hu, qu, hd, qd, hu1, qu1, hd1,
                                        qd1, k)


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _tilt_stage(X, TG, TGM, trg, tc0, tc1, q, ny, nx, half, rg, Lx, Ly, iLx, iLy):
    """:func:`_tilt_row` of the unwrapped row ``q`` into its ring slot, with the periodic
    ghosts (whole rows) or zeros outside its range; returns its energy (0 when the row has no
    triangle of the term)."""
    R, P0, P1, o, sl = _row_span(q, ny, half, tc0, tc1)
    if P1 <= P0:
        return 0.0
    e = _tilt_row(X, TG, TGM, sl, (q + 1) & 3, sl, trg[R], o, P0, P1, rg, Lx, Ly, iLx, iLy)
    _finish_slot(TG, sl, P0, P1, nx)
    return e


# ---------------------------------------------------------------------------------------------
# the driver: one call per force evaluation, one parallel region
#
# Each chunk of rows [r0, r1) streams through its rows with small private ring buffers (four
# slots each, slot = unwrapped row index & 3): before the forces of row R it transposes row
# R + 2 of the positions, computes the normals of the triangles of row R + 1 and the G of row
# R, so that the forces of R find the positions of R - 1 .. R + 1 and the G of R - 1 and R in
# the rings. A chunk first warms its rings up on the two rows before r0 (recomputing what the
# neighbouring chunk also computes: never shared, so nothing is written twice).
RING = 4
ZERO_SLOT = 4  # the G rings' fifth slot stays zero: the G of a row without active triangles


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _bend_row(X, NU, ND, GU, GD, HM, trow, bc0, bc1, q, ny, nx, half, Lx, Ly, iLx, iLy, Cb,
              what):
    """Normals (``what == 0``) or G (``what == 1``, returns the hinge energy) of the
    triangles of the unwrapped row ``q``; False/0 when the row has no active triangle."""
    R, P0, P1, o, sl = _row_span(q, ny, half, bc0, bc1)
    if P1 <= P0:
        return 0.0
    if what == 0:
        _normals_row(X, NU, ND, sl, (q + 1) & 3, sl, o, P0, P1, Lx, Ly, iLx, iLy)
        if P1 - P0 == nx:
            _ghost_copy(NU, sl, nx)
            _ghost_copy(ND, sl, nx)
        return 0.0
    th = trow[R]
    e = _g_up_row(NU, ND, GU, HM, sl, (q - 1) & 3, th, sl, o, P0, P1, Cb)
    _g_down_row(NU, ND, GD, HM, sl, (q + 1) & 3, th, sl, o, P0, P1, Cb)
    _finish_slot(GU, sl, P0, P1, nx)
    _finish_slot(GD, sl, P0, P1, nx)
    return e


# ---------------------------------------------------------------------------------------------
# site terms: any per-particle function, added to the row buffer before it is written out
@nb.njit(cache=True, error_model="numpy")
def _no_site_row(X, F, sl, nx, base, sw, sp, se):
    """The site pass of :func:`fused_forces` (no site term: nothing)."""
    return None


#: What :func:`fused_forces` runs per row for the site terms; :func:`fused_with_sites`
#: compiles the same driver with these two set to the terms' composed row kernel
_HAS_SITES = False
_site_row = _no_site_row


def _site_link(prev, site, s):
    """A row kernel: ``prev``'s, then site term ``s``'s function ``site(x, y, z, w, p)`` on
    each particle of the row with a non-zero weight ``w = sw[s, particle]`` (``p = sp[s]``),
    its forces added to the row buffer and its energy to ``se[s]``."""

    @nb.njit(error_model="numpy")
    def row(X, F, sl, nx, base, sw, sp, se):
        prev(X, F, sl, nx, base, sw, sp, se)
        xr, yr, zr = _views(X, sl, 1)
        fx, fy, fz = _buffer_views(F)
        w = sw[s, base:base + nx]
        p = sp[s]
        e = 0.0
        for C in range(nx):
            if w[C] != 0.0:
                en, gx, gy, gz = site(xr[C], yr[C], zr[C], w[C], p)
                fx[C] += gx
                fy[C] += gy
                fz[C] += gz
                e += en
        se[s] += e

    return row


_WITH_SITES: dict = {}


def fused_with_sites(sites: tuple):
    """:func:`fused_forces` running the site functions ``sites`` too (site term ``s``: weights
    ``sw[s]``, parameters ``sp[s]``, per-chunk energies ``se[:, s]``), on each row after the
    other terms: the same driver compiled with its site pass set (once per tuple of
    functions and process; not cached on disk, as its functions may live anywhere). No
    sites: :func:`fused_forces` itself."""
    if not sites:
        return fused_forces
    fn = _WITH_SITES.get(sites)
    if fn is None:
        row = _no_site_row
        for s, site in enumerate(sites):
            row = _site_link(row, site, s)
        py = fused_forces.py_func
        g = dict(py.__globals__, _HAS_SITES=True, _site_row=row)
        f = types.FunctionType(py.__code__, g, py.__name__, py.__defaults__, py.__closure__)
        fn = _WITH_SITES[sites] = nb.njit(parallel=True, error_model="numpy")(f)
    return fn


# One function: its prange is the pass's only parallel region, each chunk's rings its locals
@nb.njit(parallel=True, cache=True, error_model="numpy")
def fused_forces(pos, out, BT, seg_ptr, segs, row_chunks, HM, trow, bc0, bc1, Xr, NUr, NDr,
                 GUr, GDr, TGM, trg, tc0, tc1, tgrow, TGr, Fbuf, fbuf, add_fbuf, frow, gw, fp,
                 ebuf, acc, tot, nx, ny, sw, sp, se):
    """All fused terms' forces into ``out`` (overwritten); per-chunk energies into ``ebuf``
    ``[nchunk, 6]`` (the :data:`KINDS`' energy slots) and the sphere's reaction into
    ``acc[nchunk, 2:5]``; their sums over the chunks into ``tot[9]`` (the six energies, then
    the reaction). The site terms' per-chunk energies go to ``se[nchunk, nsite]``
    (:func:`fused_with_sites`; here ``sw``, ``sp``, ``se`` are not read).

    ``fp``: the parameter record, named slots ``P_*`` (:data:`N_PARAMS`). When
    ``add_fbuf``, the scatter terms' chunk buffers ``fbuf`` are added on the rows ``R`` with
    ``frow[R] != 0`` (the rows those terms can touch).
    """
    Lx = fp[P_LX]
    Ly = fp[P_LY]
    iLx = 1.0 / Lx
    iLy = 1.0 / Ly
    ks = fp[P_KS]
    r0 = fp[P_R0]
    kl = fp[P_KL]
    Cb = fp[P_CB]
    kg = fp[P_KG]
    ind = fp[P_IND_ON] != 0.0
    bend = fp[P_BEND_ON] != 0.0
    rg = fp[P_RHO_G]
    tilt = fp[P_TILT_ON] != 0.0
    ic = fp[P_CX:P_K + 1]
    nchunk = row_chunks.shape[0] - 1
    half = ny // 2
    for c in prange(nchunk):
        X = Xr[c]
        NU = NUr[c]
        ND = NDr[c]
        GU = GUr[c]
        GD = GDr[c]
        TG = TGr[c]
        F = Fbuf[c]
        ac = acc[c]
        for a in range(A_RZ + 1):
            ac[a] = 0.0
        ra = row_chunks[c]
        rb = row_chunks[c + 1]
        es = 0.0
        el = 0.0
        eb = 0.0
        et = 0.0
        if rb > ra:
            # warm-up: positions of rows ra-2 .. ra+1, normals of ra-2 .. ra, G of ra-1
            for q in range(ra - 2, ra + 2):
                _transpose_row(pos, X, nx, (q + ny) % ny, (q + ny) & 3)
            gprev = ZERO_SLOT
            if bend:
                for q in range(ra - 2, ra + 1):
                    _bend_row(X, NU, ND, GU, GD, HM, trow, bc0, bc1, q + ny, ny, nx, half, Lx,
                              Ly, iLx, iLy, Cb, 0)
                qm = ra - 1 + ny
                if bc1[qm % ny] > bc0[qm % ny]:
                    _bend_row(X, NU, ND, GU, GD, HM, trow, bc0, bc1, qm, ny, nx, half, Lx, Ly,
                              iLx, iLy, Cb, 1)
                    gprev = qm & 3
            tprev = ZERO_SLOT
            if tilt:
                qm = ra - 1 + ny
                if tc1[qm % ny] > tc0[qm % ny]:
                    _tilt_stage(X, TG, TGM, trg, tc0, tc1, qm, ny, nx, half, rg, Lx, Ly, iLx,
                                iLy)
                    tprev = qm & 3
            for R in range(ra, rb):
                q = R + ny  # unwrapped, positive
                _transpose_row(pos, X, nx, (q + 2) % ny, (q + 2) & 3)
                gcur = ZERO_SLOT
                if bend:
                    _bend_row(X, NU, ND, GU, GD, HM, trow, bc0, bc1, q + 1, ny, nx, half, Lx,
                              Ly, iLx, iLy, Cb, 0)
                    if bc1[R] > bc0[R]:
                        eb += _bend_row(X, NU, ND, GU, GD, HM, trow, bc0, bc1, q, ny, nx, half,
                                        Lx, Ly, iLx, iLy, Cb, 1)
                        gcur = q & 3
                tcur = ZERO_SLOT
                if tilt and tc1[R] > tc0[R]:
                    et += _tilt_stage(X, TG, TGM, trg, tc0, tc1, q, ny, nx, half, rg, Lx, Ly,
                                      iLx, iLy)
                    tcur = q & 3
                o = (R + half) % 2
                sR = q & 3
                sU = (q + 1) & 3
                sD = (q - 1) & 3
                tl = tilt and tgrow[R] != 0
                for s in range(seg_ptr[R], seg_ptr[R + 1]):
                    P0 = segs[s, 0] + 1
                    P1 = segs[s, 1] + 1
                    kind = segs[s, 2]
                    if kind == SEG_LIQUID:
                        if tl:
                            el += _liquid_run_tilt(X, F, TG, sR, sU, sD, tcur, tprev, o, P0, P1,
                                                   kl, Lx, Ly, iLx, iLy)
                        else:
                            el += _liquid_run(X, F, TG, sR, sU, sD, o, P0, P1, kl, Lx, Ly, iLx,
                                              iLy)
                    elif kind == SEG_MIXED:
                        margs = (X, BT, GU, GD, TG, F, sR, sU, sD, R, gcur, gprev, tcur, tprev,
                                 o, P0, P1, ks, r0, kl, Lx, Ly, iLx, iLy)
                        if bend:
                            a1, a2 = (_mixed_run_bend_tilt(*margs) if tl
                                      else _mixed_run_bend(*margs))
                        else:
                            a1, a2 = (_mixed_run_flat_tilt(*margs) if tl
                                      else _mixed_run_flat(*margs))
                        es += a1
                        el += a2
                    else:
                        _zero_run(F, P0, P1)
                        if tl:  # particles with no bond can still carry tilted triangles
                            _tilt_gather(X, TG, F, sR, sU, sD, tcur, tprev, o, P0, P1, Lx, Ly,
                                         iLx, iLy)
                eg, hits = _gravity_row(X, F, gw[R * nx:(R + 1) * nx], kg, sR, nx, ic, ind,
                                        Lx, Ly, iLx, iLy)
                ac[A_GRAVITY] += eg
                if hits > 0:
                    _indenter_row(X, F, sR, nx, ic, Lx, Ly, iLx, iLy, ac)
                if _HAS_SITES:
                    _site_row(X, F, sR, nx, R * nx, sw, sp, se[c])
                _store_row(F, out, fbuf, add_fbuf and frow[R] != 0, nx, R)
                gprev = gcur
                tprev = tcur
        ebuf[c, E_STRETCH] = es
        ebuf[c, E_LIQUID] = el
        ebuf[c, E_BENDING] = eb
        ebuf[c, E_GRAVITY] = ac[A_GRAVITY]
        ebuf[c, E_INDENTER] = ac[A_INDENTER]
        ebuf[c, E_TILTED] = et
    # totals, summed over the chunks in order: energies, then the indenter's reaction
    for a in range(NE_SLOTS + 3):
        tot[a] = 0.0
    for c in range(nchunk):
        for a in range(NE_SLOTS):
            tot[a] += ebuf[c, a]
        tot[NE_SLOTS] += acc[c, A_RX]
        tot[NE_SLOTS + 1] += acc[c, A_RY]
        tot[NE_SLOTS + 2] += acc[c, A_RZ]


