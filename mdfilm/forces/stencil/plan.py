"""The NumPy side of the fused stencil: recognise the lattice, check the terms' topology against
it and build the :class:`StencilPlan` that :func:`~mdfilm.forces.stencil.kernels.fused_forces`
runs (once per set of terms; see :mod:`mdfilm.forces.stencil`)."""
from __future__ import annotations

import numpy as np

from .._kernels import SQRT3
from .kernels import (BT_LIQUID, BT_NONE, BT_STRETCH, KINDS, N_ACC, N_PARAMS, NE_SLOTS,
                      P_BEND_ON, P_CB, P_IND_ON, P_LX, P_LY, P_TILT_ON, PAD, RING, SEG_LIQUID,
                      SEG_MIXED, SEG_NONE, SITE, fused_with_sites)

#: the bond passes, in the order they claim lattice bonds (a bond listed by both: the first)
BOND_KINDS = (("spring", BT_STRETCH), ("zero_spring", BT_LIQUID))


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


def _packed_bond_types(btype, n, nx, ny, W) -> np.ndarray:
    """Bond types per slot packed two bits a slot (slot s: bits 2s, 2s+1), padded like the
    position rows: ``BT[R, C + 1]``."""
    BT = np.zeros((ny, W), np.uint16)
    if btype is not None:
        packed = np.zeros(n, np.uint16)
        for sl in range(6):
            packed |= (btype[:, sl].astype(np.uint16) << np.uint16(2 * sl))
        BT[:, 1:nx + 1] = packed.reshape(ny, nx)
    return BT


def _row_table(mask, nx, ny, W):
    """For a per-particle bit mask ``(ny, nx)`` (or None): (row -> its index in the table,
    the table of the rows that have bits (+ a zero row for the others), the padded column
    range ``[c0, c1)`` of each row's bits (the whole row when the range reaches a periodic
    edge, so that the ghost columns are right), the columns per row, the rows)."""
    rows = np.zeros(0, np.int64) if mask is None else np.flatnonzero((mask != 0).any(axis=1))
    index = np.full(ny, len(rows), np.int64)
    index[rows] = np.arange(len(rows))
    table = np.zeros((len(rows) + 1, W), np.uint8)
    c0 = np.zeros(ny, np.int64)
    c1 = np.zeros(ny, np.int64)
    ncols = np.zeros(ny)
    for R in rows.tolist():
        table[index[R], 1:nx + 1] = mask[R]
        cols = np.flatnonzero(mask[R] != 0)
        lo, hi = int(cols.min()), int(cols.max()) + 1
        if lo == 0 or hi == nx:
            lo, hi = 0, nx
        c0[R], c1[R] = lo + 1, hi + 1
        ncols[R] = hi - lo
    return index, table, c0, c1, ncols, rows


class StencilPlan:
    """Everything :func:`fused_forces` needs for one set of fused terms (see :func:`build_plan`).

    Attributes
    ----------
    terms : dict
        ``name -> term`` of the fused terms.
    bytes : int
        Memory held by the plan's arrays.
    """

    def __init__(self, n, nx, ny, box, nchunk, by=None, sites=(), btype=None, hmask=None,
                 tmask=None):
        """``by``: ``kind -> term`` of the fused terms of the :data:`KINDS` passes; ``sites``:
        the fused site terms; ``btype``/``hmask``/``tmask``: the bond types, hinge bits and
        triangle bits of the bond, hinge and tilted-triangle terms (:func:`build_plan`)."""
        by = dict(by or {})
        self.n, self.nx, self.ny, self.nchunk = n, nx, ny, nchunk
        self.box = np.asarray(box, dtype=np.float64).copy()
        self.by = by
        self.sites = list(sites)
        fused = list(by.values()) + self.sites
        self.terms = {t.name: t for t in fused}
        # identity of the topology arrays this plan was built from (rebuilt if replaced)
        self._keys = [(t, _slot(t).topology, id(_topology(t))) for t in fused
                      if _slot(t).topology is not None]
        W = nx + 2 + PAD  # ghost columns 0 and nx + 1, then the padding of the rounded loops
        self.W = W
        self.BT = _packed_bond_types(btype, n, nx, ny, W)
        touch, bcols = self._bending_rows(hmask)
        tcols = self._tilt_rows(tmask)
        # private ring buffers per chunk: positions, normals (+ 1/|m|), G (+ a zero slot),
        # tilted gravity's (h, q) per up/down triangle, the row's forces
        self.Xr = np.zeros((nchunk, 3, RING, W))
        nb_ = RING if self.has_bend_rows else 1
        self.NUr = np.zeros((nchunk, 4, nb_, W))
        self.NDr = np.zeros((nchunk, 4, nb_, W))
        self.GUr = np.zeros((nchunk, 3, RING + 1, W))
        self.GDr = np.zeros((nchunk, 3, RING + 1, W))
        self.TGr = np.zeros((nchunk, 4, RING + 1 if self.has_tilt_rows else 1, W))
        self.Fbuf = np.zeros((nchunk, 3, W))
        self._segments(btype, touch, bcols, tcols)
        # the height springs' weights (how many times each particle is a member)
        self.gw = np.zeros(n, np.uint8)
        if "height_spring" in by:
            self.gw[:] = _weights(by["height_spring"], n)
        self.fp = np.zeros(N_PARAMS)
        self.fp[P_LX], self.fp[P_LY] = self.box[0], self.box[1]
        self.fp[P_IND_ON] = 1.0 if "sphere" in by else 0.0
        self.ebuf = np.zeros((nchunk, NE_SLOTS))
        self.acc = np.zeros((nchunk, N_ACC))
        self.tot = np.zeros(NE_SLOTS + 3)
        self._all_rows = np.ones(ny, np.uint8)
        # (term, its attribute names, the parameter-record slots they go to), (name, energy
        # slot) of each fused term of the KINDS passes
        self._writes = [(t, _slot(t).params, KINDS[k][0]) for k, t in by.items()]
        self._slots = [(t.name, KINDS[k][1]) for k, t in by.items()]
        # the site terms: weights (N per term), parameter vectors, per-chunk energies (without
        # site terms one-element placeholders: the driver does not read them)
        ns = max(len(self.sites), 1)
        self.sw = np.zeros((len(self.sites), n) if self.sites else (1, 1))
        for s, t in enumerate(self.sites):
            self.sw[s] = _weights(t, n)
        self.sp = np.zeros((ns, max([len(_slot(t).params) for t in self.sites] + [1])))
        self.se = np.zeros((nchunk, ns))
        self._kernel = fused_with_sites(tuple(_slot(t).site for t in self.sites))
        self.bytes = sum(a.nbytes for a in vars(self).values() if isinstance(a, np.ndarray))

    def _bending_rows(self, hmask):
        """Hinge bits of the rows with active triangles (+ a zero row for the others), their
        padded column ranges ``[bc0, bc1)``; returns (which particles touch an active
        triangle, active columns per row)."""
        n, nx, ny = self.n, self.nx, self.ny
        touch = np.zeros(n, bool)
        hm = None if hmask is None else hmask.reshape(ny, nx)
        if hm is not None:
            nbr = neighbour_table(nx, ny)
            q = np.arange(n)
            upq = q[((hm & 7) != 0).ravel()]
            dnq = q[((hm & 56) != 0).ravel()]
            for part in (upq, nbr[upq, 0], nbr[upq, 1], dnq, nbr[dnq, 1], nbr[dnq, 2]):
                touch[part] = True
        self.trow, self.HM, self.bc0, self.bc1, bcols, rows = _row_table(hm, nx, ny, self.W)
        self.has_bend_rows = len(rows) > 0
        return touch, bcols

    def _tilt_rows(self, tmask):
        """Tilted gravity: the triangles of the term (bit 1 up, bit 2 down) of each row that
        has any, their padded column ranges ``[tc0, tc1)`` and the rows whose particles touch
        one (this row's or the row below's triangles); returns the columns per row."""
        nx, ny = self.nx, self.ny
        tm = None if tmask is None else tmask.reshape(ny, nx)
        self.trg, self.TGM, self.tc0, self.tc1, tcols, rows = _row_table(tm, nx, ny, self.W)
        self.tgrow = np.zeros(ny, np.uint8)
        self.tgrow[rows] = 1
        self.tgrow[(rows + 1) % ny] = 1
        self.has_tilt_rows = len(rows) > 0
        return tcols

    def _segments(self, btype, touch, bcols, tcols) -> None:
        """Row segments (runs of one kind: no bond, all liquid, mixed) and the rows' chunks,
        balanced on an estimate of each row's cost."""
        n, nx, ny = self.n, self.nx, self.ny
        bt = btype if btype is not None else np.zeros((n, 6), np.int8)
        liquid_all = (bt == BT_LIQUID).all(axis=1) & ~touch
        none_all = (bt == BT_NONE).all(axis=1) & ~touch
        kind = np.where(liquid_all, SEG_LIQUID, np.where(none_all, SEG_NONE, SEG_MIXED))
        kind = kind.reshape(ny, nx).copy()
        segs, ptr, cost = [], [0], np.zeros(ny)
        weight = {SEG_NONE: 0.2, SEG_LIQUID: 1.0, SEG_MIXED: 4.0}
        for R in range(ny):
            k = kind[R]
            _widen_mixed_runs(k, MIXED_BLOCK)
            cut = np.flatnonzero(np.diff(k)) + 1
            for s0, s1 in zip([0] + cut.tolist(), cut.tolist() + [nx]):
                segs.append((s0, s1, int(k[s0])))
                cost[R] += weight[int(k[s0])] * (s1 - s0)
            # transposes, gravity, indenter; bending; tilted gravity
            cost[R] += 1.5 * nx + 5.0 * bcols[R] + 0.5 * tcols[R] + 1.5 * nx * self.tgrow[R]
            ptr.append(len(segs))
        self.segs = np.array(segs, np.int64).reshape(-1, 3)
        self.seg_ptr = np.array(ptr, np.int64)
        self.row_chunks = _balanced_chunks(cost, self.nchunk)

    def stale(self) -> bool:
        """Whether a term's topology array was replaced since the plan was built."""
        for t, attr, k in self._keys:
            if id(getattr(t, attr)) != k:
                return True
        return False

    def run(self, pos, out, fbuf=None, energies=None, frow=None):
        """Fused forces into ``out``; returns ``{name: energy}`` of the fused terms (written
        into ``energies`` when given) and sets the sphere term's reaction. ``fbuf``
        (nchunk', N, 3): other terms' chunk buffers, added on the rows where ``frow``
        (uint8 per row, default all) is nonzero."""
        fp = self.fp
        for t, names, slots in self._writes:
            for name, k in zip(names, slots):
                fp[k] = getattr(t, name)
        if "hinge" in self.by:
            fp[P_BEND_ON] = 1.0 if (fp[P_CB] != 0.0 and self.has_bend_rows) else 0.0
        if "tilted_triangle" in self.by:
            fp[P_TILT_ON] = 1.0 if self.has_tilt_rows else 0.0
        sites = self.sites
        if sites:
            sp = self.sp
            for s, t in enumerate(sites):
                for k, name in enumerate(_slot(t).params):
                    sp[s, k] = getattr(t, name)
            self.se[:] = 0.0
        add = fbuf is not None
        self._kernel(pos, out, self.BT, self.seg_ptr, self.segs, self.row_chunks, self.HM,
                     self.trow, self.bc0, self.bc1, self.Xr, self.NUr, self.NDr, self.GUr,
                     self.GDr, self.TGM, self.trg, self.tc0, self.tc1, self.tgrow, self.TGr,
                     self.Fbuf, fbuf if add else _DUMMY_FBUF, add,
                     self._all_rows if frow is None else frow, self.gw, fp, self.ebuf,
                     self.acc, self.tot, self.nx, self.ny, self.sw, self.sp, self.se)
        tot = self.tot.tolist()
        res = {} if energies is None else energies
        for name, slot in self._slots:
            res[name] = tot[slot]
        for s, t in enumerate(sites):
            e = 0.0
            for c in range(self.nchunk):  # in chunk order, as the other energies
                e += float(self.se[c, s])
            res[t.name] = e
        sphere = self.by.get("sphere")
        if sphere is not None:
            sphere.reaction = np.array(tot[NE_SLOTS:NE_SLOTS + 3])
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


def _slot(t):
    """The :class:`~mdfilm.forces.base.StencilSlot` the term's own class declares, or None
    (none, or only inherited: a subclass may have changed the physics)."""
    return type(t).__dict__.get("stencil")


def _topology(t):
    """What the term acts on: its attribute its stencil slot names."""
    return getattr(t, _slot(t).topology)


def _weights(t, n: int) -> np.ndarray:
    """How many times each particle is listed in the term's topology (its members)."""
    return np.bincount(np.asarray(_topology(t), np.int64).reshape(-1), minlength=n)


def _bond_types(by: dict, nbr: np.ndarray, n: int):
    """(btype (N, 6) per particle and slot, the bond terms it represents) of the bond terms in
    ``by`` (:data:`BOND_KINDS`; a term whose bonds are not lattice bonds, list one twice or
    one the other term has is left out)."""
    btype = np.zeros((n, 6), np.int8)
    used = []
    for kind, code in BOND_KINDS:
        t = by.get(kind)
        if t is None:
            continue
        b = np.asarray(_topology(t), np.int64).reshape(-1, 2)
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
    return btype, used


def _hinge_mask(hinges, nbr: np.ndarray, n: int):
    """Per-particle hinge bits (bits 0-2: the edges e0-e2 of up(p), 3-5: f0-f2 of down(p)) of
    a bending term's hinges, or None if some hinge is not a pair of lattice triangles (or is
    listed twice)."""
    h = np.asarray(hinges, np.int64).reshape(-1, 4)
    hmask = np.zeros(n, np.uint8)
    if not len(h):
        return hmask
    if h.min() < 0 or h.max() >= n:
        return None
    ta = _triangle_of(nbr, h[:, 0], h[:, 1], h[:, 2])
    tb = _triangle_of(nbr, h[:, 3], h[:, 2], h[:, 1])
    if ta is None or tb is None:
        return None
    (qa, ka), (qb, kb) = ta, tb
    if not (ka != kb).all():
        return None
    # order each hinge as (up triangle u, down triangle d); which edge of up(qu) is shared
    qu = np.where(ka == 0, qa, qb)
    qd = np.where(ka == 0, qb, qa)
    e0 = qd == nbr[qu, 5]
    e1 = qd == nbr[qu, 0]
    e2 = qd == qu
    if not (e0 | e1 | e2).all():
        return None
    ebit = np.where(e0, 1, np.where(e1, 2, 4)).astype(np.uint8)
    # the down triangle's edge: e0 -> f1 (up(NW(SE)) = up(qu)), e1 -> f2 (up(W(E))),
    # e2 -> f0 (up(qd))
    fbit = np.where(e0, 16, np.where(e1, 32, 8)).astype(np.uint8)
    key_u = qu * 8 + np.log2(ebit).astype(np.int64)
    if len(np.unique(key_u)) != len(key_u):
        return None  # a hinge listed twice
    np.bitwise_or.at(hmask, qu, ebit)
    np.bitwise_or.at(hmask, qd, fbit)
    return hmask


def _triangle_mask(triangles, nbr: np.ndarray, n: int):
    """Per-particle bits (1: up(p), 2: down(p)) of a tilted-gravity term's triangles, or None
    if some is not a counter-clockwise lattice triangle (or is listed twice)."""
    tri = np.asarray(triangles, np.int64).reshape(-1, 3)
    tmask = np.zeros(n, np.uint8)
    if not len(tri):
        return tmask
    if tri.min() < 0 or tri.max() >= n:
        return None
    found = _triangle_of(nbr, tri[:, 0], tri[:, 1], tri[:, 2])
    if found is None:
        return None  # not lattice triangles, or clockwise (negative area)
    q, kind = found
    key = q * 2 + kind
    if len(np.unique(key)) != len(key):
        return None  # a triangle listed twice
    np.bitwise_or.at(tmask, q, (1 << kind).astype(np.uint8))
    return tmask


def _members_ok(members, n: int) -> bool:
    """A term's members fit the stencil's per-particle weights (uint8)."""
    m = np.asarray(members, np.int64)
    return len(m) == 0 or bool(m.min() >= 0 and m.max() < n and
                               np.bincount(m, minlength=n).max() <= 255)


def build_plan(terms, n: int, box, nchunk: int):
    """(plan, fused terms) for the lattice terms of ``terms``, or (None, []) if none can be
    fused. A term is fused by the pass its class declares (:attr:`Term.stencil
    <mdfilm.forces.base.Term.stencil>`: one term per pass of :data:`KINDS`, the first; any
    number of site terms), when its topology fits the lattice and the term is uniform (a term
    on a non-uniform mesh, with per-element constants, runs on its scatter kernel)."""
    shape = grid_shape(n, box)
    if shape is None:
        return None, []
    nx, ny = shape
    by, sites = {}, []
    for t in terms:
        slot = _slot(t)
        if slot is None or not getattr(t, "uniform", True):
            continue
        if slot.kind == SITE:
            sites.append(t)
        elif slot.kind not in KINDS:
            raise ValueError(f"{type(t).__name__}.stencil: unknown pass {slot.kind!r} "
                             f"(one of {sorted(KINDS) + [SITE]})")
        elif len(slot.params) != len(KINDS[slot.kind][0]):
            raise ValueError(f"{type(t).__name__}.stencil: the {slot.kind!r} pass takes "
                             f"{len(KINDS[slot.kind][0])} parameters, got {slot.params}")
        else:
            by.setdefault(slot.kind, t)
    if not by and not sites:
        return None, []
    nbr = neighbour_table(nx, ny)
    btype, used = _bond_types(by, nbr, n)
    hmask = tmask = None
    if "hinge" in by:
        hmask = _hinge_mask(_topology(by["hinge"]), nbr, n)
        if hmask is not None:
            used.append(by["hinge"])
    if "height_spring" in by and _members_ok(_topology(by["height_spring"]), n):
        used.append(by["height_spring"])
    if "sphere" in by:
        used.append(by["sphere"])
    if "tilted_triangle" in by:
        tmask = _triangle_mask(_topology(by["tilted_triangle"]), nbr, n)
        if tmask is not None:
            used.append(by["tilted_triangle"])
    fused_sites = [t for t in sites if _members_ok(_topology(t), n)]
    used += fused_sites
    if not used:
        return None, []
    ids = {id(t) for t in used}
    plan = StencilPlan(n, nx, ny, box, nchunk, by={k: t for k, t in by.items() if id(t) in ids},
                       sites=fused_sites, btype=btype, hmask=hmask, tmask=tmask)
    return plan, used
