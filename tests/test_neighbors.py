"""The neighbour list equals the brute-force pair set, before and after moves that cross the
skin, and is rebuilt exactly when some member has moved more than half the skin."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.neighbors import NeighborList


def brute_pairs(pos, members, excluded, box, r):
    ex = {tuple(sorted(e)) for e in excluded.tolist()}
    out = set()
    m = np.sort(members)
    for a, i in enumerate(m):
        d = pos[m[a + 1:]] - pos[i]
        d[:, :2] -= box * np.round(d[:, :2] / box)
        close = m[a + 1:][np.einsum("ij,ij->i", d, d) < r * r]
        out |= {(int(i), int(j)) for j in close if (int(i), int(j)) not in ex}
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("box", [(12.0, 10.0), (4.0, 30.0)])  # the second has < 3 cells in x
def test_list_equals_brute_force(seed, box):
    rng = np.random.default_rng(seed)
    box = np.array(box)
    n = 400
    pos = np.column_stack([rng.uniform(-box[0] / 2, box[0] / 2, n),
                           rng.uniform(-box[1] / 2, box[1] / 2, n),
                           rng.uniform(-3, 3, n)])
    members = rng.choice(n, 300, replace=False)
    excluded = rng.choice(members, (200, 2))
    excluded = excluded[excluded[:, 0] != excluded[:, 1]]
    nl = NeighborList(members, excluded, box, cutoff=1.0, skin=0.3, n_particles=n)
    nl.build(pos)
    assert {tuple(p) for p in nl.pairs.tolist()} == brute_pairs(pos, members, excluded, box,
                                                                 nl.rlist)
    # small moves (< skin/2): no rebuild, and every pair inside the cut-off is still listed
    pos2 = pos + rng.uniform(-0.08, 0.08, pos.shape)
    assert not nl.update(pos2)
    inside = brute_pairs(pos2, members, excluded, box, nl.cutoff)
    assert inside <= {tuple(p) for p in nl.pairs.tolist()}
    # a move across the skin triggers a rebuild that matches brute force again, including
    # moves that cross the periodic boundary
    pos3 = pos2.copy()
    pos3[members[:50], :2] += rng.uniform(-2, 2, (50, 2)) + box / 2
    assert nl.update(pos3)
    assert {tuple(p) for p in nl.pairs.tolist()} == brute_pairs(pos3, members, excluded, box,
                                                                nl.rlist)
    assert nl.n_builds == 2


def test_rebuild_threshold_is_half_the_skin():
    box = np.array([10.0, 10.0])
    pos = np.zeros((2, 3))
    pos[1, 0] = 2.0
    nl = NeighborList([0, 1], np.zeros((0, 2), np.int64), box, cutoff=1.0, skin=0.4)
    nl.build(pos)
    pos[0, 2] = 0.199
    assert not nl.update(pos)
    pos[0, 2] = 0.201
    assert nl.update(pos)


def test_dense_stack_does_not_overflow():
    # 2000 particles in a tiny column: ~1e6 pairs, sized exactly by the counting pass
    rng = np.random.default_rng(4)
    pos = rng.uniform(-0.5, 0.5, (2000, 3))
    nl = NeighborList(np.arange(2000), np.zeros((0, 2), np.int64), np.array([20.0, 20.0]),
                      cutoff=1.0, skin=0.3)
    nl.build(pos)
    assert len(nl.pairs) == len(brute_pairs(pos, np.arange(2000), np.zeros((0, 2), np.int64),
                                            np.array([20.0, 20.0]), nl.rlist))
