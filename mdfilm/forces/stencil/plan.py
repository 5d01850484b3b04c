"""The NumPy side of the fused stencil: recognise the lattice, check the terms' topology against
it and build the :class:`StencilPlan` that :func:`~mdfilm.forces.stencil.kernels.fused_forces`
runs (once per set of terms; see :mod:`mdfilm.forces.stencil`)."""
from __future__ import annotations

import numpy as np

from .._kernels import SQRT3
from .kernels import (BT_LIQUID, BT_NONE, BT_STRETCH, E_BENDING, E_GRAVITY, E_INDENTER,
                      E_LIQUID, E_STRETCH, E_TILTED, N_ACC, N_PARAMS, NE_SLOTS, P_BEND_ON,
                      P_CB, P_CX, P_CY, P_CZ, P_IND_ON, P_K, P_KG, P_KL, P_KS, P_LX, P_LY,
                      P_R0, P_RADIUS, P_RHO_G, P_TILT_ON, PAD, RING, SEG_LIQUID, SEG_MIXED,
                      SEG_NONE, fused_forces)


# ---------------------------------------------------------------------------------------------
# recognising the lattice and building the plan (NumPy, once per set of terms)
def grid_shape(n: int, box) -> tuple[int, int] | None:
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
        self.fp = np.zeros(N_PARAMS)
        self.fp[P_LX], self.fp[P_LY] = self.box[0], self.box[1]
        self.fp[P_IND_ON] = 1.0 if indenter is not None else 0.0
        self.ebuf = np.zeros((nchunk, NE_SLOTS))
        self.acc = np.zeros((nchunk, N_ACC))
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
            fp[P_KS] = st.k
            fp[P_R0] = st.rest_length
        lq = self.liquid
        if lq is not None:
            fp[P_KL] = lq.k
        bd = self.bending
        if bd is not None:
            fp[P_CB] = bd.C
            fp[P_BEND_ON] = 1.0 if (bd.C != 0.0 and self.has_bend_rows) else 0.0
        gr = self.gravity
        if gr is not None:
            fp[P_KG] = gr.kg
        tt = self.tilted
        if tt is not None:
            fp[P_RHO_G] = tt.weight_density
            fp[P_TILT_ON] = 1.0 if self.has_tilt_rows else 0.0
        ind = self.indenter
        if ind is not None:
            fp[P_CX] = ind.cx
            fp[P_CY] = ind.cy
            fp[P_CZ] = ind.cz
            fp[P_RADIUS] = ind.radius
            fp[P_K] = ind.stiffness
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
    fused. Only terms of exactly these six classes are fused: Stretch, LiquidSprings,
    Bending, GravityLinear, Indenter, TiltedGravity (a subclass may have changed the
    physics)."""
    from ..bending import Bending
    from ..gravity_linear import GravityLinear
    from ..indenter import Indenter
    from ..liquid_springs import LiquidSprings
    from ..stretch import Stretch
    from ..tilted_gravity import TiltedGravity

    shape = grid_shape(n, box)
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
