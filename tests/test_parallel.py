"""The serial path (one chunk, one thread) and the parallel path give the same forces and the
same trajectory: they differ only by the order of floating-point sums."""
from __future__ import annotations

import numba
import numpy as np
import pytest

from mdfilm.integrate import FIRE, Langevin

from engine_fixtures import all_terms, make_system, rough_configuration, small_lattice

pytestmark = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2,
                                reason="needs at least 2 numba threads")


def test_parallel_forces_equal_serial():
    lat = small_lattice(24, 7.0)
    pos = rough_configuration(lat)
    ser = make_system(lat, all_terms(lat), pos, threads=1)
    par = make_system(lat, all_terms(lat), pos, threads=2)
    fs, fp = np.zeros_like(pos), np.zeros_like(pos)
    es = ser.compute(pos, fs)
    ep = par.compute(pos, fp)
    assert par.threads == 2 and ser.threads == 1
    assert np.abs(fs - fp).max() <= 1e-12 * np.abs(fs).max()
    assert ep == pytest.approx(es, rel=1e-12)
    vs, vp = ser.virial(pos), par.virial(pos)
    assert np.abs(vs - vp).max() <= 1e-12 * np.abs(vs).max()


def test_parallel_trajectory_equals_serial():
    lat = small_lattice(24, 7.0)
    x0 = rough_configuration(lat, xy=0.05, z=0.1)
    out = []
    for threads in (1, 2):
        system = make_system(lat, all_terms(lat, indenter_depth=0.3), x0, threads=threads)
        dt = 0.3 / system.omega_max()
        integ = Langevin(system.compute, system.pos, system.vel, dt=dt, damping=0.5,
                         kT=1e-4, seed=7)
        integ.step(100)
        out.append(system.pos.copy())
    assert np.abs(out[0] - out[1]).max() <= 1e-9


def test_fire_serial_equals_parallel():
    lat = small_lattice(16, 5.0)
    x0 = rough_configuration(lat, xy=0.05, z=0.1)
    out = []
    for threads in (1, 2):
        system = make_system(lat, all_terms(lat, indenter_depth=0.3), x0, threads=threads)
        w = system.omega_max()
        FIRE(system.compute, system.pos, dt=0.3 / w, dt_max=1.0 / w, max_iter=300).minimize()
        out.append(system.pos.copy())
    assert np.abs(out[0] - out[1]).max() <= 1e-9


def test_quasistatic_run_serial_equals_parallel():
    # a whole run (flat relaxation, the mean in-plane force removed at every evaluation,
    # FIRE at three depths) gives the same force curve with 1 and 2 threads: the fused forces
    # and the fixed-chunk mean are both independent of the thread count, so the two runs
    # are bitwise equal; 1e-12 leaves room for a future scatter term's reduction order
    from mdfilm.scene import Scene
    from mdfilm.simulation import Simulation

    from hard_scenes import tiny

    cfg = tiny(lc_over_a=2.5, R_over_lc=4.0, depth_over_lcurv=0.4, protocol={"n_depths": 3})
    curves = []
    for threads in (1, 2):
        scene = Scene.from_config(cfg)
        sim = Simulation(scene, system=scene.build_system(threads=threads), log=lambda s: None)
        sim.run()
        assert sim.system.threads == threads
        curves.append(np.array([[r.force, r.volume, r.n_iter] for r in sim.records]))
    assert np.abs(curves[0] - curves[1]).max() <= 1e-12 * np.abs(curves[0]).max()


def test_sheet_and_bath_mean_force_removal():
    # the constraint the quasi-static protocol applies: the sheet's and the bath's mean
    # in-plane forces are removed separately (z untouched), identically for 1 and 2 threads
    lat = small_lattice(24, 7.0)
    rng = np.random.default_rng(5)
    f0 = rng.standard_normal((lat.n, 3))
    out = []
    for threads in (1, 2):
        system = make_system(lat, [], lat.positions, threads=threads)
        f = f0.copy()
        means = system.remove_sheet_and_bath_mean_xy(f)
        out.append(f)
        sh = lat.is_sheet
        for part, m in ((~sh, means[0]), (sh, means[1])):
            assert np.abs(f[part, :2].mean(axis=0)).max() < 1e-15
            np.testing.assert_allclose(m, f0[part, :2].mean(axis=0), rtol=1e-12)
        assert np.array_equal(f[:, 2], f0[:, 2])
    assert np.array_equal(out[0], out[1])
