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
* linear gravity and the indenter (per particle) and the sum of any other (scatter) term's
  per-chunk buffers, when the row's forces are written out.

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
blocks (:data:`MIXED_BLOCK`) so that no run falls into a long scalar remainder.

:func:`build_plan` recognises the lattice from ``N`` and the box (``nx = Lx``,
``ny = Ly / (sqrt3/2)``, lengths in ``a``) and checks every bond and hinge of the terms against
the stencil; anything it cannot represent (another topology, a bond listed twice or in two
terms, a hinge that is not a pair of lattice triangles, ...) is left to the terms' own scatter
kernels, which remain the reference implementation (and the virial path).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

SQRT3 = float(np.sqrt(3.0))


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


# ---------------------------------------------------------------------------------------------
# small helpers
@nb.njit(inline="always", cache=True)
def _mi(d, L, iL):
    return d - L * np.floor(d * iL + 0.5)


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
#: :data:`MIXED_BLOCK`.)
VSTEP = 8
PAD = VSTEP + 8


@nb.njit(inline="always", cache=True)
def _rounded(n):
    return ((n + VSTEP - 1) // VSTEP) * VSTEP


@nb.njit(inline="always", cache=True)
def _bounds(c, nchunk, n):
    return (c * n) // nchunk, ((c + 1) * n) // nchunk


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
    xr = X[0, sl, 1:]
    yr = X[1, sl, 1:]
    zr = X[2, sl, 1:]
    for C in range(nx):
        xr[C] = pr[C, 0]
        yr[C] = pr[C, 1]
        zr[C] = pr[C, 2]
    for a in range(3):
        X[a, sl, 0] = X[a, sl, nx]
        X[a, sl, nx + 1] = X[a, sl, 1]


# ---------------------------------------------------------------------------------------------
# triangle normals
@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _normals_row(X, NU, ND, R, Ru, t, o, P0, P1, Lx, Ly, iLx, iLy):
    b = P0 - 1
    rx = X[0, R, b:]
    ry = X[1, R, b:]
    rz = X[2, R, b:]
    ux = X[0, Ru, b + o:]
    uy = X[1, Ru, b + o:]
    uz = X[2, Ru, b + o:]
    nux = NU[0, t, P0:]
    nuy = NU[1, t, P0:]
    nuz = NU[2, t, P0:]
    imu = NU[3, t, P0:]
    ndx = ND[0, t, P0:]
    ndy = ND[1, t, P0:]
    ndz = ND[2, t, P0:]
    imd = ND[3, t, P0:]
    for k in range(_rounded(P1 - P0)):
        x0 = rx[k + 1]
        y0 = ry[k + 1]
        z0 = rz[k + 1]
        ex = _mi(rx[k + 2] - x0, Lx, iLx)
        ey = _mi(ry[k + 2] - y0, Ly, iLy)
        ez = rz[k + 2] - z0
        ax = _mi(ux[k + 1] - x0, Lx, iLx)  # NE
        ay = _mi(uy[k + 1] - y0, Ly, iLy)
        az = uz[k + 1] - z0
        bx = _mi(ux[k] - x0, Lx, iLx)      # NW
        by = _mi(uy[k] - y0, Ly, iLy)
        bz = uz[k] - z0
        # up = (p, E, NE): m = e x a
        mx = ey * az - ez * ay
        my = ez * ax - ex * az
        mz = ex * ay - ey * ax
        im = _rsqrt(mx * mx + my * my + mz * mz)
        nux[k] = mx * im
        nuy[k] = my * im
        nuz[k] = mz * im
        imu[k] = im
        # down = (p, NE, NW): m = a x b
        mx = ay * bz - az * by
        my = az * bx - ax * bz
        mz = ax * by - ay * bx
        im = _rsqrt(mx * mx + my * my + mz * mz)
        ndx[k] = mx * im
        ndy[k] = my * im
        ndz[k] = mz * im
        imd[k] = im


# ---------------------------------------------------------------------------------------------
# per-triangle gradient vectors G
@nb.njit(inline="always", cache=True)
def _hinge_term(on, n1x, n1y, n1z, qx, qy, qz):
    c = n1x * qx + n1y * qy + n1z * qz
    return ((qx - c * n1x) if on else 0.0, (qy - c * n1y) if on else 0.0,
            (qz - c * n1z) if on else 0.0, (1.0 - c) if on else 0.0)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _g_up_row(NU, ND, GU, HM, t, td, th, tg, o, P0, P1, Cb):
    """G of the up triangles of one row into ``GU[:, tg]``, from the normals of this row
    (``NU/ND[:, t]``) and of the row below (``ND[:, td]``) and the hinge bits ``HM[th]``.
    Neighbours of up(p): e0 down(SE) (row below, P+o), e1 down(E) (P+1), e2 down(p) (P).
    Returns the energy of those hinges (each hinge is seen from exactly one up triangle)."""
    b = P0 - 1
    nux = NU[0, t, P0:]
    nuy = NU[1, t, P0:]
    nuz = NU[2, t, P0:]
    imu = NU[3, t, P0:]
    ndx = ND[0, t, P0:]
    ndy = ND[1, t, P0:]
    ndz = ND[2, t, P0:]
    bdx = ND[0, td, b + o:]  # down normals of the row below: SE at P+o -> [k+1]
    bdy = ND[1, td, b + o:]
    bdz = ND[2, td, b + o:]
    hm = HM[th, P0:]
    gux = GU[0, tg, P0:]
    guy = GU[1, tg, P0:]
    guz = GU[2, tg, P0:]
    e = 0.0
    nv = P1 - P0
    for k in range(_rounded(nv)):
        m = hm[k]
        n1x = nux[k]
        n1y = nuy[k]
        n1z = nuz[k]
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
    nux = NU[0, t, b:]
    nuy = NU[1, t, b:]
    nuz = NU[2, t, b:]
    ndx = ND[0, t, P0:]
    ndy = ND[1, t, P0:]
    ndz = ND[2, t, P0:]
    imd = ND[3, t, P0:]
    aux = NU[0, tu, b + o:]  # up normals of the row above: NW at P+o-1 -> [k]
    auy = NU[1, tu, b + o:]
    auz = NU[2, tu, b + o:]
    hm = HM[th, P0:]
    gdx = GD[0, tg, P0:]
    gdy = GD[1, tg, P0:]
    gdz = GD[2, tg, P0:]
    for k in range(_rounded(P1 - P0)):
        m = hm[k]
        n1x = ndx[k]
        n1y = ndy[k]
        n1z = ndz[k]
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
    """Force on a vertex of a tilted-gravity triangle: ``-h (v_y, -v_x)`` in plane (``v`` the
    next vertex minus the previous one), ``-q`` in z."""
    return sx - h * vy, sy + h * vx, sz - q


@nb.njit(inline="always", cache=True)
def _liquid_body(X, F, TG, R, Ru, Rd, t0, t1, o, P0, P1, kl, Lx, Ly, iLx, iLy, tilt):
    """All six bonds liquid springs: ``f = kl sum_s d_s``, plus (``tilt``) the tilted-gravity
    forces of the six triangles (``TG[:, t0]`` this row's, ``TG[:, t1]`` the row below's:
    :func:`_tilt_row`); returns the energy of the bonds E, NE, NW (each bond once)."""
    b = P0 - 1
    rx = X[0, R, b:]
    ry = X[1, R, b:]
    rz = X[2, R, b:]
    ux = X[0, Ru, b + o:]
    uy = X[1, Ru, b + o:]
    uz = X[2, Ru, b + o:]
    dx = X[0, Rd, b + o:]
    dy = X[1, Rd, b + o:]
    dz = X[2, Rd, b + o:]
    hu = TG[0, t0, b:]
    qu = TG[1, t0, b:]
    hd = TG[2, t0, b:]
    qd = TG[3, t0, b:]
    hu1 = TG[0, t1, b + o:]
    qu1 = TG[1, t1, b + o:]
    hd1 = TG[2, t1, b + o:]
    qd1 = TG[3, t1, b + o:]
    fx = F[0, P0:]
    fy = F[1, P0:]
    fz = F[2, P0:]
    e = 0.0
    nv = P1 - P0
    for k in range(_rounded(nv)):
        xi = rx[k + 1]
        a0 = _mi(rx[k + 2] - xi, Lx, iLx)  # E
        a1 = _mi(ux[k + 1] - xi, Lx, iLx)  # NE
        a2 = _mi(ux[k] - xi, Lx, iLx)      # NW
        a3 = _mi(rx[k] - xi, Lx, iLx)      # W
        a4 = _mi(dx[k] - xi, Lx, iLx)      # SW
        a5 = _mi(dx[k + 1] - xi, Lx, iLx)  # SE
        yi = ry[k + 1]
        b0 = _mi(ry[k + 2] - yi, Ly, iLy)
        b1 = _mi(uy[k + 1] - yi, Ly, iLy)
        b2 = _mi(uy[k] - yi, Ly, iLy)
        b3 = _mi(ry[k] - yi, Ly, iLy)
        b4 = _mi(dy[k] - yi, Ly, iLy)
        b5 = _mi(dy[k + 1] - yi, Ly, iLy)
        zi = rz[k + 1]
        c0 = rz[k + 2] - zi
        c1 = uz[k + 1] - zi
        c2 = uz[k] - zi
        c3 = rz[k] - zi
        c4 = dz[k] - zi
        c5 = dz[k + 1] - zi
        sx = kl * (((a0 + a1) + (a2 + a3)) + (a4 + a5))
        sy = kl * (((b0 + b1) + (b2 + b3)) + (b4 + b5))
        sz = kl * (((c0 + c1) + (c2 + c3)) + (c4 + c5))
        if tilt:
            sx, sy, sz = _tilt_add(sx, sy, sz, a0 - a1, b0 - b1, hu[k + 1], qu[k + 1])
            sx, sy, sz = _tilt_add(sx, sy, sz, a1 - a2, b1 - b2, hd[k + 1], qd[k + 1])
            sx, sy, sz = _tilt_add(sx, sy, sz, a2 - a3, b2 - b3, hu[k], qu[k])
            sx, sy, sz = _tilt_add(sx, sy, sz, a3 - a4, b3 - b4, hd1[k], qd1[k])
            sx, sy, sz = _tilt_add(sx, sy, sz, a4 - a5, b4 - b5, hu1[k], qu1[k])
            sx, sy, sz = _tilt_add(sx, sy, sz, a5 - a0, b5 - b0, hd1[k + 1], qd1[k + 1])
        fx[k] = sx
        fy[k] = sy
        fz[k] = sz
        en = ((a0 * a0 + a1 * a1 + a2 * a2) + (b0 * b0 + b1 * b1 + b2 * b2)
              + (c0 * c0 + c1 * c1 + c2 * c2))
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
    from one end."""
    y = _rsqrt(r2)
    dr = r2 * y - r0
    cs = ks - ks * r0 * y  # ks (r - r0) / r
    coef = cs if t == 1 else (kl if t == 2 else 0.0)
    en = (0.5 * ks * dr * dr) if t == 1 else 0.0
    el = (0.5 * kl * r2) if t == 2 else 0.0
    return coef, en, el


@nb.njit(inline="always", cache=True)
def _cross_add(sx, sy, sz, ax, ay, az, gx, gy, gz):
    return sx + (ay * gz - az * gy), sy + (az * gx - ax * gz), sz + (ax * gy - ay * gx)


@nb.njit(inline="always", cache=True, fastmath=FASTMATH, error_model="numpy")
def _mixed_body(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0, kl,
                bend, tilt, Lx, Ly, iLx, iLy):
    """Any bond types per slot, bending from G (rows t0 = this row's triangles, t1 = the row
    below's) when ``bend``, tilted gravity from TG (rows s0, s1) when ``tilt``. Returns
    (stretch energy, liquid energy) of the bonds E, NE, NW."""
    b = P0 - 1
    rx = X[0, R, b:]
    ry = X[1, R, b:]
    rz = X[2, R, b:]
    ux = X[0, Ru, b + o:]
    uy = X[1, Ru, b + o:]
    uz = X[2, Ru, b + o:]
    dx = X[0, Rd, b + o:]
    dy = X[1, Rd, b + o:]
    dz = X[2, Rd, b + o:]
    btr = BT[Rb, P0:]
    # G of this row's triangles (up(p), down(p) at P -> [k+1], up(W) at P-1 -> [k]) and of
    # the row below's (down(SW), up(SW) at P+o-1 -> [k], down(SE) at P+o -> [k+1])
    gux = GU[0, t0, b:]
    guy = GU[1, t0, b:]
    guz = GU[2, t0, b:]
    gdx = GD[0, t0, b:]
    gdy = GD[1, t0, b:]
    gdz = GD[2, t0, b:]
    hux = GU[0, t1, b + o:]
    huy = GU[1, t1, b + o:]
    huz = GU[2, t1, b + o:]
    hdx = GD[0, t1, b + o:]
    hdy = GD[1, t1, b + o:]
    hdz = GD[2, t1, b + o:]
    thu = TG[0, s0, b:]
    tqu = TG[1, s0, b:]
    thd = TG[2, s0, b:]
    tqd = TG[3, s0, b:]
    thu1 = TG[0, s1, b + o:]
    tqu1 = TG[1, s1, b + o:]
    thd1 = TG[2, s1, b + o:]
    tqd1 = TG[3, s1, b + o:]
    fx = F[0, P0:]
    fy = F[1, P0:]
    fz = F[2, P0:]
    es = 0.0
    el = 0.0
    for k in range(P1 - P0):
        xi = rx[k + 1]
        yi = ry[k + 1]
        zi = rz[k + 1]
        # the six bond vectors d_s = r_s - r_p
        ex = _mi(rx[k + 2] - xi, Lx, iLx)
        ey = _mi(ry[k + 2] - yi, Ly, iLy)
        ez = rz[k + 2] - zi
        nex = _mi(ux[k + 1] - xi, Lx, iLx)
        ney = _mi(uy[k + 1] - yi, Ly, iLy)
        nez = uz[k + 1] - zi
        nwx = _mi(ux[k] - xi, Lx, iLx)
        nwy = _mi(uy[k] - yi, Ly, iLy)
        nwz = uz[k] - zi
        wx = _mi(rx[k] - xi, Lx, iLx)
        wy = _mi(ry[k] - yi, Ly, iLy)
        wz = rz[k] - zi
        swx = _mi(dx[k] - xi, Lx, iLx)
        swy = _mi(dy[k] - yi, Ly, iLy)
        swz = dz[k] - zi
        sex = _mi(dx[k + 1] - xi, Lx, iLx)
        sey = _mi(dy[k + 1] - yi, Ly, iLy)
        sez = dz[k + 1] - zi
        # bonds: f_p = sum_s coef_s d_s; slot s's type is bits 2s, 2s+1 of BT
        bt = np.int32(btr[k])
        c0, en0, eq0 = _bond_coef(bt & 3, ex * ex + ey * ey + ez * ez, ks, r0, kl)
        c1, en1, eq1 = _bond_coef((bt >> 2) & 3, nex * nex + ney * ney + nez * nez, ks, r0,
                                  kl)
        c2, en2, eq2 = _bond_coef((bt >> 4) & 3, nwx * nwx + nwy * nwy + nwz * nwz, ks, r0,
                                  kl)
        es += (en0 + en1) + en2
        el += (eq0 + eq1) + eq2
        c3, en, eq = _bond_coef((bt >> 6) & 3, wx * wx + wy * wy + wz * wz, ks, r0, kl)
        c4, en, eq = _bond_coef((bt >> 8) & 3, swx * swx + swy * swy + swz * swz, ks, r0, kl)
        c5, en, eq = _bond_coef((bt >> 10) & 3, sex * sex + sey * sey + sez * sez, ks, r0, kl)
        sfx = ((c0 * ex + c1 * nex) + (c2 * nwx + c3 * wx)) + (c4 * swx + c5 * sex)
        sfy = ((c0 * ey + c1 * ney) + (c2 * nwy + c3 * wy)) + (c4 * swy + c5 * sey)
        sfz = ((c0 * ez + c1 * nez) + (c2 * nwz + c3 * wz)) + (c4 * swz + c5 * sez)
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
            sfx, sfy, sfz = _tilt_add(sfx, sfy, sfz, ex - nex, ey - ney, thu[k + 1], tqu[k + 1])
            sfx, sfy, sfz = _tilt_add(sfx, sfy, sfz, nex - nwx, ney - nwy, thd[k + 1],
                                      tqd[k + 1])
            sfx, sfy, sfz = _tilt_add(sfx, sfy, sfz, nwx - wx, nwy - wy, thu[k], tqu[k])
            sfx, sfy, sfz = _tilt_add(sfx, sfy, sfz, wx - swx, wy - swy, thd1[k], tqd1[k])
            sfx, sfy, sfz = _tilt_add(sfx, sfy, sfz, swx - sex, swy - sey, thu1[k], tqu1[k])
            sfx, sfy, sfz = _tilt_add(sfx, sfy, sfz, sex - ex, sey - ey, thd1[k + 1],
                                      tqd1[k + 1])
        fx[k] = sfx
        fy[k] = sfy
        fz[k] = sfz
    return es, el


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _mixed_run_bend(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0, kl, Lx,
                    Ly, iLx, iLy):
    return _mixed_body(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0,
                       kl, True, False, Lx, Ly, iLx, iLy)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _mixed_run_flat(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0, kl, Lx,
                    Ly, iLx, iLy):
    return _mixed_body(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0,
                       kl, False, False, Lx, Ly, iLx, iLy)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _mixed_run_bend_tilt(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0, kl, Lx,
                         Ly, iLx, iLy):
    return _mixed_body(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0,
                       kl, True, True, Lx, Ly, iLx, iLy)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _mixed_run_flat_tilt(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0, kl, Lx,
                         Ly, iLx, iLy):
    return _mixed_body(X, BT, GU, GD, TG, F, R, Ru, Rd, Rb, t0, t1, s0, s1, o, P0, P1, ks, r0,
                       kl, False, True, Lx, Ly, iLx, iLy)


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _zero_run(F, P0, P1):
    for a in range(3):
        fa = F[a, P0:]
        for k in range(P1 - P0):
            fa[k] = 0.0


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _gravity_row(X, F, gwr, kg, R, nx, ic, ind, Lx, Ly, iLx, iLy):
    """``f_z -= w kg z`` over the row (w = membership count); returns (energy, number of
    particles inside the indenter's sphere)."""
    xr = X[0, R, 1:]
    yr = X[1, R, 1:]
    zr = X[2, R, 1:]
    fz = F[2, 1:]
    cx, cy, cz = ic[0], ic[1], ic[2]
    R2 = ic[3] * ic[3] if ind else -1.0
    e = 0.0
    hits = 0
    for C in range(nx):
        z = zr[C]
        w = kg * gwr[C]
        fz[C] -= w * z
        e += 0.5 * w * z * z
        dxx = _mi(xr[C] - cx, Lx, iLx)
        dyy = _mi(yr[C] - cy, Ly, iLy)
        dz = z - cz
        hits += 1 if dxx * dxx + dyy * dyy + dz * dz < R2 else 0
    return e, hits


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _indenter_row(X, F, R, nx, ic, Lx, Ly, iLx, iLy, acc):
    cx, cy, cz, rad, K = ic[0], ic[1], ic[2], ic[3], ic[4]
    R2 = rad * rad
    xr = X[0, R, 1:]
    yr = X[1, R, 1:]
    zr = X[2, R, 1:]
    fxr = F[0, 1:]
    fyr = F[1, 1:]
    fzr = F[2, 1:]
    for C in range(nx):
        dz = zr[C] - cz
        if dz * dz >= R2:
            continue
        dxx = _mi(xr[C] - cx, Lx, iLx)
        dyy = _mi(yr[C] - cy, Ly, iLy)
        r2 = dxx * dxx + dyy * dyy + dz * dz
        if r2 >= R2:
            continue
        r = np.sqrt(r2)
        pen = rad - r
        acc[1] += K * pen * pen * pen / 3.0
        s = K * pen * pen / r if r > 0.0 else 0.0
        fxr[C] += s * dxx
        fyr[C] += s * dyy
        fzr[C] += s * dz
        acc[2] -= s * dxx
        acc[3] -= s * dyy
        acc[4] -= s * dz


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _store_row(F, out, fbuf, add_fbuf, nx, R):
    """Row buffer (+ the scatter terms' chunk buffers) -> ``out`` rows (N, 3)."""
    base = R * nx
    orow = out[base:base + nx]
    fx = F[0, 1:]
    fy = F[1, 1:]
    fz = F[2, 1:]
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
    rx = X[0, sR, b:]
    ry = X[1, sR, b:]
    rz = X[2, sR, b:]
    ux = X[0, sRu, b + o:]
    uy = X[1, sRu, b + o:]
    uz = X[2, sRu, b + o:]
    mk = TGM[th, P0:]
    hu = TG[0, tg, P0:]
    qu = TG[1, tg, P0:]
    hd = TG[2, tg, P0:]
    qd = TG[3, tg, P0:]
    third = 1.0 / 3.0
    e = 0.0
    nv = P1 - P0
    for k in range(_rounded(nv)):
        m = mk[k]
        x0 = rx[k + 1]
        y0 = ry[k + 1]
        z0 = rz[k + 1]
        ex = _mi(rx[k + 2] - x0, Lx, iLx)
        ey = _mi(ry[k + 2] - y0, Ly, iLy)
        ax = _mi(ux[k + 1] - x0, Lx, iLx)
        ay = _mi(uy[k + 1] - y0, Ly, iLy)
        bx = _mi(ux[k] - x0, Lx, iLx)
        by = _mi(uy[k] - y0, Ly, iLy)
        zu = (z0 + rz[k + 2] + uz[k + 1]) * third
        zd = (z0 + uz[k + 1] + uz[k]) * third
        Au = 0.5 * (ex * ay - ey * ax)
        Ad = 0.5 * (ax * by - ay * bx)
        on_u = (m & 1) != 0
        on_d = (m & 2) != 0
        hu[k] = (0.25 * rg * zu * zu) if on_u else 0.0
        qu[k] = (third * rg * Au * zu) if on_u else 0.0
        hd[k] = (0.25 * rg * zd * zd) if on_d else 0.0
        qd[k] = (third * rg * Ad * zd) if on_d else 0.0
        eu = (0.5 * rg * Au * zu * zu) if on_u else 0.0
        ed = (0.5 * rg * Ad * zd * zd) if on_d else 0.0
        e += (eu + ed) if k < nv else 0.0
    return e


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy", **NOALIAS)
def _tilt_gather(X, TG, F, sR, sU, sD, t0, t1, o, P0, P1, Lx, Ly, iLx, iLy):
    """Add the tilted-gravity forces of each particle's six triangles to the row buffer
    (their h, q from :func:`_tilt_row`: ``TG[:, t0]`` this row's, ``TG[:, t1]`` the row
    below's), with the in-plane edge vectors from the minimum-imaged neighbours."""
    b = P0 - 1
    rx = X[0, sR, b:]
    ry = X[1, sR, b:]
    ux = X[0, sU, b + o:]
    uy = X[1, sU, b + o:]
    dx = X[0, sD, b + o:]
    dy = X[1, sD, b + o:]
    hu = TG[0, t0, b:]
    qu = TG[1, t0, b:]
    hd = TG[2, t0, b:]
    qd = TG[3, t0, b:]
    hu1 = TG[0, t1, b + o:]
    qu1 = TG[1, t1, b + o:]
    hd1 = TG[2, t1, b + o:]
    qd1 = TG[3, t1, b + o:]
    fx = F[0, P0:]
    fy = F[1, P0:]
    fz = F[2, P0:]
    for k in range(_rounded(P1 - P0)):
        xi = rx[k + 1]
        yi = ry[k + 1]
        ex = _mi(rx[k + 2] - xi, Lx, iLx)
        ey = _mi(ry[k + 2] - yi, Ly, iLy)
        nex = _mi(ux[k + 1] - xi, Lx, iLx)
        ney = _mi(uy[k + 1] - yi, Ly, iLy)
        nwx = _mi(ux[k] - xi, Lx, iLx)
        nwy = _mi(uy[k] - yi, Ly, iLy)
        wx = _mi(rx[k] - xi, Lx, iLx)
        wy = _mi(ry[k] - yi, Ly, iLy)
        swx = _mi(dx[k] - xi, Lx, iLx)
        swy = _mi(dy[k] - yi, Ly, iLy)
        sex = _mi(dx[k + 1] - xi, Lx, iLx)
        sey = _mi(dy[k + 1] - yi, Ly, iLy)
        sx = fx[k]
        sy = fy[k]
        sz = fz[k]
        # up(p) = (p, E, NE), down(p) = (p, NE, NW), up(W) = (W, p, NW),
        # down(SW) = (SW, p, W), up(SW) = (SW, SE, p), down(SE) = (SE, E, p)
        sx, sy, sz = _tilt_add(sx, sy, sz, ex - nex, ey - ney, hu[k + 1], qu[k + 1])
        sx, sy, sz = _tilt_add(sx, sy, sz, nex - nwx, ney - nwy, hd[k + 1], qd[k + 1])
        sx, sy, sz = _tilt_add(sx, sy, sz, nwx - wx, nwy - wy, hu[k], qu[k])
        sx, sy, sz = _tilt_add(sx, sy, sz, wx - swx, wy - swy, hd1[k], qd1[k])
        sx, sy, sz = _tilt_add(sx, sy, sz, swx - sex, swy - sey, hu1[k], qu1[k])
        sx, sy, sz = _tilt_add(sx, sy, sz, sex - ex, sey - ey, hd1[k + 1], qd1[k + 1])
        fx[k] = sx
        fy[k] = sy
        fz[k] = sz


@nb.njit(cache=True, error_model="numpy", **NOALIAS)
def _tilt_stage(X, TG, TGM, trg, tc0, tc1, q, ny, nx, half, rg, Lx, Ly, iLx, iLy):
    """:func:`_tilt_row` of the unwrapped row ``q`` into its ring slot, with the periodic
    ghosts (whole rows) or zeros outside its range; returns its energy (0 when the row has no
    triangle of the term)."""
    R = q % ny
    P0 = tc0[R]
    P1 = tc1[R]
    if P1 <= P0:
        return 0.0
    o = (R + half) % 2
    sl = q & 3
    e = _tilt_row(X, TG, TGM, sl, (q + 1) & 3, sl, trg[R], o, P0, P1, rg, Lx, Ly, iLx, iLy)
    if P1 - P0 == nx:
        _ghost_copy(TG, sl, nx)
    else:
        W = TG.shape[2]
        for k in range(4):
            for P in range(P0):
                TG[k, sl, P] = 0.0
            for P in range(P1, W):
                TG[k, sl, P] = 0.0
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
    R = q % ny
    P0 = bc0[R]
    P1 = bc1[R]
    if P1 <= P0:
        return 0.0
    o = (R + half) % 2
    sl = q & 3
    if what == 0:
        _normals_row(X, NU, ND, sl, (q + 1) & 3, sl, o, P0, P1, Lx, Ly, iLx, iLy)
        if P1 - P0 == nx:
            _ghost_copy(NU, sl, nx)
            _ghost_copy(ND, sl, nx)
        return 0.0
    th = trow[R]
    e = _g_up_row(NU, ND, GU, HM, sl, (q - 1) & 3, th, sl, o, P0, P1, Cb)
    _g_down_row(NU, ND, GD, HM, sl, (q + 1) & 3, th, sl, o, P0, P1, Cb)
    if P1 - P0 == nx:
        _ghost_copy(GU, sl, nx)
        _ghost_copy(GD, sl, nx)
    else:  # the slot held another row: zero what this row does not cover
        W = GU.shape[2]
        for k in range(3):
            for P in range(P0):
                GU[k, sl, P] = 0.0
                GD[k, sl, P] = 0.0
            for P in range(P1, W):
                GU[k, sl, P] = 0.0
                GD[k, sl, P] = 0.0
    return e


@nb.njit(parallel=True, cache=True, error_model="numpy")
def fused_forces(pos, out, BT, seg_ptr, segs, row_chunks, HM, trow, bc0, bc1, Xr, NUr, NDr,
                 GUr, GDr, TGM, trg, tc0, tc1, tgrow, TGr, Fbuf, fbuf, add_fbuf, frow, gw, fp,
                 ebuf, acc, tot, nx, ny):
    """All fused terms' forces into ``out`` (overwritten); per-chunk energies into ``ebuf``
    ``[nchunk, 6]`` (stretch, liquid, bending, gravity, indenter, tilted gravity) and the
    indenter's reaction into ``acc[nchunk, 2:5]``; their sums over the chunks into
    ``tot[9]`` (the six energies, then the reaction).

    ``fp`` = [Lx, Ly, ks, r0, kl, Cb, kg, ind_on, cx, cy, cz, radius, K, bend_on, rho_g,
    tilt_on]. When
    ``add_fbuf``, the scatter terms' chunk buffers ``fbuf`` are added on the rows ``R`` with
    ``frow[R] != 0`` (the rows those terms can touch).
    """
    Lx = fp[0]
    Ly = fp[1]
    iLx = 1.0 / Lx
    iLy = 1.0 / Ly
    ks = fp[2]
    r0 = fp[3]
    kl = fp[4]
    Cb = fp[5]
    kg = fp[6]
    ind = fp[7] != 0.0
    bend = fp[13] != 0.0
    rg = fp[14]
    tilt = fp[15] != 0.0
    ic = fp[8:13]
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
        for a in range(5):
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
                        if bend and tl:
                            a1, a2 = _mixed_run_bend_tilt(X, BT, GU, GD, TG, F, sR, sU, sD, R,
                                                          gcur, gprev, tcur, tprev, o, P0, P1,
                                                          ks, r0, kl, Lx, Ly, iLx, iLy)
                        elif bend:
                            a1, a2 = _mixed_run_bend(X, BT, GU, GD, TG, F, sR, sU, sD, R, gcur,
                                                     gprev, 0, 0, o, P0, P1, ks, r0, kl, Lx,
                                                     Ly, iLx, iLy)
                        elif tl:
                            a1, a2 = _mixed_run_flat_tilt(X, BT, GU, GD, TG, F, sR, sU, sD, R,
                                                          gcur, gprev, tcur, tprev, o, P0, P1,
                                                          ks, r0, kl, Lx, Ly, iLx, iLy)
                        else:
                            a1, a2 = _mixed_run_flat(X, BT, GU, GD, TG, F, sR, sU, sD, R, gcur,
                                                     gprev, 0, 0, o, P0, P1, ks, r0, kl, Lx,
                                                     Ly, iLx, iLy)
                        es += a1
                        el += a2
                    else:
                        _zero_run(F, P0, P1)
                        if tl:  # particles with no bond can still carry tilted triangles
                            _tilt_gather(X, TG, F, sR, sU, sD, tcur, tprev, o, P0, P1, Lx, Ly,
                                         iLx, iLy)
                eg, hits = _gravity_row(X, F, gw[R * nx:(R + 1) * nx], kg, sR, nx, ic, ind,
                                        Lx, Ly, iLx, iLy)
                ac[0] += eg
                if hits > 0:
                    _indenter_row(X, F, sR, nx, ic, Lx, Ly, iLx, iLy, ac)
                _store_row(F, out, fbuf, add_fbuf and frow[R] != 0, nx, R)
                gprev = gcur
                tprev = tcur
        ebuf[c, E_STRETCH] = es
        ebuf[c, E_LIQUID] = el
        ebuf[c, E_BENDING] = eb
        ebuf[c, E_GRAVITY] = ac[0]
        ebuf[c, E_INDENTER] = ac[1]
        ebuf[c, E_TILTED] = et
    # totals, summed over the chunks in order: energies, then the indenter's reaction
    for a in range(NE_SLOTS + 3):
        tot[a] = 0.0
    for c in range(nchunk):
        for a in range(NE_SLOTS):
            tot[a] += ebuf[c, a]
        tot[NE_SLOTS] += acc[c, 2]
        tot[NE_SLOTS + 1] += acc[c, 3]
        tot[NE_SLOTS + 2] += acc[c, 4]


# ---------------------------------------------------------------------------------------------
# recognising the lattice and building the plan (NumPy, once per set of terms)
def lattice_shape(n: int, box) -> tuple[int, int] | None:
    """(nx, ny) of a :func:`mdfilm.lattice.build_lattice` lattice with ``n`` particles in
    ``box`` (lengths in ``a``), or None."""
    nx = int(round(float(box[0])))
    if nx < 4 or abs(nx - float(box[0])) > 1e-9 * nx or n % nx:
        return None
    ny = n // nx
    if ny < 4 or ny % 2 or abs(ny * SQRT3 / 2.0 - float(box[1])) > 1e-9 * ny:
        return None
    return nx, ny


def neighbour_table(nx: int, ny: int) -> np.ndarray:
    """(N, 6) indices of the six neighbours in slot order E, NE, NW, W, SW, SE."""
    R, C = np.divmod(np.arange(nx * ny), nx)
    o = (R + ny // 2) % 2

    def idx(r, c):
        return (r % ny) * nx + (c % nx)

    return np.stack([idx(R, C + 1), idx(R + 1, C + o), idx(R + 1, C + o - 1),
                     idx(R, C - 1), idx(R - 1, C + o - 1), idx(R - 1, C + o)], 1)


def _slots_of_bonds(nbr: np.ndarray, bonds: np.ndarray):
    """Slot of j among i's neighbours for each bond (i, j), or None if some bond is not a
    lattice bond."""
    if len(bonds) == 0:
        return np.zeros(0, np.int64)
    i, j = bonds[:, 0], bonds[:, 1]
    n = len(nbr)
    if i.min() < 0 or j.min() < 0 or i.max() >= n or j.max() >= n:
        return None
    hit = nbr[i] == j[:, None]
    if not hit.any(axis=1).all():
        return None
    return hit.argmax(axis=1)


def _triangle_of(nbr: np.ndarray, a, b, c):
    """(particle q, 0 for up(q) / 1 for down(q)) of the CCW triangle (a, b, c) given in any
    cyclic rotation, or None."""
    q = np.full(len(a), -1, np.int64)
    kind = np.full(len(a), -1, np.int64)
    for (u, v, w) in ((a, b, c), (b, c, a), (c, a, b)):
        up = (nbr[u, 0] == v) & (nbr[u, 1] == w)
        dn = (nbr[u, 1] == v) & (nbr[u, 2] == w)
        q = np.where(up & (q < 0), u, q)
        kind = np.where(up & (kind < 0), 0, kind)
        q = np.where(dn & (q < 0), u, q)
        kind = np.where(dn & (kind < 0), 1, kind)
    if (q < 0).any():
        return None
    return q, kind


class StencilPlan:
    """Everything :func:`fused_forces` needs for one set of fused terms (see :func:`build_plan`).

    Attributes
    ----------
    terms : dict
        ``name -> term`` of the fused terms.
    bytes : int
        Memory held by the plan's arrays.
    """

    def __init__(self, n, nx, ny, box, nchunk, stretch=None, liquid=None, bending=None,
                 gravity=None, indenter=None, tilted=None, btype=None, hmask=None, tmask=None):
        self.n, self.nx, self.ny, self.nchunk = n, nx, ny, nchunk
        self.box = np.asarray(box, dtype=np.float64).copy()
        self.stretch, self.liquid, self.bending = stretch, liquid, bending
        self.gravity, self.indenter, self.tilted = gravity, indenter, tilted
        self.terms = {t.name: t for t in (stretch, liquid, bending, gravity, indenter, tilted)
                      if t is not None}
        # identity of the topology arrays this plan was built from (rebuilt if replaced)
        self._keys = [(t, attr, id(getattr(t, attr))) for t in self.terms.values()
                      for attr in ("bonds", "hinges", "members", "triangles")
                      if hasattr(t, attr)]
        W = nx + 2 + PAD  # ghost columns 0 and nx + 1, then the padding of the rounded loops
        self.W = W
        # bond types per slot packed two bits a slot (slot s: bits 2s, 2s+1), padded like the
        # position rows: BT[R, C + 1]
        self.BT = np.zeros((ny, W), np.uint16)
        if btype is not None:
            packed = np.zeros(n, np.uint16)
            for sl in range(6):
                packed |= (btype[:, sl].astype(np.uint16) << np.uint16(2 * sl))
            self.BT[:, 1:nx + 1] = packed.reshape(ny, nx)
        # which particles touch an active triangle
        touch = np.zeros(n, bool)
        tri_rows = np.zeros(0, np.int64)
        if hmask is not None:
            hm = hmask.reshape(ny, nx)
            upa = (hm & 7) != 0
            dna = (hm & 56) != 0
            nbr = neighbour_table(nx, ny)
            q = np.arange(n)
            upq = q[upa.ravel()]
            dnq = q[dna.ravel()]
            touch[upq] = True
            touch[nbr[upq, 0]] = True
            touch[nbr[upq, 1]] = True
            touch[dnq] = True
            touch[nbr[dnq, 1]] = True
            touch[nbr[dnq, 2]] = True
            tri_rows = np.flatnonzero((hm != 0).any(axis=1))
        # hinge bits of the rows with active triangles (+ a zero row for the others) and the
        # padded column range [bc0, bc1) of their active triangles (the whole row when the
        # range reaches a periodic edge, so that the ghost columns are right)
        self.trow = np.full(ny, len(tri_rows), np.int64)
        self.trow[tri_rows] = np.arange(len(tri_rows))
        self.HM = np.zeros((len(tri_rows) + 1, W), np.uint8)
        self.bc0 = np.zeros(ny, np.int64)
        self.bc1 = np.zeros(ny, np.int64)
        bcols = np.zeros(ny)
        if hmask is not None:
            hm = hmask.reshape(ny, nx)
            for R in tri_rows.tolist():
                self.HM[self.trow[R], 1:nx + 1] = hm[R]
                cols = np.flatnonzero(hm[R] != 0)
                lo, hi = int(cols.min()), int(cols.max()) + 1
                if lo == 0 or hi == nx:
                    lo, hi = 0, nx
                self.bc0[R], self.bc1[R] = lo + 1, hi + 1
                bcols[R] = hi - lo
        self.has_bend_rows = len(tri_rows) > 0
        # private ring buffers per chunk: positions, normals (+ 1/|m|), G (+ a zero slot)
        self.Xr = np.zeros((nchunk, 3, RING, W))
        nb_ = RING if self.has_bend_rows else 1
        self.NUr = np.zeros((nchunk, 4, nb_, W))
        self.NDr = np.zeros((nchunk, 4, nb_, W))
        self.GUr = np.zeros((nchunk, 3, RING + 1, W))
        self.GDr = np.zeros((nchunk, 3, RING + 1, W))
        # tilted gravity: the triangles of the term (bit 1 up, bit 2 down) of each row that has
        # any, their padded column range, the rows whose particles touch one (this row's or
        # the row below's triangles), and per-chunk rings of (h, q) per up/down triangle
        tg_rows = np.zeros(0, np.int64)
        self.tgrow = np.zeros(ny, np.uint8)
        self.tc0 = np.zeros(ny, np.int64)
        self.tc1 = np.zeros(ny, np.int64)
        tcols = np.zeros(ny)
        if tmask is not None:
            tm = tmask.reshape(ny, nx)
            tg_rows = np.flatnonzero((tm != 0).any(axis=1))
        self.trg = np.full(ny, len(tg_rows), np.int64)
        self.trg[tg_rows] = np.arange(len(tg_rows))
        self.TGM = np.zeros((len(tg_rows) + 1, W), np.uint8)
        if tmask is not None:
            for R in tg_rows.tolist():
                self.TGM[self.trg[R], 1:nx + 1] = tm[R]
                cols = np.flatnonzero(tm[R] != 0)
                lo, hi = int(cols.min()), int(cols.max()) + 1
                if lo == 0 or hi == nx:
                    lo, hi = 0, nx
                self.tc0[R], self.tc1[R] = lo + 1, hi + 1
                tcols[R] = hi - lo
                self.tgrow[R] = 1
                self.tgrow[(R + 1) % ny] = 1
        self.has_tilt_rows = len(tg_rows) > 0
        self.TGr = np.zeros((nchunk, 4, RING + 1 if self.has_tilt_rows else 1, W))
        # row segments: runs of one kind
        bt = btype if btype is not None else np.zeros((n, 6), np.int8)
        liquid_all = (bt == BT_LIQUID).all(axis=1) & ~touch
        none_all = (bt == BT_NONE).all(axis=1) & ~touch
        kind = np.where(liquid_all, SEG_LIQUID, np.where(none_all, SEG_NONE, SEG_MIXED))
        kind = kind.reshape(ny, nx).copy()
        for R in range(ny):
            _widen_mixed_runs(kind[R], MIXED_BLOCK)
        segs, ptr, cost = [], [0], np.zeros(ny)
        weight = {SEG_NONE: 0.2, SEG_LIQUID: 1.0, SEG_MIXED: 4.0}
        for R in range(ny):
            k = kind[R]
            cut = np.flatnonzero(np.diff(k)) + 1
            starts = np.concatenate([[0], cut])
            ends = np.concatenate([cut, [nx]])
            for s0, s1 in zip(starts.tolist(), ends.tolist()):
                segs.append((s0, s1, int(k[s0])))
                cost[R] += weight[int(k[s0])] * (s1 - s0)
            # transposes, gravity, indenter; bending; tilted gravity
            cost[R] += 1.5 * nx + 5.0 * bcols[R] + 0.5 * tcols[R] + 1.5 * nx * self.tgrow[R]
            ptr.append(len(segs))
        self.segs = np.array(segs, np.int64).reshape(-1, 3)
        self.seg_ptr = np.array(ptr, np.int64)
        self.row_chunks = _balanced_chunks(cost, nchunk)
        self.Fbuf = np.zeros((nchunk, 3, W))
        # gravity weights (how many times each particle is a member)
        self.gw = np.zeros(n, np.uint8)
        if gravity is not None:
            cnt = np.bincount(np.asarray(gravity.members, np.int64), minlength=n)
            self.gw[:] = cnt
        self.fp = np.zeros(16)
        self.fp[0], self.fp[1] = self.box[0], self.box[1]
        self.fp[7] = 1.0 if indenter is not None else 0.0
        self.ebuf = np.zeros((nchunk, NE_SLOTS))
        self.acc = np.zeros((nchunk, 16))  # 5 used; a 128-byte row per chunk: no false sharing
        self.tot = np.zeros(NE_SLOTS + 3)
        self._all_rows = np.ones(ny, np.uint8)
        self._slots = [(t.name, slot) for t, slot in
                       ((stretch, E_STRETCH), (liquid, E_LIQUID), (bending, E_BENDING),
                        (gravity, E_GRAVITY), (indenter, E_INDENTER), (tilted, E_TILTED))
                       if t is not None]
        self.bytes = sum(a.nbytes for a in vars(self).values() if isinstance(a, np.ndarray))

    def stale(self) -> bool:
        """Whether a term's topology array was replaced since the plan was built."""
        for t, attr, k in self._keys:
            if id(getattr(t, attr)) != k:
                return True
        return False

    def run(self, pos, out, fbuf=None, energies=None, frow=None):
        """Fused forces into ``out``; returns ``{name: energy}`` of the fused terms (written
        into ``energies`` when given) and sets the indenter's reaction. ``fbuf``
        (nchunk', N, 3): other terms' chunk buffers, added on the rows where ``frow``
        (uint8 per row, default all) is nonzero."""
        fp = self.fp
        st = self.stretch
        if st is not None:
            fp[2] = st.k
            fp[3] = st.rest_length
        lq = self.liquid
        if lq is not None:
            fp[4] = lq.k
        bd = self.bending
        if bd is not None:
            C = bd.C
            fp[5] = C
            fp[13] = 1.0 if (C != 0.0 and self.has_bend_rows) else 0.0
        gr = self.gravity
        if gr is not None:
            fp[6] = gr.kg
        tt = self.tilted
        if tt is not None:
            fp[14] = tt.weight_density
            fp[15] = 1.0 if self.has_tilt_rows else 0.0
        ind = self.indenter
        if ind is not None:
            fp[8] = ind.cx
            fp[9] = ind.cy
            fp[10] = ind.cz
            fp[11] = ind.radius
            fp[12] = ind.stiffness
        add = fbuf is not None
        fused_forces(pos, out, self.BT, self.seg_ptr, self.segs, self.row_chunks, self.HM,
                     self.trow, self.bc0, self.bc1, self.Xr, self.NUr, self.NDr, self.GUr,
                     self.GDr, self.TGM, self.trg, self.tc0, self.tc1, self.tgrow, self.TGr,
                     self.Fbuf, fbuf if add else _DUMMY_FBUF, add,
                     self._all_rows if frow is None else frow, self.gw, fp, self.ebuf,
                     self.acc, self.tot, self.nx, self.ny)
        tot = self.tot.tolist()
        res = {} if energies is None else energies
        for name, slot in self._slots:
            res[name] = tot[slot]
        if ind is not None:
            ind.reaction = np.array(tot[NE_SLOTS:NE_SLOTS + 3])
        return res


_DUMMY_FBUF = np.zeros((1, 1, 3))


#: The mixed kernel runs vectorised in blocks of 16 columns (8 doubles, unrolled twice) and
#: its scalar remainder costs ~30 ns a column, against ~10 ns vectorised for any particle
#: (it is the general kernel: exact for liquid or bond-less columns too). So each row's mixed
#: runs are widened to a multiple of MIXED_BLOCK columns by taking in their neighbours.
MIXED_BLOCK = 16


def _widen_mixed_runs(k: np.ndarray, block: int) -> None:
    """Widen the SEG_MIXED runs of one row's kinds ``k`` (in place) to multiples of
    ``block`` columns (or the whole row), growing right then left."""
    nx = len(k)
    for _ in range(4):  # widening can merge runs; a few passes settle it
        m = k == SEG_MIXED
        if not m.any() or m.all():
            return
        d = np.diff(np.concatenate([[0], m.view(np.int8), [0]]))
        starts = np.flatnonzero(d == 1)
        ends = np.flatnonzero(d == -1)
        changed = False
        for a, b in zip(starts.tolist(), ends.tolist()):
            want = -(-(b - a) // block) * block
            if want >= nx:
                k[:] = SEG_MIXED
                return
            if want > b - a:
                b2 = min(nx, a + want)
                a2 = max(0, b2 - want)
                k[a2:b2] = SEG_MIXED
                changed = True
        if not changed:
            return


def _balanced_chunks(cost, nchunk: int) -> np.ndarray:
    """Boundaries ``b[0..nchunk]`` splitting ``len(cost)`` items into contiguous chunks of
    nearly equal total cost (deterministic)."""
    cost = np.asarray(cost, dtype=np.float64)
    n = len(cost)
    b = np.zeros(nchunk + 1, np.int64)
    b[-1] = n
    if n == 0:
        return b
    cum = np.concatenate([[0.0], np.cumsum(cost)])
    total = cum[-1]
    for c in range(1, nchunk):
        b[c] = int(np.searchsorted(cum, total * c / nchunk))
    b = np.maximum.accumulate(np.clip(b, 0, n))
    return b


def build_plan(terms, n: int, box, nchunk: int):
    """(plan, fused terms) for the lattice terms of ``terms``, or (None, []) if none can be
    fused. Only terms of exactly these classes are fused: Stretch, LiquidSprings, Bending,
    GravityLinear, Indenter (a subclass may have changed the physics)."""
    from .bending import Bending
    from .gravity_linear import GravityLinear
    from .indenter import Indenter
    from .liquid_springs import LiquidSprings
    from .stretch import Stretch
    from .tilted_gravity import TiltedGravity

    shape = lattice_shape(n, box)
    if shape is None:
        return None, []
    nx, ny = shape
    by = {}
    for t in terms:
        if type(t) in (Stretch, LiquidSprings, Bending, GravityLinear, Indenter, TiltedGravity):
            by[type(t)] = t
    if not by:
        return None, []
    nbr = neighbour_table(nx, ny)
    btype = np.zeros((n, 6), np.int8)
    used = []
    for cls, code in ((Stretch, BT_STRETCH), (LiquidSprings, BT_LIQUID)):
        t = by.get(cls)
        if t is None:
            continue
        b = np.asarray(t.bonds, np.int64).reshape(-1, 2)
        slots = _slots_of_bonds(nbr, b)
        if slots is None:
            continue
        i, j = b[:, 0], b[:, 1]
        back = (slots + 3) % 6
        # a bond listed twice, or already taken by the other bond term: not representable
        if (btype[i, slots] != 0).any():
            continue
        pair = np.minimum(i * 6 + slots, j * 6 + back)  # the bond, whichever way listed
        if len(np.unique(pair)) != len(pair):
            continue
        btype[i, slots] = code
        btype[j, back] = code
        used.append(t)
    hmask = None
    bt = by.get(Bending)
    if bt is not None:
        h = np.asarray(bt.hinges, np.int64).reshape(-1, 4)
        ok = True
        hmask = np.zeros(n, np.uint8)
        if len(h):
            if h.min() < 0 or h.max() >= n:
                ok = False
            else:
                ta = _triangle_of(nbr, h[:, 0], h[:, 1], h[:, 2])
                tb = _triangle_of(nbr, h[:, 3], h[:, 2], h[:, 1])
                ok = ta is not None and tb is not None
            if ok:
                (qa, ka), (qb, kb) = ta, tb
                # order each hinge as (up triangle u, down triangle d)
                qu = np.where(ka == 0, qa, qb)
                qd = np.where(ka == 0, qb, qa)
                if not (ka != kb).all():
                    ok = False
                else:
                    # which edge of up(qu) is shared with down(qd)
                    se = nbr[qu, 5]
                    e_ = nbr[qu, 0]
                    e0 = qd == se
                    e1 = qd == e_
                    e2 = qd == qu
                    if not (e0 | e1 | e2).all():
                        ok = False
                    else:
                        ebit = np.where(e0, 1, np.where(e1, 2, 4)).astype(np.uint8)
                        # the down triangle's edge: e0 -> f1 (up(NW(SE)) = up(qu)),
                        # e1 -> f2 (up(W(E))), e2 -> f0 (up(qd))
                        fbit = np.where(e0, 16, np.where(e1, 32, 8)).astype(np.uint8)
                        key_u = qu * 8 + np.log2(ebit).astype(np.int64)
                        if len(np.unique(key_u)) != len(key_u):
                            ok = False  # a hinge listed twice
                        else:
                            np.bitwise_or.at(hmask, qu, ebit)
                            np.bitwise_or.at(hmask, qd, fbit)
        if ok:
            used.append(bt)
        else:
            hmask = None
    gt = by.get(GravityLinear)
    if gt is not None:
        m = np.asarray(gt.members, np.int64)
        if len(m) == 0 or (m.min() >= 0 and m.max() < n and
                           np.bincount(m, minlength=n).max() <= 255):
            used.append(gt)
        else:
            gt = None
    it = by.get(Indenter)
    if it is not None:
        used.append(it)
    tmask = None
    tg = by.get(TiltedGravity)
    if tg is not None:
        tri = np.asarray(tg.triangles, np.int64).reshape(-1, 3)
        tmask = np.zeros(n, np.uint8)
        ok = True
        if len(tri):
            if tri.min() < 0 or tri.max() >= n:
                ok = False
            else:
                found = _triangle_of(nbr, tri[:, 0], tri[:, 1], tri[:, 2])
                if found is None:
                    ok = False  # not lattice triangles, or clockwise (negative area)
                else:
                    q, kind = found
                    key = q * 2 + kind
                    if len(np.unique(key)) != len(key):
                        ok = False  # a triangle listed twice
                    else:
                        np.bitwise_or.at(tmask, q, (1 << kind).astype(np.uint8))
        if ok:
            used.append(tg)
        else:
            tmask = None
    if not used:
        return None, []
    kw = {}
    for t in used:
        kw[{Stretch: "stretch", LiquidSprings: "liquid", Bending: "bending",
            GravityLinear: "gravity", Indenter: "indenter", TiltedGravity: "tilted"}[type(t)]] = t
    plan = StencilPlan(n, nx, ny, box, nchunk, btype=btype, hmask=hmask, tmask=tmask, **kw)
    return plan, used
