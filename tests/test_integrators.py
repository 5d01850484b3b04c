"""Integrators: NVE energy conservation and its dt^2 scaling, Langevin equipartition and
reproducibility, and a FIRE-relaxed flat film against linear elasticity."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.forces import Bending, GravityLinear, LiquidSprings, Stretch, TiltedGravity
from mdfilm.integrate import FIRE, Langevin
from mdfilm.lattice import build_lattice
from mdfilm.system import System


def smooth_system(nx=16, radius=5.0, youngs=100.0, bending=1.0, rho_g=0.1, threads=None):
    """A film with every smooth term (no contact or indenter, whose force derivatives jump)."""
    lat = build_lattice(nx, None, radius)
    terms = [Stretch(lat.sheet_bonds, youngs), Bending(lat.hinges, bending),
             LiquidSprings(lat.liquid_bonds), TiltedGravity(lat.triangles, rho_g)]
    return lat, System(lat.positions, lat.box, terms, threads=threads, is_sheet=lat.is_sheet)


@pytest.fixture(scope="module")
def relaxed():
    lat, system = smooth_system()
    fire = FIRE(system.compute, system.pos, dt=0.02, dt_max=0.05, ftol=1e-9)
    res = fire.minimize()
    assert res.converged
    return lat, system, system.pos.copy(), res.energy


def _nve_error(system, x0, e_relaxed, dt, t_total, seed=3):
    rng = np.random.default_rng(seed)
    pos = x0.copy()
    pos[:, 2] += 0.05 * rng.standard_normal(len(pos))
    vel = np.zeros_like(pos)
    integ = Langevin(system.compute, pos, vel, dt=dt, damping=0.0, kT=0.0)
    e0 = integ.energy
    n = int(round(t_total / dt))
    errs = np.empty(n)
    for s in range(n):
        integ.step()
        errs[s] = integ.energy + integ.kinetic_energy() - e0
    return errs, e0 - e_relaxed


def test_nve_energy_error_is_bounded_and_scales_as_dt_squared(relaxed):
    lat, system, x0, e_rel = relaxed
    w = system.omega_max()
    dt = 0.5 / w  # omega_max dt = 0.5 with the (upper-bound) omega_max
    errs1, e_pert = _nve_error(system, x0, e_rel, dt, 1e4 * dt)
    errs2, _ = _nve_error(system, x0, e_rel, dt / 2, 1e4 * dt)
    assert len(errs1) == 10000
    rel1 = np.abs(errs1).max() / e_pert
    rel2 = np.abs(errs2).max() / e_pert
    # bounded: the error against the perturbation's own energy stays at the percent level
    assert rel1 < 0.05, rel1
    # no systematic drift: the mean error of the last tenth equals that of the first tenth to
    # within the error's own fluctuation (a drift would grow linearly)
    k = len(errs1) // 10
    assert abs(errs1[-k:].mean() - errs1[:k].mean()) < 0.5 * np.abs(errs1).max()
    ratio = np.sqrt(np.mean(errs1**2) / np.mean(errs2**2))
    assert 3.5 <= ratio <= 4.5, f"halving dt divided the error by {ratio:.2f}"


def test_langevin_equipartition_and_reproducibility(relaxed):
    lat, system, x0, _ = relaxed
    kT = 1e-3
    dt = 0.3 / system.omega_max()
    pos = x0.copy()
    vel = np.zeros_like(pos)
    integ = Langevin(system.compute, pos, vel, dt=dt, damping=2.0, kT=kT, seed=11)
    integ.step(2000)  # equilibrate: 2000 dt * damping 2 ~ 30 relaxation times of v
    temps = []
    for _ in range(6000):
        integ.step()
        temps.append(integ.kinetic_temperature(mid=True))
    T = np.mean(temps)
    # 864 degrees of freedom, ~300 independent samples: statistical error ~ 0.3 %
    assert T == pytest.approx(kT, rel=0.03), T / kT

    def trajectory(seed):
        p = x0.copy()
        v = np.zeros_like(p)
        it = Langevin(system.compute, p, v, dt=dt, damping=2.0, kT=kT, seed=seed)
        it.step(200)
        return p, v

    p1, v1 = trajectory(5)
    p2, v2 = trajectory(5)
    p3, _ = trajectory(6)
    assert np.array_equal(p1, p2) and np.array_equal(v1, v2)
    assert not np.array_equal(p1, p3)


def test_fire_relaxed_film_strain_matches_linear_elasticity():
    # A sheet bonded to a zero-rest-length liquid at tension gamma = 1 stretches isotropically
    # by strain = (1 - nu) gamma / Y with the lattice's own Poisson ratio nu = 1/3 (its 2D
    # Young's modulus is Y: 2k/sqrt(3) with k = sqrt(3)/2 Y). Measured on interior sheet bonds,
    # at least two spacings inside the edge. The liquid's compression near the sheet changes
    # the tension by O(strain) ~ 1e-3 relative, well inside the 1 % tolerance.
    youngs = 1000.0
    lat = build_lattice(40, None, 10.0)
    terms = [Stretch(lat.sheet_bonds, youngs), LiquidSprings(lat.liquid_bonds)]
    system = System(lat.positions, lat.box, terms, is_sheet=lat.is_sheet)
    w = system.omega_max()
    fire = FIRE(system.compute, system.pos, dt=0.5 / w, dt_max=1.0 / w, ftol=1e-8,
                max_iter=200000)
    res = fire.minimize()
    assert res.converged, res
    b = lat.sheet_bonds
    mid = 0.5 * (lat.positions[b[:, 0]] + lat.positions[b[:, 1]])
    inner = np.hypot(mid[:, 0], mid[:, 1]) < 10.0 - 2.0
    d = system.pos[b[inner, 1]] - system.pos[b[inner, 0]]
    d[:, :2] -= lat.box * np.round(d[:, :2] / lat.box)
    strain = np.linalg.norm(d, axis=1).mean() - 1.0
    expected = (1 - 1 / 3) * 1.0 / youngs
    assert strain == pytest.approx(expected, rel=0.01), strain / expected


def test_preconditioned_fire_reaches_the_same_minimum_as_fire(relaxed):
    # The block-Jacobi preconditioner (protocol.preconditioner = "block_jacobi") changes only
    # the path: from the same perturbed start both minimisers must stop on the true force
    # criterion at the same state. A strain-free smooth film has one minimum near the start,
    # so positions agree to ~ftol / (smallest stiffness ~ rho g) = 1e-9 / 0.1.
    from mdfilm.relax import PreconditionedFIRE

    lat, system, x0, _ = relaxed
    rng = np.random.default_rng(11)
    start = x0.copy()
    start[:, 2] += 0.05 * rng.standard_normal(len(start))
    out = []
    for kind in ("fire", "block_jacobi"):
        system.pos[:] = start
        if kind == "fire":
            m = FIRE(system.compute, system.pos, dt=0.02, dt_max=0.05, ftol=1e-9)
        else:
            m = PreconditionedFIRE(system.compute, system, system.pos, ftol=1e-9)
        res = m.minimize()
        assert res.converged and res.fmax < 1e-9, (kind, res)
        out.append((system.pos.copy(), res.n_iter))
    # up to the free uniform translation in x and y (nothing restrains it: the paths differ,
    # so does the drift along that zero mode)
    diff = out[0][0] - out[1][0]
    diff[:, :2] -= diff[:, :2].mean(axis=0)
    assert np.abs(diff).max() < 1e-7
    system.pos[:] = x0
