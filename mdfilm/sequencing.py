"""Grid sequencing on the uniform lattice: each relaxation solved coarse first.

``[protocol] solver = "sequenced"`` relaxes the flat start and every depth first on lattices of
spacing ``2a, 4a, ...`` built by the same builder from the same physical scene (the config
with ``domain.spacing`` doubled), coarsest first; each level's equilibrium, prolongated in
reference coordinates onto the next finer lattice, is that level's starting state, and the
finest lattice is relaxed by FIRE as without sequencing (the nested-iteration half of FAS;
PETSc's ``SNESSetGridSequence``). At a depth the coarse level's *increment* is the fine
level's predictor: ``x_fine <- x_fine + P (x_coarse(new) - x_coarse(old))``, so what the
coarse level cannot represent (wrinkles finer than its spacing, the fine lattice's own
equilibrium) is kept from the fine level's last state.

What it removes are the slow long-wavelength modes (the bath's and the sheet's in-plane
relaxation over the whole box, the l_c-scale gravity-capillary modes): FIRE's evaluations
per depth grow with the lattice as (l_c/a)^1.6 because of them. The measurements are in
docs/PERFORMANCE.md ("Grid sequencing").

Everything here is reduced units of the level it belongs to; :class:`Prolongation` converts.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import Delaunay

from .protocols import FireRelax, RelaxResult, penetration, MAX_PENETRATION

#: The coarsest level keeps the probe at least this many of its spacings wide (the protocol's
#: own limit for a probe that holds the film, the config's warning below it)...
MIN_PROBE_SPACINGS = 2.0
#: ... and the film at least this many spacings across its radius (half the config's limit
#: for a lattice that is measured: a coarse level only predicts)
MIN_FILM_SPACINGS = 5.0
#: ``levels = "auto"`` uses at most this many coarse levels (each costs about 1/4 of the next
#: finer one per evaluation; below three levels the gain of a further one is < 1 %)
MAX_AUTO_LEVELS = 3


def feasible_levels(cfg) -> int:
    """How many coarse levels the scene allows: the probe and the film stay resolved on the
    coarsest (:data:`MIN_PROBE_SPACINGS`, :data:`MIN_FILM_SPACINGS`)."""
    a = cfg.domain.spacing
    k = 0
    while (cfg.indenter.radius >= MIN_PROBE_SPACINGS * a * 2 ** (k + 1)
           and cfg.film.radius >= MIN_FILM_SPACINGS * a * 2 ** (k + 1)):
        k += 1
    return k


def levels_of(cfg) -> int:
    """The coarse levels a config asks for (``[protocol] levels``, "auto": as many as are
    feasible, at most :data:`MAX_AUTO_LEVELS`)."""
    lv = cfg.protocol.levels
    if lv == "auto":
        return min(MAX_AUTO_LEVELS, feasible_levels(cfg))
    return int(lv)


def coarse_config(cfg):
    """The same physical scene on the lattice of twice the spacing, sequenced with one level
    fewer (plain FIRE on the coarsest)."""
    n = levels_of(cfg) - 1
    protocol = dataclasses.replace(cfg.protocol, solver="sequenced" if n > 0 else "fire",
                                   levels=max(n, 0))
    domain = dataclasses.replace(cfg.domain, spacing=2.0 * cfg.domain.spacing)
    return dataclasses.replace(cfg, domain=domain, protocol=protocol)


def _periodic_images(points: np.ndarray, box: np.ndarray, margin: float):
    """``points`` (M, 2) with their periodic images within ``margin`` of the box (centred at
    the origin): (points', index into ``points``)."""
    out, idx = [points], [np.arange(len(points))]
    half = box / 2.0 + margin
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == sy == 0:
                continue
            shifted = points + np.array([sx * box[0], sy * box[1]])
            m = (np.abs(shifted[:, 0]) < half[0]) & (np.abs(shifted[:, 1]) < half[1])
            out.append(shifted[m])
            idx.append(np.flatnonzero(m))
    return np.concatenate(out), np.concatenate(idx)


class Prolongation:
    """Linear interpolation of a displacement field from a coarse mesh onto a fine mesh of the
    same physical scene, in reference coordinates.

    Both meshes are periodic boxes centred on the probe's axis. Their boxes differ by up to a
    coarse spacing (each lattice's box is a whole number of its own cells); the fine box is
    mapped affinely onto the coarse one (``s = L_coarse / L_fine`` per axis, within a few
    per cent of 1), which keeps the interpolation periodic. A fine particle's displacement is
    the barycentric interpolation of the coarse displacements over the coarse reference
    triangle (Delaunay) that holds its mapped reference position, scaled back by ``1/s`` in
    the plane and converted from coarse to fine reduced units.

    Parameters
    ----------
    fine, coarse : Mesh
        Reference positions (N, 3) and box (2,), each in its own reduced units.
    fine_length, coarse_length : float
        The unit of length of each [m] (its lattice spacing).
    """

    def __init__(self, fine, fine_length: float, coarse, coarse_length: float):
        self.ratio = coarse_length / fine_length  # fine reduced units per coarse one
        self.scale = (coarse.box * coarse_length) / (fine.box * fine_length)
        q = fine.positions[:, :2] / self.ratio * self.scale  # in coarse reduced units
        bc = coarse.box
        q = (q + bc / 2.0) % bc - bc / 2.0
        pts, index = _periodic_images(coarse.positions[:, :2], bc, margin=3.0)
        tri = Delaunay(pts)
        simplex = tri.find_simplex(q)
        if (simplex < 0).any():  # cannot happen for a periodic mesh padded by 3 spacings
            raise RuntimeError("prolongation: a fine particle lies outside the coarse mesh")
        T = tri.transform[simplex]
        b = np.einsum("ijk,ik->ij", T[:, :2], q - T[:, 2])
        #: (N_fine, 3) barycentric weights and the coarse particles they weight
        self.weights = np.c_[b, 1.0 - b.sum(axis=1)]
        self.nodes = index[tri.simplices[simplex]]
        self.coarse_reference = coarse.positions.copy()
        self.fine_reference = fine.positions.copy()

    def displacement(self, du_coarse: np.ndarray) -> np.ndarray:
        """A coarse displacement field (N_coarse, 3) -> the fine one (N_fine, 3), each in its
        level's reduced units."""
        u = np.einsum("ij,ijk->ik", self.weights, du_coarse[self.nodes])
        u[:, :2] /= self.scale
        return u * self.ratio

    def positions(self, pos_coarse: np.ndarray) -> np.ndarray:
        """Fine positions whose displacement from the fine reference is the prolongated
        displacement of ``pos_coarse`` from the coarse reference."""
        return self.fine_reference + self.displacement(pos_coarse - self.coarse_reference)


class SequencedRelax(FireRelax):
    """Relaxation strategy of ``[protocol] solver = "sequenced"``: the next coarser level (a
    :class:`~mdfilm.simulation.Simulation` of :func:`coarse_config`, itself sequenced while
    levels remain) is relaxed first and gives the starting state; this level's FIRE (as
    :class:`~mdfilm.protocols.FireRelax`, masses and tolerances included) finishes.

    ``RelaxResult.n_iter`` counts this level's force evaluations only; the coarse levels'
    are in :attr:`coarse_evaluations` (each costs about a quarter of the next finer one's)."""

    def __init__(self, sim):
        super().__init__(sim)
        from .scene import Scene
        from .simulation import Simulation

        self.coarse_started = False
        self.coarse_evaluations = 0
        if levels_of(sim.cfg) == 0:
            self.coarse = None
            sim.log(f"sequenced: no coarse level fits (a coarse level needs the probe >= "
                    f"{2 * MIN_PROBE_SPACINGS:g} and the film >= {2 * MIN_FILM_SPACINGS:g} "
                    "spacings of this lattice): plain FIRE")
            return
        cfg = coarse_config(sim.cfg)
        self.coarse = Simulation(Scene.from_config(cfg), log=self._coarse_log)
        self.prolong = Prolongation(sim.scene.mesh, sim.scene.units.length,
                                    self.coarse.scene.mesh, self.coarse.scene.units.length)
        sim.log(f"sequenced: coarse level at a = {cfg.domain.spacing:.4g} m, "
                f"{self.coarse.system.n} particles (this level {sim.system.n})")

    def _coarse_log(self, msg: str) -> None:
        if msg.startswith(("warning", "sequenced")):
            self.sim.log(f"  coarse: {msg}")

    @property
    def evaluations(self) -> int:
        """Force evaluations of every coarser level so far (their own counts, unweighted)."""
        if self.coarse is None:
            return 0
        return self.coarse_evaluations + getattr(self.coarse.relaxer, "evaluations", 0)

    def relax(self, depth: float, prediction: np.ndarray, ctx: dict | None = None
              ) -> RelaxResult:
        sim, c = self.sim, self.coarse
        if c is None:
            return super().relax(depth, prediction, ctx)
        if not c.relaxed:  # the flat start: the coarse equilibrium is the starting state
            step0 = c.step
            c.relax_to_flat()
            self.coarse_evaluations += c.step - step0
            return super().relax(depth, self.prolong.positions(c.system.pos), ctx)
        if not self.coarse_started:
            c.protocol.start()
            self.coarse_started = True
        before = c.system.pos.copy()
        rec = c.protocol.advance(depth / self.prolong.ratio)
        self.coarse_evaluations += rec.n_iter
        pred = sim.system.pos + self.prolong.displacement(c.system.pos - before)
        ind = sim.indenter
        saved, ind.depth = ind.depth, depth
        deep = penetration(ind, pred) > MAX_PENETRATION * max(ind.radius, 1.0)
        ind.depth = saved
        if deep:  # the coarse increment would start the film inside the probe
            pred = prediction
        return super().relax(depth, pred, ctx)

    def state(self) -> dict:
        """The coarse levels' restart state (prefixed ``coarse_``)."""
        if self.coarse is None:
            return {}
        st = {f"coarse_{k}": v for k, v in self.coarse.state().items()}
        st["coarse_evaluations"] = self.coarse_evaluations
        return st

    def restore(self, st: dict) -> None:
        inner = {k[7:]: v for k, v in st.items() if k.startswith("coarse_")
                 and k != "coarse_evaluations"}
        if inner and self.coarse is not None:
            self.coarse.restore(inner, [])
            self.coarse_evaluations = int(st.get("coarse_evaluations", 0))
