#!/usr/bin/env python
"""mdfilm against LAMMPS on the same scene, same machine, same number of steps.

Builds the benchmark scene of :mod:`mdfilm.bench` (about 5e4 particles by default), writes it
as a LAMMPS data file and input script (self-contained here: stock styles only), and times
``--steps`` steps of each, alternating the two ``--rounds`` times so that both see the same
background load:

=================  ===================================================================
mdfilm             LAMMPS (29 Sep 2021, stock styles)
=================  ===================================================================
stretch            ``bond_style harmonic`` type 1, ``K = k/2``, ``r0 = 1``
liquid springs     ``bond_style harmonic`` type 2, ``K = k/2``, ``r0 = 0``
bending            ``dihedral_style harmonic``, ``K = C, d = +1, n = 1`` (atoms i j k l)
linear gravity     ``fix spring/self k_g z`` (reference z = 0)
indenter           ``fix indent K sphere 0 0 (R - depth) R``
BAOAB Langevin     ``fix langevin`` (same kT, damp = 1/friction) + ``fix nve``
=================  ===================================================================

No pair interactions (``pair_style none``; ``comm_modify cutoff`` keeps the bonded ghosts).
LAMMPS runs as ``mpirun -np 2 lmp`` (``--ranks``) when mpirun exists, else serial ``lmp``
(this build has no OPENMP package); nothing is installed. Before timing, the script checks
that the two models agree: the bond and dihedral energies of the same configuration from a
LAMMPS ``run 0`` against mdfilm's stretch + liquid-spring and bending energies.

Usage::

    .venv/bin/python scripts/bench_vs_lammps.py [--n 5e4] [--steps 1000] [--rounds 3]
        [--threads 2] [--ranks 2] [--json out.json]

Reports particle-steps per second of both (median over rounds and repeats) and the ratio.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mdfilm.bench import HEIGHT_NOISE, bench_scene  # noqa: E402


def lammps_command(ranks: int):
    """(argv prefix, description) to run LAMMPS, or (None, reason)."""
    lmp = shutil.which("lmp") or shutil.which("lmp_serial") or shutil.which("lmp_mpi")
    if lmp is None:
        return None, "no LAMMPS binary (lmp) on PATH"
    mpirun = shutil.which("mpirun")
    if ranks > 1 and mpirun:
        extra = ["--allow-run-as-root"] if hasattr(os, "geteuid") and os.geteuid() == 0 else []
        return [mpirun, *extra, "-np", str(ranks), lmp], f"mpirun -np {ranks} {lmp}"
    return [lmp], f"{lmp} (serial: no mpirun)" if ranks > 1 else f"{lmp} (serial)"


def write_data(path: Path, scene, flat: bool) -> None:
    """LAMMPS data file (atom_style molecular) of the scene; z = 0 when ``flat``."""
    lat = scene.lattice
    pos = scene.positions.copy()
    if flat:
        pos[:, 2] = 0.0
    st, bend, liq = (next(t for t in scene.terms if t.name == n)
                     for n in ("stretch", "bending", "liquid_springs"))
    Lx, Ly = lat.box
    n = lat.n
    bonds = np.concatenate([st.bonds, liq.bonds])
    btype = np.concatenate([np.ones(len(st.bonds), int), np.full(len(liq.bonds), 2)])
    hinges = bend.hinges
    with open(path, "w") as f:
        f.write("mdfilm benchmark scene (reduced units: a, gamma a^2, mass 1)\n\n")
        f.write(f"{n} atoms\n{len(bonds)} bonds\n{len(hinges)} dihedrals\n")
        f.write("2 atom types\n2 bond types\n1 dihedral types\n\n")
        f.write(f"{-Lx / 2:.17g} {Lx / 2:.17g} xlo xhi\n{-Ly / 2:.17g} {Ly / 2:.17g} ylo yhi\n")
        f.write("-100 100 zlo zhi\n\nMasses\n\n1 1.0\n2 1.0\n\nAtoms # molecular\n\n")
        ids = np.arange(1, n + 1)
        types = np.where(lat.is_sheet, 1, 2)
        # wrap into the box (LAMMPS wants atoms inside it; bonds use the minimum image)
        w = pos.copy()
        w[:, :2] -= lat.box * np.floor(w[:, :2] / lat.box + 0.5)
        np.savetxt(f, np.column_stack([ids, ids * 0 + 1, types, w]),
                   fmt=["%d", "%d", "%d", "%.17g", "%.17g", "%.17g"])
        f.write("\nBonds\n\n")
        np.savetxt(f, np.column_stack([np.arange(1, len(bonds) + 1), btype, bonds + 1]),
                   fmt="%d")
        f.write("\nDihedrals\n\n")
        np.savetxt(f, np.column_stack([np.arange(1, len(hinges) + 1),
                                       np.ones(len(hinges), int), hinges + 1]), fmt="%d")


def force_field(scene) -> list[str]:
    st, bend, liq, grav, ind = (next(t for t in scene.terms if t.name == n) for n in
                                ("stretch", "bending", "liquid_springs", "gravity_linear",
                                 "indenter"))
    return [
        "bond_style harmonic",
        f"bond_coeff 1 {st.k / 2:.17g} {st.rest_length:.17g}",
        f"bond_coeff 2 {liq.k / 2:.17g} 0.0",
        "dihedral_style harmonic",
        f"dihedral_coeff 1 {bend.C:.17g} 1 1",
        "pair_style none",
        "comm_modify cutoff 3.0",
        "neighbor 0.3 bin",
        "neigh_modify every 1 delay 0 check yes",
    ], grav, ind


def input_script(scene, data: str, dt: float, steps: int, repeats: int) -> str:
    ff, grav, ind = force_field(scene)
    cz = ind.radius - ind.depth
    lines = ["units lj", "atom_style molecular", "boundary p p f", f"read_data {data}", *ff,
             f"fix grav all spring/self {grav.kg:.17g} z",
             # the reference heights are z = 0 (the data file is flat); then the same small
             # random heights as mdfilm's start
             f"displace_atoms all random 0 0 {np.sqrt(3.0) * HEIGHT_NOISE:.6g} "
             f"{scene.seed + 1} units box",
             f"fix ind all indent {ind.stiffness:.17g} sphere {ind.cx:.17g} {ind.cy:.17g} "
             f"{cz:.17g} {ind.radius:.17g} units box",
             f"fix lang all langevin {scene.kT:.17g} {scene.kT:.17g} {1.0 / scene.damping:.17g} "
             f"{scene.seed + 12345}",
             "fix nve all nve",
             f"timestep {dt:.17g}",
             f"thermo {steps}",
             f"run {max(steps // 2, 10)}"]
    lines += [f"run {steps}"] * repeats
    return "\n".join(lines) + "\n"


def check_script(scene, data: str) -> str:
    ff, grav, ind = force_field(scene)
    return "\n".join(["units lj", "atom_style molecular", "boundary p p f",
                      f"read_data {data}", *ff,
                      "thermo_style custom step ebond edihed", "thermo_modify format float %.15g",
                      "run 0"]) + "\n"


def run_lammps(cmd, workdir: Path, script: str, timeout: float) -> str:
    (workdir / "in.bench").write_text(script)
    p = subprocess.run(cmd + ["-in", "in.bench", "-log", "none", "-nocite"], cwd=workdir,
                       capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        raise RuntimeError(f"LAMMPS failed ({p.returncode}): {p.stdout[-2000:]}{p.stderr[-2000:]}")
    return p.stdout


def loop_times(out: str):
    """(seconds, steps, atoms) of every ``Loop time`` line."""
    return [(float(a), int(b), int(c)) for a, b, c in
            re.findall(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) "
                       r"atoms", out)]


def check_models(scene, cmd, workdir: Path) -> dict:
    """Energies of the same (noisy) configuration: LAMMPS run 0 against mdfilm."""
    write_data(workdir / "data.check", scene, flat=False)
    out = run_lammps(cmd, workdir, check_script(scene, "data.check"), 600)
    m = re.search(r"^\s*Step\s+E_bond\s+E_dihed\s*\n\s*0\s+(\S+)\s+(\S+)", out, re.M)
    if not m:
        raise RuntimeError(f"cannot read the LAMMPS energies: {out[-1500:]}")
    e_bond, e_dih = float(m.group(1)), float(m.group(2))
    s = scene.system(threads=1)
    f = np.zeros_like(s.pos)
    s.compute(s.pos, f)
    n = scene.n
    ours_bond = s.energies["stretch"] + s.energies["liquid_springs"]
    ours_dih = s.energies["bending"]
    # LAMMPS thermo energies are per atom in lj units (thermo_modify norm yes by default)
    return {"lammps_ebond": e_bond * n, "lammps_edihed": e_dih * n,
            "mdfilm_bond": ours_bond, "mdfilm_bending": ours_dih,
            "bond_rel_diff": abs(e_bond * n - ours_bond) / abs(ours_bond),
            "dihedral_rel_diff": abs(e_dih * n - ours_dih) / max(abs(ours_dih), 1e-300)}


def time_mdfilm(scene, threads: int, steps: int, repeats: int, warm: bool) -> list[float]:
    s = scene.system(threads=threads)
    it = scene.langevin(s)
    if warm:
        it.step(max(steps // 2, 10))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        it.step(steps)
        ts.append(time.perf_counter() - t0)
    return ts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=float, default=5e4, help="approximate particle count")
    ap.add_argument("--steps", type=int, default=1000, help="steps per timed run")
    ap.add_argument("--repeats", type=int, default=2, help="timed runs per round and code")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds")
    ap.add_argument("--threads", type=int, default=2, help="mdfilm threads")
    ap.add_argument("--ranks", type=int, default=2, help="LAMMPS MPI ranks")
    ap.add_argument("--json", default=None, help="write the results to this file")
    ap.add_argument("--keep", default=None, help="keep the LAMMPS files in this directory")
    a = ap.parse_args(argv)

    scene = bench_scene(a.n)
    n = scene.n
    s0 = scene.system(threads=1)
    dt = scene.dt_safety / s0.omega_max()
    cmd, how = lammps_command(a.ranks)
    print(f"scene: {n} particles ({scene.lattice.n_sheet} sheet), dt = {dt:.4g}, "
          f"{a.steps} steps per run")
    res = {"n_particles": n, "steps": a.steps, "dt": dt, "mdfilm_threads": a.threads}
    work = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="mdfilm-lammps-"))
    work.mkdir(parents=True, exist_ok=True)
    if cmd is None:
        print(f"LAMMPS: not run ({how}); nothing is installed by this script")
        res["lammps"] = None
    else:
        print(f"LAMMPS: {how}")
        res["lammps_command"] = how
        chk = check_models(scene, cmd, work)
        res["model_check"] = chk
        print(f"model check (same configuration): bond energy rel. diff "
              f"{chk['bond_rel_diff']:.1e}, dihedral {chk['dihedral_rel_diff']:.1e}")
        write_data(work / "data.bench", scene, flat=True)
    md, lm = [], []
    for r in range(a.rounds):
        ts = time_mdfilm(scene, a.threads, a.steps, a.repeats, warm=True)
        md += [n * a.steps / t for t in ts]
        line = f"round {r + 1}: mdfilm {np.median(ts) / a.steps / n * 1e9:6.2f} ns/p-step"
        if cmd is not None:
            out = run_lammps(cmd, work, input_script(scene, "data.bench", dt, a.steps,
                                                     a.repeats), 3600)
            lt = loop_times(out)[1:]  # the first run is the warm-up
            lm += [atoms * steps / t for t, steps, atoms in lt]
            line += (f", LAMMPS {np.median([t for t, _, _ in lt]) / a.steps / n * 1e9:6.2f} "
                     "ns/p-step")
        print(line, flush=True)
    res["mdfilm_particle_steps_per_s"] = float(np.median(md))
    res["mdfilm_samples"] = md
    print(f"mdfilm ({a.threads} threads): {res['mdfilm_particle_steps_per_s']:.3g} "
          f"particle-steps/s (median of {len(md)})")
    if lm:
        res["lammps_particle_steps_per_s"] = float(np.median(lm))
        res["lammps_samples"] = lm
        res["ratio"] = res["mdfilm_particle_steps_per_s"] / res["lammps_particle_steps_per_s"]
        print(f"LAMMPS ({how}): {res['lammps_particle_steps_per_s']:.3g} particle-steps/s "
              f"(median of {len(lm)})")
        print(f"ratio mdfilm / LAMMPS = {res['ratio']:.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    if not a.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
