"""Export a scene to stock LAMMPS: ``data.lammps`` (atoms and topology) and ``in.lammps``.

The exported model is mdfilm's, term by term, in mdfilm's reduced units (``units lj``: lengths
in ``a``, energies in ``gamma a^2``, forces in ``gamma a``, mass ``m = integrator.mass``, time
``tau``; see :mod:`mdfilm.units`). Every term maps onto one stock LAMMPS style:

=================  ==========================================  ====================================
mdfilm term        mdfilm energy (reduced)                      LAMMPS
=================  ==========================================  ====================================
stretch            ``k/2 (r - 1)^2``, ``k = (sqrt3/2) Y``        ``bond_style harmonic``, type 1:
                                                                 ``K = k/2 = (sqrt3/4) Y``, ``r0 = 1``
                                                                 (LAMMPS's ``E = K (r - r0)^2`` has
                                                                 no 1/2)
liquid_springs     ``k/2 r^2``, ``k = 1/sqrt3``                  ``bond_style harmonic``, type 2:
                                                                 ``K = 1/(2 sqrt3)``, ``r0 = 0``
bending            ``C (1 - n_a . n_b)``, ``C = (2/sqrt3) B``    ``dihedral_style harmonic``:
                                                                 ``K = C, d = +1, n = 1``, atoms
                                                                 written ``i j k l`` (see below)
gravity_linear     ``k_g/2 z^2``, ``k_g = (sqrt3/2) rho g``      ``fix spring/self k_g z`` with the
                                                                 reference at ``z = 0`` (its energy
                                                                 is ``K/2 dz^2``: same ``K``)
contact            ``A (1 + cos(pi r / r_c))``,                   ``pair_style soft``, ``A``,
                   ``A = K_c r_c / pi``                          cut-off ``r_c``, sheet-sheet only;
                                                                 ``special_bonds lj 0 1 1``
indenter           ``K/3 (R_i - r)^3``                            ``fix indent K sphere`` (``units
                                                                 box``), centre ``z = R_i - depth``
=================  ==========================================  ====================================

Bending sign convention. mdfilm's hinge ``(i, j, k, l)`` has the shared edge ``j-k`` and the
triangles ``(i, j, k)`` and ``(l, k, j)``, counter-clockwise (normals ``n_a``, ``n_b`` equal
when flat). LAMMPS's dihedral ``i1 i2 i3 i4`` has the central bond ``i2-i3`` and
``cos(phi) = a.b/|a||b|`` with ``a = (x1 - x2) x (x2 - x3)`` and ``b = (x4 - x3) x (x2 - x3)``
(``phi = 180 deg`` is *trans*: ``i1`` and ``i4`` on opposite sides of the bond, a flat hinge).
Written as ``i1 i2 i3 i4 = i j k l``, ``a`` is parallel to ``n_a`` and ``b`` antiparallel to
``n_b``, so ``cos(phi) = -n_a . n_b`` exactly and ``K [1 + cos(phi)] = C (1 - n_a . n_b)``: zero
for the flat sheet, ``C (1 - cos theta)`` for a hinge folded by ``theta`` either way (``n = 1``
makes the sign of ``phi`` irrelevant). ``tests/test_lammps.py`` checks this on a hand-made
hinge at several angles and on a perturbed lattice.

Exclusions. mdfilm's contact excludes exactly the sheet-bonded pairs. LAMMPS builds its 1-2
list from *all* bonds (liquid springs included) and ``special_bonds lj/coul 0.0 1.0 1.0``
removes only the 1-2 pairs; 1-3 and 1-4 pairs (counted through bonds; dihedrals add nothing
while ``special_bonds dihedral no``, the default) keep their full weight. The extra 1-2 pairs
from liquid springs involve a liquid atom, which interacts with nothing (``neigh_modify
exclude type 1 2`` and ``type 2 2``; ``pair_coeff`` zero), so the pair sets are identical.

Each term translates itself (:meth:`~mdfilm.forces.base.Term.lammps`: its style, coefficients
and energy expression); a term stock LAMMPS lacks raises
:class:`~mdfilm.forces.base.LammpsRefusal`, and a scene that needs it is refused with a
:class:`~mdfilm.config.ConfigError` naming its switch (tilted-triangle gravity: set
``physics.gravity`` to ``"linear"``).

Two details of mdfilm's protocol are approximated, not copied: mdfilm removes the mean in-plane
force (holding the film's centre of mass in x and y); the export zeroes the in-plane momentum
every step (``fix momentum``), the same constraint at rest. mdfilm integrates with BAOAB; the
export uses ``fix langevin`` + ``fix nve`` with the same friction rate (``damp = 1/damping``)
and temperature, and LAMMPS's FIRE (``min_modify norm max``, the same tolerance) for the
quasi-static mode. The seeded imperfection is ``displace_atoms random`` (uniform, with the same
standard deviation) rather than mdfilm's normal draw.

Public API: :func:`build_model`, :func:`export_lammps`, :func:`write_data`,
:func:`input_script`, :func:`check_script`, :func:`read_dump`, :func:`lammps_binary`,
:func:`lammps_parts`.
"""
from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ConfigError, load_config

from .forces import TERMS
from .forces._kernels import SQRT3
from .forces.base import LammpsRefusal

#: atom types and molecule ids written to data.lammps
TYPE_SHEET, TYPE_LIQUID = 1, 2
MOL_SHEET, MOL_LIQUID, MOL_EDGE = 1, 2, 3

#: offset added to integrator.seed for LAMMPS's random generators (which need seeds > 0)
SEED_OFFSET = 4_928_459


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------

@dataclass
class LammpsModel:
    """Everything written to ``data.lammps`` and ``in.lammps`` (reduced units).

    Built by :func:`build_model`; topology indices are 0-based here and written 1-based.
    """

    terms: list                      #: active mdfilm terms, in mdfilm's order
    positions: np.ndarray            #: (N, 3), wrapped into the box in x and y
    box: tuple                       #: (xlo, xhi, ylo, yhi, zlo, zhi)
    types: np.ndarray                #: (N,) 1 sheet, 2 liquid
    mols: np.ndarray                 #: (N,) 1 sheet, 2 liquid, 3 sheet edge ring
    bonds: np.ndarray                #: (nb, 2)
    bond_types: np.ndarray           #: (nb,) 1 sheet bond (stretch), 2 liquid spring
    dihedrals: np.ndarray            #: (nd, 4) mdfilm hinges (i, j, k, l)
    mass: float = 1.0
    parts: dict = field(default_factory=dict)    #: per-term LammpsPart (lines, coefficients)
    coeffs: dict = field(default_factory=dict)   #: per-term LAMMPS coefficients
    styles: dict = field(default_factory=dict)   #: per-term LAMMPS style (header lines)
    energies: dict = field(default_factory=dict)  #: per-term thermo energy expression
    protocol: dict = field(default_factory=dict)  #: protocol numbers (reduced)
    units: dict = field(default_factory=dict)    #: SI value of one reduced unit
    title: str = "mdfilm export"
    notes: list = field(default_factory=list)    #: comment lines for in.lammps

    @property
    def n(self) -> int:
        return len(self.positions)

    @property
    def probe(self) -> str | None:
        """The name of the probe (the term whose part is in the ``"probe"`` section)."""
        return next((t for t in self.terms if t in self.parts
                     and self.parts[t].section == "probe"), None)


def lammps_parts(scene) -> dict:
    """``{name: LammpsPart}`` of every registered term stock LAMMPS has (inactive ones too:
    the force field writes their coefficients as zeros so a term can be isolated); an active
    term that refuses raises :class:`~mdfilm.config.ConfigError` naming its switch."""
    parts = {}
    for name, cls in TERMS.items():
        try:
            parts[name] = cls.lammps(scene)
        except LammpsRefusal as r:
            if scene.decisions[name].on:
                cfg = scene.config
                key = r.key or f"physics.{name}"
                value = r.value if r.key else "on"
                raise ConfigError(key, value, r.expected, source=cfg.source,
                                  problem=r.reason, hint=r.hint) from None
    return parts


def build_model(config, positions=None) -> LammpsModel:
    """The LAMMPS model of a config (a :class:`~mdfilm.config.Config` or a path).

    Parameters
    ----------
    config : Config or path
    positions : (N, 3) array, optional
        Positions in reduced units (default: the flat lattice); a perturbed state for
        cross-checks. Written as is: linear gravity's reference stays ``z = 0``.

    Raises
    ------
    ConfigError
        For a bad config, or a scene that needs a term stock LAMMPS lacks.
    """
    from .scene import Scene

    cfg = load_config(config) if isinstance(config, (str, os.PathLike)) else config
    scene = Scene.from_config(cfg)
    parts = lammps_parts(scene)
    lat = scene.lattice
    terms = scene.active
    ig, pr = cfg.integrator, cfg.protocol

    pos = lat.positions.copy() if positions is None else np.array(positions, dtype=np.float64)
    if pos.shape != lat.positions.shape:
        raise ValueError(f"positions must have shape {lat.positions.shape}, got {pos.shape}")
    Lx, Ly = float(lat.box[0]), float(lat.box[1])
    xlo, ylo = -0.5 * Lx, -0.5 * Ly
    pos[:, 0] -= Lx * np.floor((pos[:, 0] - xlo) / Lx)
    pos[:, 1] -= Ly * np.floor((pos[:, 1] - ylo) / Ly)
    # z is not periodic (boundary f): room for the deepest indentation and the perturbations
    depth = scene.max_depth
    zlo = min(-(2.0 * depth + scene.indenter_radius + 10.0), float(pos[:, 2].min()) - 10.0)
    zhi = max(depth + 10.0, float(pos[:, 2].max()) + 10.0)

    types = np.where(lat.is_sheet, TYPE_SHEET, TYPE_LIQUID).astype(np.int64)
    mols = np.where(lat.is_sheet, MOL_SHEET, MOL_LIQUID).astype(np.int64)
    mols[lat.edge_ring] = MOL_EDGE
    bonds = lat.bonds
    bond_types = np.where(lat.bond_is_sheet, 1, 2).astype(np.int64)
    # the dihedrals the scene's terms add (each term's part says which)
    dih = [np.asarray(p.dihedrals, np.int64).reshape(-1, 4) for name, p in parts.items()
           if name in terms and p.dihedrals is not None]
    dihedrals = np.concatenate(dih) if dih else np.zeros((0, 4), dtype=np.int64)

    coeffs = {name: part.coeffs for name, part in parts.items()}
    # time step as mdfilm chooses it: omega_max from the terms' own bounds, as System does
    w = math.sqrt(sum(TERMS[name].omega2_enabled(scene) for name in terms) / ig.mass)
    dt, _ = scene.time_step(w)
    load = scene.depth_schedule()
    protocol = {
        "mode": pr.mode, "dt": float(dt), "omega_max": w,
        "damping": float(scene.damping()), "kT": float(ig.temperature),
        "speed": float(scene.speed()), "seed": int(ig.seed) + SEED_OFFSET,
        "load": np.asarray(load, dtype=np.float64), "unload": bool(pr.unload),
        "ftol": float(pr.relax_ftol), "max_iter": int(pr.relax_max_iter),
        "imperfection": float(pr.imperfection),
        # mdfilm's FIRE starts at dt = 0.5/omega_max with dt_max = 1/omega_max
        "fire_dt": 0.5 / w, "fire_tmax": 2.0,
    }
    u = scene.units
    units = {"length": u.length, "energy": u.energy, "force": u.force,
             "tension": u.tension, "volume": u.volume, "spacing": u.spacing,
             "surface_tension": u.surface_tension}
    notes = scene.describe()
    title = (f"mdfilm export of {cfg.source or '<config>'}: {lat.n} particles "
             f"({lat.n_sheet} sheet), reduced units (a = {u.spacing:.6g} m, "
             f"gamma = {u.surface_tension:.6g} N/m)")
    return LammpsModel(terms=terms, positions=pos, box=(xlo, -xlo, ylo, -ylo, zlo, zhi),
                       types=types, mols=mols, bonds=bonds, bond_types=bond_types,
                       dihedrals=dihedrals, mass=float(ig.mass), parts=parts, coeffs=coeffs,
                       styles={n: p.style for n, p in parts.items()},
                       energies={n: p.energy for n, p in parts.items() if p.energy},
                       protocol=protocol, units=units, title=title, notes=notes)


# ---------------------------------------------------------------------------------------------
# data.lammps
# ---------------------------------------------------------------------------------------------

def _write_ints(f, arr, chunk=200_000) -> None:
    """Rows of integers, space separated (chunked %-formatting: far faster than savetxt)."""
    arr = np.asarray(arr, dtype=np.int64)
    if not len(arr):
        return
    row = " ".join(["%d"] * arr.shape[1]) + "\n"
    for lo in range(0, len(arr), chunk):
        part = arr[lo:lo + chunk]
        f.write((row * len(part)) % tuple(part.ravel().tolist()))


def write_data(path, positions, box, types, bonds=(), bond_types=(), dihedrals=(),
               mols=None, masses=(1.0, 1.0), n_bond_types=2, n_dihedral_types=1,
               title="mdfilm export") -> Path:
    """Write a LAMMPS data file (``atom_style molecular``), coordinates at full precision.

    ``bonds`` and ``dihedrals`` are 0-based index arrays (written 1-based); ``box`` is
    ``(xlo, xhi, ylo, yhi, zlo, zhi)``.
    """
    path = Path(path)
    pos = np.asarray(positions, dtype=np.float64)
    n = len(pos)
    types = np.asarray(types, dtype=np.int64)
    mols = np.ones(n, dtype=np.int64) if mols is None else np.asarray(mols, dtype=np.int64)
    bonds = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
    bond_types = np.asarray(bond_types, dtype=np.int64).reshape(-1)
    dih = np.asarray(dihedrals, dtype=np.int64).reshape(-1, 4)
    ntypes = len(masses)
    with open(path, "w") as f:
        f.write(f"{title}\n\n")
        f.write(f"{n} atoms\n{ntypes} atom types\n")
        f.write(f"{len(bonds)} bonds\n{n_bond_types} bond types\n")
        if len(dih):
            f.write(f"{len(dih)} dihedrals\n{n_dihedral_types} dihedral types\n")
        xlo, xhi, ylo, yhi, zlo, zhi = (float(v) for v in box)
        f.write(f"\n{xlo!r} {xhi!r} xlo xhi\n{ylo!r} {yhi!r} ylo yhi\n"
                f"{zlo!r} {zhi!r} zlo zhi\n")
        f.write("\nMasses\n\n")
        for t, m in enumerate(masses, start=1):
            f.write(f"{t} {float(m)!r}\n")
        f.write("\nAtoms # molecular\n\n")
        ids = np.arange(1, n + 1)
        _write_atoms(f, ids, mols, types, pos)  # repr: every double round-trips exactly
        if len(bonds):
            f.write("\nBonds\n\n")
            _write_ints(f, np.column_stack([np.arange(1, len(bonds) + 1), bond_types,
                                            bonds + 1]))
        if len(dih):
            f.write("\nDihedrals\n\n")
            _write_ints(f, np.column_stack([np.arange(1, len(dih) + 1),
                                            np.ones(len(dih), dtype=np.int64), dih + 1]))
    return path


def _write_atoms(f, ids, mols, types, pos, chunk=200_000) -> None:
    for lo in range(0, len(ids), chunk):
        hi = min(lo + chunk, len(ids))
        lines = [f"{i} {m} {t} {x!r} {y!r} {z!r}" for i, m, t, x, y, z in
                 zip(ids[lo:hi].tolist(), mols[lo:hi].tolist(), types[lo:hi].tolist(),
                     pos[lo:hi, 0].tolist(), pos[lo:hi, 1].tolist(), pos[lo:hi, 2].tolist())]
        f.write("\n".join(lines))
        f.write("\n")


# ---------------------------------------------------------------------------------------------
# in.lammps
# ---------------------------------------------------------------------------------------------

def _g(x: float) -> str:
    """A float for an input script, exact (repr round-trips)."""
    return repr(float(x))


def _section(m: LammpsModel, section: str, terms) -> list[str]:
    """The lines of one section of the force field (:class:`~mdfilm.forces.base.LammpsPart`):
    its parts' lines (acting: in ``terms``), after the shared head of a style the parts share;
    the first idle lines of its parts when none writes a line."""
    parts = [(name, p) for name, p in m.parts.items()
             if p.section == section and (name in m.terms or not p.present_only)]
    body = [line for name, p in parts for line in p.lines(name in terms)]
    if not body:
        return list(next((p.idle for _, p in parts if p.idle), ()))
    heads = [p for _, p in parts if p.head]
    if heads:
        labels = " and ".join(p.label for p in heads)
        body = [f"# {labels}: {heads[0].head[0]}", *heads[0].head[1:]] + body
    return body


def force_field_lines(m: LammpsModel, terms=None, data_file="data.lammps") -> list[str]:
    """Setup and force field: units, box, atoms, then each term's lines by section (bonds,
    dihedrals, pairs, fixes; :class:`~mdfilm.forces.base.LammpsPart`).

    ``terms`` (default: the model's) selects the terms that act; the others are present with
    zero coefficients (bonds, dihedrals) or absent (pair, fixes), so a term can be isolated.
    """
    terms = list(m.terms if terms is None else terms)
    # ghosts must cover every atom of a dihedral owned by its 2nd atom (j-l ~ sqrt3 flat)
    # and every bond partner, with room for strong deformations; and each acting term's reach
    comm = max([4.0] + [p.comm for name, p in m.parts.items() if name in terms])
    L = [
        "units           lj",
        "atom_style      molecular",
        "boundary        p p f",
        "special_bonds   lj/coul 0.0 1.0 1.0   # only 1-2 (bonded) pairs are excluded",
        f"read_data       {data_file}",
        "",
        f"group           sheet type {TYPE_SHEET}",
        f"group           liquid type {TYPE_LIQUID}",
        f"group           edge molecule {MOL_EDGE}",
        "",
    ]
    L += _section(m, "bond", terms)
    dihedral = _section(m, "dihedral", terms)
    if dihedral:
        L += [""] + dihedral
    L.append("")
    L += _section(m, "pair", terms)
    L += [f"comm_modify     cutoff {_g(comm)}", ""]
    L += _section(m, "fix", terms)
    return L


def _probe_lines(m: LammpsModel, depth_expr: str) -> list[str]:
    """The probe's lines at the depth expression ``depth_expr`` (none without a probe)."""
    return m.parts[m.probe].lines(depth_expr) if m.probe else []


def _probe_force(m: LammpsModel) -> str:
    """The thermo expression of the probe's force on the film (z)."""
    return m.parts[m.probe].force


def _volume_group(m: LammpsModel) -> str:
    """The atoms whose heights give the lifted volume: the gravity term's group, else all."""
    g = next((TERMS[t] for t in m.terms if t in TERMS and TERMS[t].is_gravity
              and t in m.parts), None)
    return (m.parts[g.name].group or "all") if g is not None else "all"


def _energy_columns(m: LammpsModel) -> list[tuple[str, str]]:
    """(column, reduced-energy expression) per active term, in mdfilm's order."""
    return [(f"e_{t}", m.energies[t]) for t in m.terms if t in m.energies]


def input_script(m: LammpsModel, data_file="data.lammps", force_file="force.csv") -> str:
    """The production ``in.lammps``: relax flat, seed the imperfection, indent, record."""
    u = m.units
    p = m.protocol
    a, Fu, Eu = u["length"], u["force"], u["energy"]
    H = [
        f"# {m.title}",
        "#",
        "# Units: LAMMPS 'units lj' carrying mdfilm's reduced units (docs/LAMMPS.md):",
        f"#   length 1 = a       = {a!r} m",
        f"#   energy 1 = gamma a^2 = {Eu!r} J",
        f"#   force  1 = gamma a   = {Fu!r} N",
        f"#   tension 1 = gamma    = {u['tension']!r} N/m",
        f"#   mass 1 per particle = {m.mass!r} (fictitious), time 1 = tau (fictitious); only",
        "#   quasi-static equilibria are physical. force.csv is written in SI (step, time in",
        "#   tau or relaxation count, depth m, force N, e_<term> J, volume m^3, edge_radius m).",
        "#",
        "# Run:  lmp -in in.lammps        or   mpirun -np N lmp -in in.lammps",
        "#",
        "# Terms (mdfilm -> LAMMPS):",
    ]
    for t in m.terms:
        H.append(f"#   {t:<15s} -> {m.styles[t]}")
    H.append("# mdfilm's decisions for this scene:")
    H += [f"# {line}" for line in m.notes]
    H.append("")
    L = H + force_field_lines(m, data_file=data_file)
    L += [f"mass            * {_g(m.mass)}", ""]
    L += ["# SI conversion", f"variable        a equal {_g(a)}", f"variable        Fu equal {_g(Fu)}",
          f"variable        Eu equal {_g(Eu)}", ""]
    L += _probe_lines(m, "0.0")
    L += ["",
          "# observables: stretch energy = sheet-sheet bonds; volume = -(sqrt3/2) sum z",
          "compute         bl sheet bond/local engpot",
          "compute         estretch sheet reduce sum c_bl",
          f"compute         zsum {_volume_group(m)} reduce sum z",
          "variable        rxy atom sqrt(x*x+y*y)",
          "compute         redge edge reduce ave v_rxy",
          f"thermo_style    custom step time v_depth {_probe_force(m)} pe ebond edihed epair "
          "c_estretch c_zsum c_redge fmax",
          "thermo_modify   norm no flush yes",
          "thermo          1000",
          ""]
    # the record line (SI), as mdfilm run's force.csv
    cols = ["step", "time", "depth", "force"] + [c for c, _ in _energy_columns(m)] + \
        ["volume", "edge_radius", "phase"]
    tcol = "step" if p["mode"] != "dynamic" else "time"
    vals = ["$(step)", f"$({tcol}:%.10g)", "$(v_depth*v_a:%.12g)",
            f"$({_probe_force(m)}*v_Fu:%.12g)"]
    vals += [f"$({e}*v_Eu:%.12g)" for _, e in _energy_columns(m)]
    vals += ["$(-0.86602540378443865*c_zsum*v_a^3:%.12g)", "$(c_redge*v_a:%.12g)",
             "${phase}"]
    record = f'print           "{",".join(vals)}" append {force_file} screen no'
    L += [f'print           "{",".join(cols)}" file {force_file} screen no', ""]
    # flat relaxation with the probe touching, then the imperfection
    L += ["# relax the flat start (FIRE, max per-atom force below relax_ftol), probe at depth 0",
          f"timestep        {_g(p['fire_dt'])}",
          "min_style       fire",
          f"min_modify      norm max tmax {_g(p['fire_tmax'])}",
          f"minimize        0.0 {_g(p['ftol'])} {p['max_iter']} {10 * p['max_iter']}"]
    if p["imperfection"] > 0:
        L += ["# seeded imperfection: uniform z noise with std imperfection (mdfilm: normal)",
              f"displace_atoms  sheet random 0.0 0.0 {_g(p['imperfection'] * SQRT3)} "
              f"{p['seed']} units box"]
    L += ["reset_timestep  0", ""]
    load = p["load"]
    if p["mode"] == "dynamic":
        L += _dynamic_lines(m, load, record)
    else:
        L += _quasistatic_lines(m, load, record)
    return "\n".join(L) + "\n"


def _steps_for(depths, rate, start_step, start_depth, sign) -> list[int]:
    """Steps at which the probe, moving from start_depth at ``rate`` per step, first reaches
    each depth (mdfilm's dynamic protocol records at the first step past each target)."""
    out = []
    for d in depths:
        s = max(int(math.ceil(sign * (d - start_depth) / rate)), 0)
        while sign * (start_depth + sign * rate * s - d) < 0:
            s += 1
        while s > 0 and sign * (start_depth + sign * rate * (s - 1) - d) >= 0:
            s -= 1
        out.append(start_step + max(s, 1))
    return out


def _dynamic_lines(m, load, record) -> list[str]:
    p = m.protocol
    rate = p["speed"] * p["dt"]
    L = ["# damped dynamics: the probe moves down at constant speed from depth 0",
         f"timestep        {_g(p['dt'])}",
         "velocity        all set 0.0 0.0 0.0",
         f"variable        speed equal {_g(p['speed'])}",
         "variable        depth equal v_speed*dt*step",
         "fix             nve all nve"]
    if p["damping"] > 0:
        L.append(f"fix             langevin all langevin {_g(p['kT'])} {_g(p['kT'])} "
                 f"{_g(1.0 / p['damping'])} {p['seed']} zero yes")
    L += ["fix             momentum all momentum 1 linear 1 1 0   # mdfilm holds the film's "
          "xy centre of mass",
          f"thermo          {max(1, int(round(0.02 * _steps_for([load[-1]], rate, 0, 0.0, 1)[0])))}",
          ""]
    steps = _steps_for(load, rate, 0, 0.0, 1)
    L += ["variable        phase string load"]
    L += _loop("load", steps, record)
    if p["unload"]:
        s_turn = steps[-1]
        d_turn = rate * s_turn
        back = load[::-1][1:]
        steps_u = _steps_for(back, rate, s_turn, d_turn, -1)
        L += ["# unloading: back up at the same speed from the deepest record",
              f"variable        depth equal {_g(d_turn)}-v_speed*dt*(step-{s_turn})",
              "variable        phase string unload"]
        L += _loop("unload", steps_u, record)
    return L


def _loop(name, steps, record) -> list[str]:
    lst = " ".join(str(s) for s in steps)
    return [f"variable        s_{name} index {lst}",
            f"label           {name}",
            f"run             ${{s_{name}}} upto post no",
            record,
            f"next            s_{name}",
            f"jump            SELF {name}",
            ""]


#: largest probe move between two quasi-static minimisations, in units of max(R_i, a): LAMMPS
#: has no predictor, so the film under the probe starts where it was and a move of Delta
#: pushes it Delta deep into the sphere (mdfilm splits moves at 0.2 with its predictor)
QS_MAX_MOVE = 0.1


def quasistatic_depths(m: LammpsModel) -> tuple[list[float], list[int]]:
    """The quasi-static depth sequence with unrecorded sub-steps: (depths, record flags,
    phases)."""
    p = m.protocol
    load = list(p["load"])
    targets = load + (load[::-1][1:] if p["unload"] else [])
    hmax = QS_MAX_MOVE * max(m.parts[m.probe].size, 1.0)
    depths, flags, phases = [], [], []
    d = 0.0
    for k, t in enumerate(targets):
        n = max(1, int(math.ceil(abs(t - d) / hmax - 1e-12)))
        for q in range(1, n + 1):
            depths.append(d + (t - d) * q / n)
            flags.append(1 if q == n else 0)
            phases.append("load" if k < len(load) else "unload")
        d = t
    return depths, flags, phases


def _quasistatic_lines(m, load, record) -> list[str]:
    p = m.protocol
    depths, flags, phases = quasistatic_depths(m)
    return ["# quasi-static: at each depth, FIRE to mechanical equilibrium (warm start); moves",
            f"# longer than {QS_MAX_MOVE} max(R_i, a) go in unrecorded sub-steps (rq = 0)",
            f"variable        dq index {' '.join(_g(d) for d in depths)}",
            f"variable        rq index {' '.join(str(f) for f in flags)}",
            f"variable        phase index {' '.join(phases)}",
            "label           qs",
            "variable        depth equal ${dq}",
            f"minimize        0.0 {_g(p['ftol'])} {p['max_iter']} {10 * p['max_iter']}",
            f"if              \"${{rq}} > 0\" then '{record}'",
            "next            dq rq phase",
            "jump            SELF qs",
            ""]


# ---------------------------------------------------------------------------------------------
# Cross-check input: each term alone, zero steps, energies and forces at full precision
# ---------------------------------------------------------------------------------------------

def check_script(m: LammpsModel, depth: float, data_file="data.lammps",
                 prefix="check") -> str:
    """An input that evaluates, at the data file's positions and the given indenter depth,
    each active term alone (``run 0``; ``<prefix>_<term>.dump`` forces, energy printed as
    ``ENERGY <term> <value>``) and then all terms together (``<prefix>_all.dump`` and one
    ``STYLE <name> <value>`` line per energy column of force.csv). Everything at %.17g."""
    L = []
    blocks = [(t, [t]) for t in m.terms] + [("all", list(m.terms))]
    for name, terms in blocks:
        L += ["clear", f"# ---- {name}"]
        L += force_field_lines(m, terms=terms, data_file=data_file)
        L += [f"mass            * {_g(m.mass)}"]
        if m.probe in terms:
            L += _probe_lines(m, _g(depth))
        L += ["compute         bl sheet bond/local engpot",
              "compute         estretch sheet reduce sum c_bl",
              "thermo_style    custom step pe ebond edihed epair c_estretch",
              "thermo_modify   norm no format float %.17g",
              "run             0 post no",
              f"write_dump      all custom {prefix}_{name}.dump id fx fy fz modify sort id "
              "format float %.17g",
              f'print           "ENERGY {name} $(pe:%.17g)"']
        if name == "all":
            for col, e in _energy_columns(m):
                L.append(f'print           "STYLE {col} $({e}:%.17g)"')
            if m.probe in terms:
                L.append(f'print           "STYLE {m.probe}_force '
                         f'$({_probe_force(m)}:%.17g)"')
    return "\n".join(L) + "\n"


def read_dump(path) -> np.ndarray:
    """Per-atom columns after the id of a ``write_dump ... custom id ...`` file, sorted by
    id: an (N, k) array."""
    with open(path) as f:
        lines = f.read().splitlines()
    i = next(k for k, s in enumerate(lines) if s.startswith("ITEM: ATOMS"))
    data = np.loadtxt(lines[i + 1:], ndmin=2)
    order = np.argsort(data[:, 0])
    return data[order, 1:]


def lammps_binary() -> str | None:
    """The LAMMPS executable on PATH (``$MDFILM_LMP`` first), or None."""
    env = os.environ.get("MDFILM_LMP")
    if env and shutil.which(env):
        return shutil.which(env)
    for name in ("lmp", "lmp_serial", "lmp_mpi", "lammps"):
        p = shutil.which(name)
        if p:
            return p
    return None


# ---------------------------------------------------------------------------------------------
# The export
# ---------------------------------------------------------------------------------------------

def export_lammps(config, out_dir, positions=None) -> dict:
    """Write ``out_dir/data.lammps`` and ``out_dir/in.lammps`` for a config (or path).

    Returns ``{"data": Path, "input": Path, "model": LammpsModel}``. Raises
    :class:`~mdfilm.config.ConfigError` for a bad config or an unsupported term.
    """
    m = build_model(config, positions=positions)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = write_data(out / "data.lammps", m.positions, m.box, m.types, m.bonds,
                      m.bond_types, m.dihedrals, mols=m.mols, masses=(m.mass, m.mass),
                      title=m.title)
    inp = out / "in.lammps"
    inp.write_text(input_script(m))
    return {"data": data, "input": inp, "model": m}
