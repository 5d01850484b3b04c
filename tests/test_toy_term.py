"""Adding a term is one module and one registry line (issue 15): a toy term, defined and
registered from this file alone, is decided, built, logged, used in forces and energies, gets
Hessian blocks and an omega bound, and is refused by the LAMMPS export with its reason.

The toy: a uniform vertical field on the sheet, ``U = f sum_sheet z_i`` (force ``-f`` along z
on every sheet particle): its Hessian is exactly zero and so is its stiffness bound.
"""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.config import ConfigError, parse_config
from mdfilm.forces import TERMS, Decision, Term, register, unregister
from mdfilm.precondition import block_jacobi
from mdfilm.scene import Scene

from run_configs import tiny_config

STRENGTH = 0.01  # gamma a per sheet particle


class UniformField(Term):
    """``U = f sum_i z_i`` over the sheet particles (reduced units)."""

    name = "uniform_field"
    internal = False
    calls: dict = {}

    def __init__(self, members, strength):
        self.members = np.asarray(members, np.int64)
        self.strength = float(strength)

    @classmethod
    def decide(cls, scene):
        on = scene.has_sheet
        return Decision(on, "a toy uniform field on the sheet" if on else "no sheet")

    @classmethod
    def build(cls, scene):
        return cls(np.flatnonzero(scene.lattice.is_sheet), STRENGTH)

    @classmethod
    def omega2_of(cls, params):
        return 0.0

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        fbuf[0, self.members, 2] -= self.strength
        return self.strength * float(pos[self.members, 2].sum())

    def omega2_bound(self):
        UniformField.calls["omega2_bound"] = UniformField.calls.get("omega2_bound", 0) + 1
        return 0.0  # a uniform force has no stiffness

    def hessian_blocks(self, pos, box, H):
        UniformField.calls["hessian_blocks"] = UniformField.calls.get("hessian_blocks", 0) + 1
        # exact: d^2 U / dr^2 = 0, nothing to add

    # lammps() is not defined: the base class refuses ("stock LAMMPS has no ... term")


@pytest.fixture
def registered():
    register(UniformField)
    UniformField.calls.clear()
    try:
        yield
    finally:
        unregister(UniformField.name)


@pytest.fixture
def cfg():
    # linear gravity: the only refusal left for the export is the toy's own
    return parse_config(tiny_config(physics={"gravity": "linear"}))


def test_toy_term_is_decided_built_logged_and_used(registered, cfg):
    assert list(TERMS)[-1] == "uniform_field"  # registry order = evaluation order
    scene = Scene.from_config(cfg)
    assert scene.decisions["uniform_field"].on
    assert any("uniform_field" in line and "toy uniform field" in line
               for line in scene.describe())
    system = scene.build_system(threads=1)
    toy = system.term("uniform_field")
    assert isinstance(toy, UniformField)
    pos = system.pos.copy()
    pos[:, 2] = 0.1 * np.random.default_rng(1).standard_normal(len(pos))
    f_all = np.zeros_like(pos)
    e_all = system.compute(pos, f_all)
    sheet = scene.lattice.is_sheet
    assert system.energies["uniform_field"] == pytest.approx(STRENGTH * pos[sheet, 2].sum(),
                                                             rel=1e-12)
    others = [t for t in system.terms if t is not toy]
    f_rest = np.zeros_like(pos)
    e_rest = system.compute(pos, f_rest, others)
    assert e_all - e_rest == pytest.approx(STRENGTH * pos[sheet, 2].sum(), rel=1e-9)
    d = f_all - f_rest
    assert np.allclose(d[sheet, 2], -STRENGTH, rtol=0, atol=1e-9)
    assert np.allclose(d[~sheet], 0.0, atol=1e-9) and np.allclose(d[:, :2], 0.0, atol=1e-9)


def test_toy_term_gets_hessian_blocks_and_omega_bound(registered, cfg):
    system = Scene.from_config(cfg).build_system(threads=1)
    w = system.omega_max()
    assert UniformField.calls.get("omega2_bound") == 1
    assert w == pytest.approx(np.sqrt(sum(t.omega2_bound() for t in system.terms
                                          if t.name != "uniform_field") / system.mass))
    P = block_jacobi(system)
    assert UniformField.calls.get("hessian_blocks") == 1
    assert np.isfinite(P).all()


def test_a_term_without_hessian_blocks_is_never_skipped(cfg):
    class NoBlocks(UniformField):
        name = "no_blocks"
        hessian_blocks = Term.hessian_blocks

    register(NoBlocks)
    try:
        system = Scene.from_config(cfg).build_system(threads=1)
        with pytest.raises(NotImplementedError, match="hessian_blocks"):
            block_jacobi(system)
    finally:
        unregister(NoBlocks.name)


def test_toy_term_is_refused_by_the_lammps_export(registered, cfg, tmp_path):
    from mdfilm.export_lammps import export_lammps

    with pytest.raises(ConfigError) as e:
        export_lammps(cfg, tmp_path / "out")
    msg = str(e.value)
    assert "uniform_field" in msg and "stock LAMMPS has no" in msg and "\n" not in msg
    assert not (tmp_path / "out" / "in.lammps").exists()


def test_registry_refuses_a_clash_and_cleans_up(registered):
    class Clash(UniformField):
        pass  # same name, another class

    with pytest.raises(ValueError, match="already registered"):
        register(Clash)
    unregister("uniform_field")
    assert "uniform_field" not in TERMS
