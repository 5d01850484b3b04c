"""Do threads ever hurt? 1 thread, 2 threads and the governor, idle and beside a busy process.

For each film size (the :func:`mdfilm.bench.bench_scene` scene: stretch, bending, liquid
springs, linear gravity, indenter; BAOAB Langevin) and each machine state — idle, and with one
competing busy process (a Python spin loop, started by this script) — it times Langevin steps
(one force evaluation each) with the thread count fixed at 1, fixed at 2, and chosen by
:class:`mdfilm.threads.ThreadGovernor` (``[run] threads = 0``, the default). The three are run
in alternating rounds so that drifts of the machine hit all three alike; the table gives the
median time per step and the ratio to 1 thread in the same state. The issue's target: the
default (governor) never more than 10 % slower than 1 thread.

    .venv/bin/python scripts/threads_bench.py --sizes 1e3 1e4 1e5 --out docs/threads_bench.json

Run it on an otherwise idle machine (the "idle" rows mean nothing otherwise).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from mdfilm.bench import bench_scene

MODES = ("1 thread", "2 threads", "governor")


def _system(scene, mode):
    from mdfilm.system import System

    threads = 1 if mode == "1 thread" else 2
    return System(scene.positions, scene.lattice.box, scene.terms, threads=threads,
                  is_sheet=scene.lattice.is_sheet, adaptive_threads=(mode == "governor"))


def _busy():
    """One competing busy process (a spin loop), as a neighbour's job would be."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def time_modes(n_target: float, busy: bool, seconds: float, rounds: int) -> dict:
    scene = bench_scene(n_target)
    runs = {}
    for mode in MODES:
        system = _system(scene, mode)
        integ = scene.langevin(system)
        integ.step(20)  # compile / warm up
        runs[mode] = (system, integ)
    # steps per timing so that one timing lasts about `seconds`
    t0 = time.perf_counter()
    runs["1 thread"][1].step(20)
    per = (time.perf_counter() - t0) / 20
    steps = max(20, int(seconds / max(per, 1e-7)))
    proc = _busy() if busy else None
    try:
        if proc is not None:
            time.sleep(0.5)
        ts = {m: [] for m in MODES}
        for _ in range(rounds):
            for mode in MODES:
                system, integ = runs[mode]
                t0 = time.perf_counter()
                integ.step(steps)
                ts[mode].append((time.perf_counter() - t0) / steps)
    finally:
        if proc is not None:
            proc.kill()
            proc.wait()
    med = {m: float(np.median(v)) for m, v in ts.items()}
    gov = runs["governor"][0].governor
    return {"n_particles": int(scene.n), "state": "busy neighbour" if busy else "idle",
            "steps_per_timing": steps, "rounds": rounds,
            "seconds_per_step": med, "spread": {m: [float(min(v)), float(max(v))]
                                                for m, v in ts.items()},
            "ratio_to_1_thread": {m: med[m] / med["1 thread"] for m in MODES},
            "governor": gov.describe() if gov is not None else "off"}


def table(records) -> str:
    lines = ["| N | machine | 1 thread (us/step) | 2 threads | governor | 2 threads / 1 | "
             "governor / 1 | governor's pick |",
             "|---|---|---|---|---|---|---|---|"]
    for r in records:
        s, q = r["seconds_per_step"], r["ratio_to_1_thread"]
        lines.append(f"| {r['n_particles']} | {r['state']} | {s['1 thread'] * 1e6:.1f} | "
                     f"{s['2 threads'] * 1e6:.1f} | {s['governor'] * 1e6:.1f} | "
                     f"{q['2 threads']:.2f} | {q['governor']:.2f} | {r['governor']} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", type=float, default=[1e3, 1e4, 1e5])
    ap.add_argument("--seconds", type=float, default=1.0, help="length of one timing")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", default=None, help="JSON file for the records")
    a = ap.parse_args(argv)
    if os.cpu_count() is None or os.cpu_count() < 2:
        print("needs 2 cores", file=sys.stderr)
        return 2
    records = []
    for n in a.sizes:
        for busy in (False, True):
            r = time_modes(n, busy, a.seconds, a.rounds)
            records.append(r)
            print(table([r]).splitlines()[-1], flush=True)
    print(table(records))
    if a.out:
        with open(a.out, "w") as fh:
            json.dump({"load_before": os.getloadavg(), "records": records}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
