"""Cell list + Verlet skin neighbour list for the contact term.

The list holds every pair of member particles closer than ``r_list = cutoff + skin`` at the
last build, minus the excluded pairs. It is rebuilt only when some member has moved more than
``skin / 2`` since then (so no pair can have entered the cut-off unseen). Cells are cubes of
side ``>= r_list``, periodic in x and y (one cell across a periodic length shorter than three
cells, so no pair is seen twice) and open in z; only occupied cells are stored (members sorted
by cell id, neighbour cells found by binary search), so a deep fold costs no empty-cell memory.
The pair array is sized by an exact counting pass before it is filled: it cannot overflow and
never drops a pair. Pairs ``(i, j)`` have ``i < j`` (global indices).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange


@nb.njit(cache=True)
def _cell_ids(pos, members, box, side, ncx, ncy, zmin):
    n = members.shape[0]
    ids = np.empty(n, dtype=np.int64)
    cxs = np.empty(n, dtype=np.int64)
    cys = np.empty(n, dtype=np.int64)
    czs = np.empty(n, dtype=np.int64)
    for m in range(n):
        i = members[m]
        fx = pos[i, 0] / box[0] + 0.5
        fy = pos[i, 1] / box[1] + 0.5
        fx -= np.floor(fx)
        fy -= np.floor(fy)
        cx = min(int(fx * ncx), ncx - 1)
        cy = min(int(fy * ncy), ncy - 1)
        cz = int((pos[i, 2] - zmin) / side)
        cxs[m] = cx
        cys[m] = cy
        czs[m] = cz
        ids[m] = (cz * ncy + cy) * ncx + cx
    return ids, cxs, cys, czs


@nb.njit(inline="always", cache=True)
def _excluded(i, j, excl_ptr, excl_idx):
    for q in range(excl_ptr[i], excl_ptr[i + 1]):
        if excl_idx[q] == j:
            return True
    return False


@nb.njit(parallel=True, cache=True)
def _scan(pos, members, box, rlist, excl_ptr, excl_idx, order, sorted_ids, cxs, cys, czs,
          ncx, ncy, counts, out, fill):
    """Count (fill=False) or write (fill=True) each member's partners ``j > i``."""
    n = members.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    r2max = rlist * rlist
    sx = 1 if ncx >= 3 else 0
    sy = 1 if ncy >= 3 else 0
    for m in prange(n):
        i = members[m]
        k = counts[m] if fill else 0
        cnt = 0
        for ddz in range(-1, 2):
            cz = czs[m] + ddz
            if cz < 0:
                continue
            for ddy in range(-sy, sy + 1):
                cy = (cys[m] + ddy) % ncy
                for ddx in range(-sx, sx + 1):
                    cx = (cxs[m] + ddx) % ncx
                    cid = (cz * ncy + cy) * ncx + cx
                    lo = np.searchsorted(sorted_ids, cid)
                    q = lo
                    while q < n and sorted_ids[q] == cid:
                        mj = order[q]
                        j = members[mj]
                        q += 1
                        if j <= i:
                            continue
                        dx = pos[j, 0] - pos[i, 0]
                        dx -= Lx * np.floor(dx * iLx + 0.5)
                        dy = pos[j, 1] - pos[i, 1]
                        dy -= Ly * np.floor(dy * iLy + 0.5)
                        dz = pos[j, 2] - pos[i, 2]
                        if dx * dx + dy * dy + dz * dz >= r2max:
                            continue
                        if _excluded(i, j, excl_ptr, excl_idx):
                            continue
                        if fill:
                            out[k + cnt, 0] = i
                            out[k + cnt, 1] = j
                        cnt += 1
        if not fill:
            counts[m] = cnt


@nb.njit(cache=True)
def _max_disp2(pos, ref, members):
    d = 0.0
    for m in range(members.shape[0]):
        i = members[m]
        dx = pos[i, 0] - ref[m, 0]
        dy = pos[i, 1] - ref[m, 1]
        dz = pos[i, 2] - ref[m, 2]
        s = dx * dx + dy * dy + dz * dz
        if s > d:
            d = s
    return d


def build_pairs(pos, members, excl_ptr, excl_idx, box, rlist):
    """All non-excluded member pairs closer than ``rlist``, as an (np, 2) int64 array."""
    members = np.asarray(members, dtype=np.int64)
    if len(members) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    ncx = max(1, int(box[0] // rlist))
    ncy = max(1, int(box[1] // rlist))
    if ncx < 3:
        ncx = 1
    if ncy < 3:
        ncy = 1
    zmin = float(pos[members, 2].min())
    ids, cxs, cys, czs = _cell_ids(pos, members, box, rlist, ncx, ncy, zmin)
    order = np.argsort(ids, kind="stable")
    sorted_ids = ids[order]
    counts = np.zeros(len(members), dtype=np.int64)
    dummy = np.zeros((1, 2), dtype=np.int64)
    _scan(pos, members, box, rlist, excl_ptr, excl_idx, order, sorted_ids, cxs, cys, czs,
          ncx, ncy, counts, dummy, False)
    total = int(counts.sum())
    offsets = np.zeros(len(members), dtype=np.int64)
    np.cumsum(counts[:-1], out=offsets[1:])
    out = np.empty((total, 2), dtype=np.int64)
    _scan(pos, members, box, rlist, excl_ptr, excl_idx, order, sorted_ids, cxs, cys, czs,
          ncx, ncy, offsets, out, True)
    return out


def exclusion_csr(excluded_pairs: np.ndarray, n: int):
    """CSR (ptr, idx) of each particle's excluded partners, both directions."""
    e = np.asarray(excluded_pairs, dtype=np.int64).reshape(-1, 2)
    a = np.concatenate([e[:, 0], e[:, 1]])
    b = np.concatenate([e[:, 1], e[:, 0]])
    order = np.lexsort((b, a))
    a, b = a[order], b[order]
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(ptr, a + 1, 1)
    np.cumsum(ptr, out=ptr)
    return ptr, b.copy()


class NeighborList:
    """Verlet list over ``members`` with cut-off ``cutoff`` and skin ``skin`` (units of ``a``).

    Attributes
    ----------
    pairs : (np, 2) int64
        Current candidate pairs (``i < j``).
    n_builds : int
        How many times the list was built.
    """

    def __init__(self, members, excluded_pairs, box, cutoff: float, skin: float,
                 n_particles: int | None = None):
        self.members = np.sort(np.asarray(members, dtype=np.int64))
        n = int(n_particles if n_particles is not None else
                (self.members.max() + 1 if len(self.members) else 0))
        if len(excluded_pairs):
            n = max(n, int(np.max(excluded_pairs)) + 1)
        self.excl_ptr, self.excl_idx = exclusion_csr(excluded_pairs, n)
        self.box = np.asarray(box, dtype=np.float64)
        self.cutoff = float(cutoff)
        self.skin = float(skin)
        self.pairs = np.zeros((0, 2), dtype=np.int64)
        self.ref = None
        self.n_builds = 0

    @property
    def rlist(self) -> float:
        return self.cutoff + self.skin

    def needs_rebuild(self, pos) -> bool:
        if self.ref is None:
            return True
        return _max_disp2(pos, self.ref, self.members) > (0.5 * self.skin) ** 2

    def build(self, pos) -> None:
        self.pairs = build_pairs(pos, self.members, self.excl_ptr, self.excl_idx, self.box,
                                 self.rlist)
        self.ref = pos[self.members].copy()
        self.n_builds += 1

    def update(self, pos) -> bool:
        """Rebuild if needed; return whether it did."""
        if self.needs_rebuild(pos):
            self.build(pos)
            return True
        return False

    def state(self) -> dict:
        """Arrays that restore the list exactly (for checkpoints)."""
        return {"pairs": self.pairs, "ref": self.ref if self.ref is not None
                else np.zeros((0, 3)), "n_builds": self.n_builds}

    def restore(self, state: dict) -> None:
        self.pairs = np.asarray(state["pairs"], dtype=np.int64).reshape(-1, 2)
        ref = np.asarray(state["ref"], dtype=np.float64)
        self.ref = ref if len(ref) else None
        self.n_builds = int(state["n_builds"])
