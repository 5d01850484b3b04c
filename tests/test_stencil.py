"""The fused lattice kernels (mdfilm.forces._stencil) against the terms' own scatter kernels,
the cases the stencil must refuse, and the integrator's fused passes and noise."""
from __future__ import annotations

import numba
import numpy as np
import pytest

from mdfilm.forces import (Bending, GravityLinear, Indenter, LiquidSprings, Stretch,
                           TiltedGravity)
from mdfilm.integrate import Langevin
from mdfilm.lattice import build_lattice
from mdfilm.rng import normals, uniforms_pm
from mdfilm.system import System

from engine_fixtures import all_terms, rough_configuration, small_lattice

FUSABLE = {"stretch", "liquid_springs", "bending", "gravity_linear", "indenter",
           "tilted_gravity"}
two_threads = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2,
                                 reason="needs at least 2 numba threads")


def _compare(lat, terms, pos, threads, subsets=True):
    fused = System(pos, lat.box, terms, threads=threads)
    ref = System(pos, lat.box, terms, threads=threads, fused=False)
    cases = [None] + ([[t] for t in terms] if subsets else [])
    for sub in cases:
        fa, fb = np.zeros_like(pos), np.zeros_like(pos)
        ea = fused.compute(pos, fa, sub)
        reac_a = next((t.reaction.copy() for t in terms if t.name == "indenter"), None)
        eb = ref.compute(pos, fb, sub)
        reac_b = next((t.reaction.copy() for t in terms if t.name == "indenter"), None)
        scale = max(np.abs(fb).max(), 1e-300)
        label = "all" if sub is None else sub[0].name
        assert np.abs(fa - fb).max() <= 1e-12 * scale, label
        assert ea == pytest.approx(eb, rel=1e-12, abs=1e-14), label
        for t in (terms if sub is None else sub):
            assert fused.energies[t.name] == pytest.approx(ref.energies[t.name], rel=1e-12,
                                                           abs=1e-14), (label, t.name)
        if reac_a is not None:
            np.testing.assert_allclose(reac_a, reac_b, rtol=1e-12, atol=1e-13)
    return fused


@pytest.mark.parametrize("threads", [1, 2])
def test_fused_equals_scatter_on_the_rough_scene(threads):
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip("not enough threads")
    lat = small_lattice(24, 7.0)
    terms = all_terms(lat)
    fused = _compare(lat, terms, rough_configuration(lat), threads)
    plan, used, rest = fused.plan()
    assert plan is not None
    assert {t.name for t in used} == FUSABLE
    assert {t.name for t in rest} == {"contact"}


@pytest.mark.parametrize("threads", [1, 2])
def test_fused_with_contact_adds_only_the_sheet_rows_of_the_scatter_buffers(threads):
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip("not enough threads")
    lat = small_lattice(24, 5.0)
    terms = all_terms(lat)
    pos = rough_configuration(lat)
    fused = _compare(lat, terms, pos, threads, subsets=False)
    entry = fused._plan_entry(fused.terms)
    assert [t.name for t in entry[2]] == ["contact"]
    assert entry[4] is not None and len(entry[4]) == lat.n_sheet  # only the sheet's rows
    # a second evaluation (buffers reused, only the touched rows cleared) is the same
    f1, f2 = np.zeros_like(pos), np.zeros_like(pos)
    fused.compute(pos, f1)
    fused.compute(pos, f2)
    assert np.array_equal(f1, f2)


def test_fused_handles_a_sheet_across_the_periodic_boundary():
    # the sheet covers the whole box: bonds, triangles and hinges wrap in x and y
    lat = build_lattice(12, None, 50.0)
    pos = rough_configuration(lat, xy=0.1, z=0.4)
    terms = [Stretch(lat.sheet_bonds, 30.0), Bending(lat.hinges, 3.0),
             GravityLinear(np.arange(lat.n), 0.2), TiltedGravity(lat.triangles, 0.1),
             Indenter(1.5, 50.0, depth=0.5)]
    _compare(lat, terms, pos, 1)


def test_fused_is_indifferent_to_how_positions_are_wrapped():
    lat = small_lattice(16, 5.0)
    pos = rough_configuration(lat)
    terms = [t for t in all_terms(lat) if t.name in FUSABLE]
    s = System(pos, lat.box, terms, threads=1)
    f1, f2 = np.zeros_like(pos), np.zeros_like(pos)
    e1 = s.compute(pos, f1)
    moved = pos.copy()
    rng = np.random.default_rng(3)
    moved[:, :2] += lat.box * rng.integers(-2, 3, size=(lat.n, 2))
    e2 = s.compute(moved, f2)
    assert e2 == pytest.approx(e1, rel=1e-12)
    assert np.abs(f1 - f2).max() <= 1e-9 * np.abs(f1).max()


def test_fused_on_a_sheet_straddling_the_boundary_with_sheet_only_gravity():
    # a sheet disc centred on the x boundary (its bonds, triangles and hinges wrap), gravity
    # on the sheet only (the paper's variant), the indenter off the axis
    from mdfilm.mesh import hinges_of as _hinges

    lat = build_lattice(20, None, 0.0)
    c = np.array([lat.box[0] / 2, 0.0])
    d = lat.positions[:, :2] - c
    d -= lat.box * np.round(d / lat.box)
    sheet = (d ** 2).sum(1) <= 4.5 ** 2
    b_sheet = sheet[lat.bonds].all(1)
    t_sheet = sheet[lat.triangles].all(1)
    hinges = _hinges(lat.triangles, t_sheet)
    pos = rough_configuration(lat)
    terms = [Stretch(lat.bonds[b_sheet], 40.0), Bending(hinges, 1.0),
             LiquidSprings(lat.bonds[~b_sheet]), GravityLinear(np.flatnonzero(sheet), 0.3),
             TiltedGravity(lat.triangles[t_sheet], 0.2),
             Indenter(2.0, 80.0, depth=0.4, centre_xy=(lat.box[0] / 2 - 0.5, 1.0))]
    assert len(hinges) > 50
    fused = _compare(lat, terms, pos, 1)
    assert len(fused.plan()[2]) == 0


def test_bonds_the_stencil_cannot_represent_fall_back_to_scatter():
    lat = small_lattice(16, 5.0)
    pos = rough_configuration(lat)
    odd = np.vstack([lat.sheet_bonds, [[0, 5]]])  # not a nearest-neighbour pair
    dup = np.vstack([lat.liquid_bonds, lat.liquid_bonds[:3, ::-1]])  # listed twice
    hinge_dup = np.vstack([lat.hinges, lat.hinges[:2]])
    cw = lat.triangles.copy()
    cw[:5] = cw[:5, ::-1]  # clockwise: negative reference area, not a lattice triangle
    terms = [Stretch(odd, 20.0), LiquidSprings(dup), Bending(hinge_dup, 1.0),
             GravityLinear(np.concatenate([np.arange(lat.n), [3, 3]]), 0.1),
             TiltedGravity(cw, 0.1)]
    s = _compare(lat, terms, pos, 1, subsets=False)
    plan, used, rest = s.plan()
    assert {t.name for t in rest} == {"stretch", "liquid_springs", "bending", "tilted_gravity"}
    assert {t.name for t in used} == {"gravity_linear"}  # a member listed twice still fuses
    # a box that is not the lattice's: nothing fuses
    s2 = System(pos, lat.box * 1.01, terms, threads=1)
    assert s2.plan()[0] is None


def test_replaced_topology_rebuilds_the_plan():
    lat = small_lattice(16, 5.0)
    pos = rough_configuration(lat)
    st = Stretch(lat.sheet_bonds, 20.0)
    s = System(pos, lat.box, [st, LiquidSprings(lat.liquid_bonds)], threads=1)
    f = np.zeros_like(pos)
    s.compute(pos, f)
    st.bonds = np.ascontiguousarray(lat.sheet_bonds[: len(lat.sheet_bonds) // 2])
    s.compute(pos, f)
    ref = System(pos, lat.box, s.terms, threads=1, fused=False)
    fr = np.zeros_like(pos)
    ref.compute(pos, fr)
    assert np.abs(f - fr).max() <= 1e-12 * np.abs(fr).max()


@two_threads
def test_fused_forces_are_bitwise_the_same_for_any_thread_count():
    lat = small_lattice(24, 7.0)
    pos = rough_configuration(lat)
    terms = [t for t in all_terms(lat) if t.name in FUSABLE]
    out = []
    for threads in (1, 2):
        f = np.zeros_like(pos)
        System(pos, lat.box, terms, threads=threads).compute(pos, f)
        out.append(f)
    assert np.array_equal(out[0], out[1])


# ------------------------------------------------------------------------- integrator
@pytest.mark.parametrize("kind, ref", [("uniform", uniforms_pm), ("gaussian", normals)])
def test_noise_is_a_pure_function_of_seed_step_particle_component(kind, ref):
    from mdfilm.integrate import _baoab_bao_a

    n = 1001
    for nchunk in (1, 2, 3):
        x, v, f = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        # c1 = 0, sigma = 1, dt = 0: the velocity is the deviate itself
        _baoab_bao_a(x, v, f, 0.0, 1.0, 0.0, 1.0, 7, 11, True, False, nchunk, kind)
        assert np.array_equal(v.reshape(-1), ref(7, 11, 3 * n))


def test_uniform_noise_has_zero_mean_unit_variance():
    u = uniforms_pm(3, 4, 600_000)
    assert abs(u.mean()) < 5e-3 and u.var() == pytest.approx(1.0, abs=6e-3)
    assert np.abs(u).max() < np.sqrt(3.0)


@pytest.mark.parametrize("noise", ["uniform", "gaussian"])
def test_step_n_is_bitwise_n_single_steps(noise):
    lat = small_lattice(16, 5.0)
    x0 = rough_configuration(lat, xy=0.05, z=0.1)
    res = []
    for chunks in ([25], [1] * 25):
        terms = [t for t in all_terms(lat, indenter_depth=0.3)]
        s = System(x0, lat.box, terms, threads=1)
        integ = Langevin(s.compute, s.pos, s.vel, dt=0.2 / s.omega_max(), damping=0.5,
                         kT=1e-3, seed=9, noise=noise)
        for n in chunks:
            integ.step(n)
        res.append((s.pos.copy(), s.vel.copy(), integ.kinetic_energy(), integ.energy))
    assert np.array_equal(res[0][0], res[1][0]) and np.array_equal(res[0][1], res[1][1])
    assert res[0][2] == res[1][2] and res[0][3] == res[1][3]


def test_langevin_rejects_an_unknown_noise():
    lat = small_lattice(16, 5.0)
    s = System(lat.positions, lat.box, [Stretch(lat.sheet_bonds, 1.0)], threads=1)
    with pytest.raises(ValueError, match="noise"):
        Langevin(s.compute, s.pos, s.vel, noise="cauchy")
