#!/usr/bin/env python
"""The same small indentation in mdfilm and in stock LAMMPS (``mdfilm export-lammps``), force
curves compared.

The scene: a 1,152-particle film (R = 10 a = 4 l_c, l_c = 2.5 a, gamma/Y = 1e-3), indenter
radius 2 a, pushed to 3 mm (0.76 l_curv) by damped dynamics (``protocol.mode = "dynamic"``,
probe speed 2e-3 a/tau, damping and time step as mdfilm chooses them), linear gravity on the
whole interface, no contact. mdfilm runs it with :func:`mdfilm.run.run`; LAMMPS runs the
exported ``in.lammps`` (both at the same time, one core each). The force curves are compared
record by record (both record at the first step past each scheduled depth, so the depths are
the same to ~1e-12); the acceptance is 3% above the smallest depths (``--above``, default
0.02 l_c), where both codes are still in the start-up transient of the damped dynamics (the
relaxed flat states differ at the tolerance of their FIRE minimisers and the seeded
imperfections are drawn differently).

Usage::

    python scripts/compare_lammps.py [--out runs/compare_lammps] [--plot docs/lammps_vs_mdfilm.png]
                                     [--np N] [--speed 2e-3]

Exit status 0 when the curves agree within the tolerance, 1 otherwise, 2 without LAMMPS.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mdfilm.config import parse_config  # noqa: E402
from mdfilm.export_lammps import export_lammps, lammps_binary  # noqa: E402
from mdfilm.io.runfiles import read_force_csv  # noqa: E402

TOLERANCE = 0.03


def scene_config(speed: float = 2e-3, n_depths: int = 20, depth: float = 3.0e-3,
                 threads: int = 1):
    return parse_config({
        "film": {"radius": 10.0e-3, "thickness": 50e-6, "youngs_modulus": 1.44e6},
        "liquid": {"surface_tension": 0.072, "density": 1174.3},
        "domain": {"half_width": 15.5e-3, "spacing": 1.0e-3},
        "indenter": {"radius": 2.0e-3, "depth": depth},
        "physics": {"gravity": "linear", "contact": "off"},
        "protocol": {"mode": "dynamic", "n_depths": n_depths, "speed": speed},
        "run": {"threads": threads},
    }, source="scripts/compare_lammps.py")


def compare(out, plot=None, nproc: int = 1, speed: float = 2e-3, above_lc: float = 0.02,
            n_depths: int = 20, log=print) -> dict:
    """Run both codes into ``out/mdfilm`` and ``out/lammps``; return the comparison."""
    import mdfilm.run as mr

    lmp = lammps_binary()
    if lmp is None:
        raise RuntimeError("no LAMMPS binary (lmp, lmp_serial, lmp_mpi or $MDFILM_LMP)")
    out = Path(out)
    cfg = scene_config(speed=speed, n_depths=n_depths)
    ldir = out / "lammps"
    if ldir.exists():
        shutil.rmtree(ldir)
    exp = export_lammps(cfg, ldir)
    cmd = [lmp, "-in", "in.lammps", "-log", "log.lammps", "-screen", "none", "-nocite"]
    if nproc > 1:
        cmd = ["mpirun", "-np", str(nproc)] + cmd
    log(f"LAMMPS: {' '.join(cmd)} in {ldir}")
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ldir, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    log(f"mdfilm: dynamic run of {exp['model'].n} particles into {out / 'mdfilm'}")
    t1 = time.perf_counter()
    res = mr.run(cfg, out=out / "mdfilm", overwrite=True, quiet=True)
    wall_md = time.perf_counter() - t1
    _, err = proc.communicate()
    wall_lmp = _lammps_wall(ldir / "log.lammps", time.perf_counter() - t0)
    if proc.returncode != 0:
        raise RuntimeError(f"LAMMPS failed ({proc.returncode}): {err[-2000:]}; see "
                           f"{ldir / 'log.lammps'}")
    a = read_force_csv(out / "mdfilm" / "force.csv")
    b = read_force_csv(ldir / "force.csv")
    if len(a["depth"]) != len(b["depth"]):
        raise RuntimeError(f"mdfilm has {len(a['depth'])} records, LAMMPS {len(b['depth'])}")
    d = a["depth"]
    dd = float(np.abs(b["depth"] - d).max() / d.max())
    rel = b["force"] / a["force"] - 1.0
    lc = cfg.capillary_length
    sel = d >= above_lc * lc
    worst = float(np.abs(rel[sel]).max())
    energies = {}
    for c in a:
        if c.startswith("e_") and c in b:
            energies[c] = float(np.abs(b[c][sel] / a[c][sel] - 1).max())
    summary = {
        "particles": exp["model"].n, "terms": exp["model"].terms,
        "records": int(len(d)), "steps": int(b["step"][-1]),
        "dt": exp["model"].protocol["dt"], "speed": speed,
        "damping": exp["model"].protocol["damping"],
        "depth_max_rel_difference": dd,
        "above_depth": above_lc * lc, "records_compared": int(sel.sum()),
        "max_rel_force_difference_above": worst,
        "max_rel_force_difference_all": float(np.abs(rel).max()),
        "max_rel_energy_difference_above": energies,
        "rel_force_difference": [float(x) for x in rel],
        "depth": [float(x) for x in d], "force_mdfilm": [float(x) for x in a["force"]],
        "force_lammps": [float(x) for x in b["force"]],
        "wall_mdfilm": wall_md, "wall_lammps": wall_lmp, "lammps_nproc": nproc,
        "tolerance": TOLERANCE, "passed": bool(worst <= TOLERANCE),
    }
    (out / "comparison.json").write_text(json.dumps(summary, indent=1))
    if plot is not None:
        _plot(plot, d, a["force"], b["force"], rel, above_lc * lc, summary)
    return summary


def _lammps_wall(logfile: Path, fallback: float) -> float:
    """LAMMPS's own 'Total wall time: h:mm:ss' (the two codes run at the same time)."""
    try:
        for line in reversed(logfile.read_text().splitlines()):
            if line.startswith("Total wall time:"):
                h, m, sec = line.split(":", 1)[1].strip().split(":")
                return 3600 * int(h) + 60 * int(m) + int(sec)
    except (OSError, ValueError):
        pass
    return fallback


def _plot(path, d, fm, fl, rel, above, s) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(2, 1, figsize=(5.2, 6.0), sharex=True,
                                 gridspec_kw={"height_ratios": [2, 1]})
    ax.loglog(d * 1e3, fm * 1e3, "o", mfc="none", ms=7, label="mdfilm")
    ax.loglog(d * 1e3, fl * 1e3, "x", ms=6, label="LAMMPS (export-lammps)")
    ax.set_ylabel("force F [mN]")
    ax.legend(fontsize=8)
    ax.set_title(f"{s['particles']} particles, damped dynamics, linear gravity", fontsize=9)
    r = np.abs(rel)
    r = np.where(r > 0, r, 1e-16)
    bx.semilogy(d * 1e3, r, "k.-")
    bx.axhline(TOLERANCE, color="C3", ls="--", lw=1, label="3%")
    bx.axvline(above * 1e3, color="0.5", ls=":", lw=1, label="compared above")
    bx.set_xscale("log")
    bx.set_xlabel("depth [mm]")
    bx.set_ylabel("|F_LAMMPS / F_mdfilm - 1|")
    bx.legend(fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "runs" / "compare_lammps"))
    ap.add_argument("--plot", default=str(ROOT / "docs" / "lammps_vs_mdfilm.png"))
    ap.add_argument("--np", dest="nproc", type=int, default=1, help="LAMMPS MPI ranks")
    ap.add_argument("--speed", type=float, default=2e-3, help="probe speed [a/tau]")
    ap.add_argument("--above", type=float, default=0.02,
                    help="compare depths above this many capillary lengths")
    args = ap.parse_args(argv)
    if lammps_binary() is None:
        print("compare_lammps: no LAMMPS binary on PATH", file=sys.stderr)
        return 2
    s = compare(args.out, plot=args.plot, nproc=args.nproc, speed=args.speed,
                above_lc=args.above)
    print(f"{s['records']} records, {s['steps']} steps; depths equal to "
          f"{s['depth_max_rel_difference']:.1e}")
    for dep, r in zip(s["depth"], s["rel_force_difference"]):
        print(f"  depth {dep * 1e3:9.4f} mm   F_LAMMPS/F_mdfilm - 1 = {r:+.2e}")
    print(f"max |dF/F| above {s['above_depth'] * 1e3:.3g} mm ({s['records_compared']} records): "
          f"{s['max_rel_force_difference_above']:.2e} (tolerance {TOLERANCE:.0%}); over all "
          f"records {s['max_rel_force_difference_all']:.2e}")
    print("energies (max rel difference above): " + ", ".join(
        f"{k} {v:.1e}" for k, v in s["max_rel_energy_difference_above"].items()))
    print(f"wall time: mdfilm {s['wall_mdfilm']:.1f} s, LAMMPS {s['wall_lammps']:.1f} s "
          f"({s['lammps_nproc']} rank(s))")
    print(f"plot: {args.plot}" if args.plot else "")
    return 0 if s["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
