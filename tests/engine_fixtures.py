"""Small hand-built scenes for the engine tests (reduced units: a = 1, gamma = 1)."""
from __future__ import annotations

import numpy as np

from mdfilm.forces import (AreaLiquid, Bending, Contact, GravityLinear, Indenter, LiquidSprings,
                           SheetShape, Stretch, TensionField, TiltedGravity)
from mdfilm.lattice import build_lattice
from mdfilm.system import System


def all_terms(lat, youngs=50.0, bending=2.0, rho_g=0.1, contact_strength=10.0,
              contact_cutoff=1.2, indenter_depth=0.5, indenter_radius=1.5,
              indenter_stiffness=100.0):
    sheet = np.flatnonzero(lat.is_sheet)
    return [
        Stretch(lat.sheet_bonds, youngs),
        Bending(lat.hinges, bending),
        LiquidSprings(lat.liquid_bonds),
        GravityLinear(np.arange(lat.n), rho_g),
        TiltedGravity(lat.triangles, rho_g),
        Contact(sheet, lat.sheet_bonds, lat.box, contact_strength, contact_cutoff, 0.3,
                n_particles=lat.n),
        Indenter(indenter_radius, indenter_stiffness, depth=indenter_depth),
    ]


def continuum_terms(lat, youngs=50.0, regularization=0.05):
    """The continuum-limit models (issue 12), alternatives to stretch / liquid_springs: the
    force tests run them on the same hard scene as all_terms."""
    return [TensionField.from_lattice(lat, youngs), AreaLiquid.from_lattice(lat, regularization),
            SheetShape.from_mesh(lat, regularization)]


def rough_configuration(lat, seed=1, xy=0.12, z=0.6):
    """A perturbed lattice with large slopes (|dz| ~ a between neighbours), one sheet triangle
    flipped over (negative projected area), a non-bonded sheet pair well inside the contact
    cut-off, and the centre particle pushed into the indenter."""
    rng = np.random.default_rng(seed)
    pos = lat.positions.copy()
    pos[:, :2] += rng.uniform(-xy, xy, size=(lat.n, 2))
    pos[:, 2] += rng.uniform(-z, z, size=lat.n)
    c = lat.centre_index
    nx = lat.nx
    # second neighbour of the centre (same column, two rows up: sqrt(3) apart), pulled in to
    # 0.7 a horizontally and lifted 0.35 a above it: a non-bonded contact pair at ~0.78 a
    p = c + 2 * nx
    pos[p, :2] = pos[c, :2] + np.array([0.0, 0.7])
    pos[p, 2] = pos[c, 2] + 0.35
    # fold one sheet triangle: push a vertex of a triangle across its opposite edge
    q = c - 2 * nx - 1
    pos[q, 1] = lat.positions[q, 1] + 1.25
    pos[c, 2] = -0.2  # inside the indenter
    return pos


def fd_forces(system, pos, terms, idx=None, h=1e-6):
    """(forces, central-difference forces -dU/dx with step h) of ``terms``; the FD only for
    the particles ``idx`` (default all; zeros elsewhere)."""
    f = np.zeros_like(pos)
    system.compute(pos, f, terms)
    p = pos.copy()
    fd = np.zeros_like(pos)
    for i in (range(len(pos)) if idx is None else idx):
        for a in range(3):
            old = p[i, a]
            p[i, a] = old + h
            ep = system.energy_of(p, terms)
            p[i, a] = old - h
            em = system.energy_of(p, terms)
            p[i, a] = old
            fd[i, a] = -(ep - em) / (2 * h)
    return f, fd


def make_system(lat, terms, pos, threads=None):
    return System(pos, lat.box, terms, threads=threads, is_sheet=lat.is_sheet)


def small_lattice(nx=16, radius=5.0):
    return build_lattice(nx, None, film_radius=radius)
