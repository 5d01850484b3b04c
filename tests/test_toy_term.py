"""Adding a term is one module and one registry line (issues 15, 23): a toy term, defined and
registered from this file alone, is decided, built, logged, used in forces and energies, gets
Hessian blocks and an omega bound, and is refused by the LAMMPS export with its reason; a
second toy declares its own ``[physics]`` switch, a stencil slot (it runs inside the fused
lattice pass) and its LAMMPS lines, with no change anywhere else.

The toy: a uniform vertical field on the sheet, ``U = f sum_sheet z_i`` (force ``-f`` along z
on every sheet particle): its Hessian is exactly zero and so is its stiffness bound.
"""
from __future__ import annotations

import dataclasses

import numba as nb
import numpy as np
import pytest

from mdfilm.config import ConfigError, Physics, parse_config
from mdfilm.forces import (TERMS, Decision, LammpsPart, StencilSlot, Term, physics_switches,
                           register, switch_value, unregister)
from mdfilm.forces.base import forced, lammps_number
from mdfilm.precondition import block_jacobi
from mdfilm.scene import Scene
from mdfilm.system import System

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


# ---------------------------------------------------------------------------------------------
# a toy with its own [physics] switch, a stencil slot and LAMMPS lines
@nb.njit(inline="always")
def _field_site(x, y, z, w, p):
    """The toy's energy and force on one sheet particle (``p[0] = f``, ``w`` its weight)."""
    return p[0] * w * z, 0.0, 0.0, -p[0] * w


class FusedField(UniformField):
    """:class:`UniformField` with a switch, fused into the lattice stencil, exported."""

    name = "fused_field"
    physics_switch = "fused_field"
    stencil = StencilSlot("site", params=("strength",), topology="members", site=_field_site)

    @classmethod
    def enabled(cls, config):
        return forced(switch_value(config, cls.physics_switch), cls.name)

    @classmethod
    def decide(cls, scene):
        return cls.enabled(scene.config) or super().decide(scene)

    @classmethod
    def lammps(cls, scene):
        # fix addforce's energy is -x . f = f z per sheet atom, the toy's
        f = lammps_number(-STRENGTH)

        def lines(acting):
            return ([f"fix             fused_field sheet addforce 0.0 0.0 {f}",
                     "fix_modify      fused_field energy yes", ""] if acting else [])

        return LammpsPart("fix addforce", {"f": STRENGTH}, "f_fused_field", section="fix",
                          lines=lines)


@dataclasses.dataclass(frozen=True)
class ToyPhysics(Physics):
    """A ``[physics]`` table carrying the toy's switch (as the config will, once it reads
    the switches terms declare: see the pending test below)."""

    fused_field: str = "auto"


def with_switch(cfg, value):
    return dataclasses.replace(cfg, physics=ToyPhysics(**dataclasses.asdict(cfg.physics),
                                                       fused_field=value))


@pytest.fixture
def fused_registered():
    register(FusedField)
    try:
        yield
    finally:
        unregister(FusedField.name)


def test_fused_toy_runs_in_the_stencil_as_on_its_scatter_kernel(fused_registered, cfg):
    scene = Scene.from_config(cfg)
    assert scene.decisions["fused_field"].on
    system = scene.build_system(threads=1)
    toy = system.term("fused_field")
    plan, fused, rest = system.plan()
    assert toy in fused and toy not in rest and "fused_field" in plan.terms
    pos = system.pos.copy()
    pos[:, 2] = 0.1 * np.random.default_rng(2).standard_normal(len(pos))
    ref = System(pos, system.box, system.terms, threads=1, fused=False)
    f_fused, f_ref = np.zeros_like(pos), np.zeros_like(pos)
    e_fused = system.compute(pos, f_fused)
    e_ref = ref.compute(pos, f_ref)
    scale = np.abs(f_ref).max()
    assert np.abs(f_fused - f_ref).max() <= 1e-12 * scale
    assert e_fused == pytest.approx(e_ref, rel=1e-12)
    sheet = scene.lattice.is_sheet
    assert system.energies["fused_field"] == pytest.approx(STRENGTH * pos[sheet, 2].sum(),
                                                           rel=1e-12)
    # the toy alone, fused: exactly its field
    f_toy = np.zeros_like(pos)
    system.compute(pos, f_toy, [toy])
    assert np.array_equal(f_toy[sheet, 2], np.full(sheet.sum(), -STRENGTH))
    assert not f_toy[~sheet].any() and not f_toy[:, :2].any()


def test_fused_toy_switch_is_its_own(fused_registered, cfg):
    off = Scene.from_config(with_switch(cfg, "off"))
    assert not off.decisions["fused_field"].on
    assert off.decisions["fused_field"].reason == "[physics] fused_field = 'off'"
    assert "fused_field" not in [t.name for t in off.build_terms()]
    on = Scene.from_config(with_switch(cfg, "on"))
    assert on.decisions["fused_field"].reason == "[physics] fused_field = 'on'"
    assert physics_switches()["fused_field"] is FusedField


def test_fused_toy_is_exported_with_its_lines(fused_registered, cfg, tmp_path):
    from mdfilm.export_lammps import export_lammps

    deck = export_lammps(cfg, tmp_path / "on")["input"].read_text()
    assert "fix             fused_field sheet addforce 0.0 0.0 -0.01\n" in deck
    assert "e_fused_field" in deck and "$(f_fused_field*v_Eu:%.12g)" in deck
    off = export_lammps(with_switch(cfg, "off"), tmp_path / "off")["input"].read_text()
    assert "fix             fused_field" not in off and "e_fused_field" not in off
    assert "#   off fused_field     [physics] fused_field = 'off'" in off  # the decision, logged


def test_config_accepts_a_term_declared_switch(fused_registered):
    cfg = parse_config(tiny_config(physics={"gravity": "linear", "fused_field": "off"}))
    assert not Scene.from_config(cfg).decisions["fused_field"].on
