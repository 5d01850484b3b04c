"""``mdfilm export-lammps CONFIG DIR``: the same scene as stock LAMMPS input (a thin layer over
:func:`mdfilm.export_lammps.export_lammps`)."""
from __future__ import annotations

import click

from ._errors import EXIT_FAILED, EXIT_USAGE, one_line_usage
from ._errors import OneLineError as _Error

_OneLineUsage = one_line_usage("export-lammps")


HELP = """Write DIR/data.lammps and DIR/in.lammps: the scene of CONFIG in stock LAMMPS, in
mdfilm's reduced units (units lj; in.lammps's header gives the SI conversion).

\b
Term by term: sheet bonds and liquid springs -> bond_style harmonic (types 1, 2), bending ->
dihedral_style harmonic, linear gravity -> fix spring/self z, contact -> pair_style soft
(sheet pairs, bonded pairs excluded), indenter -> fix indent sphere. The protocol follows
[protocol] mode: dynamic -> fix langevin + fix nve with the probe moving at constant speed;
quasistatic -> FIRE minimisation at each depth. LAMMPS writes DIR/force.csv (SI,
step,time,depth,force,e_<term>...,volume,edge_radius,phase) like mdfilm run.

\b
Run it:  cd DIR && lmp -in in.lammps     (or mpirun -np N lmp -in in.lammps)

\b
Tilted-triangle gravity has no stock LAMMPS equivalent: such a scene is refused (set
physics.gravity = "linear"). Exit status: 0 written, 2 bad config or arguments (one line on
stderr naming the key), 1 failure while writing.
"""


@click.command("export-lammps", cls=_OneLineUsage, help=HELP,
               short_help="Write the scene as a LAMMPS input (data.lammps, in.lammps).")
@click.argument("config", metavar="CONFIG")
@click.argument("out_dir", metavar="DIR")
def export_lammps(config, out_dir):
    from pathlib import Path

    from mdfilm.config import ConfigError
    from mdfilm.export_lammps import export_lammps as api

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise _Error(f"DIR = {out_dir}: not a directory")
    try:
        res = api(config, out)
    except ConfigError as e:
        raise _Error(str(e), EXIT_USAGE) from None
    except OSError as e:
        raise _Error(f"{out_dir}: cannot write the LAMMPS files ({e.strerror or e})",
                     EXIT_FAILED) from None
    m = res["model"]
    click.echo(f"mdfilm: wrote {res['data']} ({m.n} atoms, {len(m.bonds)} bonds, "
               f"{len(m.dihedrals)} dihedrals) and {res['input']} ({m.protocol['mode']}; "
               f"terms: {', '.join(m.terms)})")
    click.echo(f"run it:  cd {out} && lmp -in in.lammps   (or mpirun -np N lmp -in in.lammps)")
