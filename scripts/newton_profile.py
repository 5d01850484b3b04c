"""Where the quasi-static solver's wall time goes: per-phase accumulators around one run.

Runs a config (a TOML file) with ``[protocol] solver`` set to ``fire`` or ``newton`` (one
thread) and wraps the pieces of :class:`mdfilm.newton.NewtonTR` and the protocol with
``time.perf_counter`` accumulators (cheap, unlike cProfile, which inflates pyamg's Python):

* ``forces_hvp``: force evaluations inside Hessian-vector products; ``forces_other``: every
  other force evaluation (trial steps, initial ones, FIRE's)
* ``pc_build``: preconditioner builds (stiff_hessian + pyamg setup); ``pc_apply``: V-cycles
* ``mnorm``: M-norm products in Steihaug; ``fallback``: FIRE after a failed Newton call
* ``predict``: the secant predictor; ``total``: the whole run (after the flat relaxation)

    NUMBA_NUM_THREADS=1 .venv/bin/python scripts/newton_profile.py examples/quickstart.toml \
        --solver newton --json /tmp/prof_newton.json [--n-depths 8] [--stop-after 5]

Writes per depth (depth, force, evaluations, wall) and the phase totals to ``--json``.
"""
from __future__ import annotations

import argparse
import json
import os
import time
import tomllib
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from mdfilm import newton as nw  # noqa: E402
from mdfilm import protocols as pr  # noqa: E402
from mdfilm.precondition import StiffPreconditioner  # noqa: E402
from mdfilm.config import parse_config  # noqa: E402
from mdfilm.scene import Scene  # noqa: E402
from mdfilm.simulation import Simulation  # noqa: E402


class Phases:
    """Accumulated wall time [s] and call counts per phase name."""

    def __init__(self):
        self.t: dict[str, float] = {}
        self.n: dict[str, int] = {}
        #: process CPU time [s] per phase: what a loaded machine inflates least
        self.cpu: dict[str, float] = {}
        self.in_hvp = False
        #: the Newton steps' trace (NewtonTR.trace entries) of the whole run
        self.trace: list = []

    def add(self, name: str, dt: float, dcpu: float = 0.0) -> None:
        self.t[name] = self.t.get(name, 0.0) + dt
        self.cpu[name] = self.cpu.get(name, 0.0) + dcpu
        self.n[name] = self.n.get(name, 0) + 1

    def wrap(self, obj, attr: str, name: str, flag: str | None = None) -> None:
        fn = getattr(obj, attr)

        def timed(*a, **k):
            if flag:
                setattr(self, flag, True)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*a, **k)
            finally:
                self.add(name, time.perf_counter() - t0, time.process_time() - c0)
                if flag:
                    setattr(self, flag, False)
        setattr(obj, attr, timed)


def instrument(sim: Simulation, ph: Phases, settings: dict | None = None) -> None:
    """Wrap the simulation's force function and the Newton solver's pieces (class level)."""
    forces = sim.forces

    def timed_forces(pos, out):
        t0, c0 = time.perf_counter(), time.process_time()
        e = forces(pos, out)
        ph.add("forces_hvp" if ph.in_hvp else "forces_other", time.perf_counter() - t0,
               time.process_time() - c0)
        return e
    sim.forces = timed_forces
    ph.wrap(nw.NewtonTR, "_hvp", "hvp", flag="in_hvp")
    ph.wrap(StiffPreconditioner, "build", "pc_build")
    ph.wrap(nw.NewtonTR, "_precond", "pc_apply")
    ph.wrap(StiffPreconditioner, "mnorm2", "mnorm")
    ph.wrap(nw.NewtonTR, "_steihaug", "steihaug")
    ph.wrap(nw.NewtonTR, "minimize", "newton")
    ph.wrap(pr.QuasiStatic, "predict", "predict")
    init = nw.NewtonTR.__init__

    def traced_init(self, *a, **k):
        init(self, *a, **k)
        self.trace = ph.trace
        for key, v in (settings or {}).items():  # "pc.rebuild_every" -> self.pc.rebuild_every
            obj, _, name = key.rpartition(".")
            target = getattr(self, obj) if obj else self
            cur = getattr(target, name)
            try:
                v = bool(int(v)) if isinstance(cur, bool) else type(cur)(v)
            except ValueError:
                pass  # a string option ("ew", "forward")
            setattr(target, name, v)
    nw.NewtonTR.__init__ = traced_init


def run(path: str, solver: str, n_depths: int | None, stop_after: int | None,
        settings: dict | None = None) -> dict:
    d = tomllib.loads(Path(path).read_text())
    d.setdefault("protocol", {})["solver"] = solver
    if n_depths:
        d["protocol"]["n_depths"] = n_depths
    d.setdefault("run", {})["threads"] = 1
    sim = Simulation(Scene.from_config(parse_config(d)), log=lambda m: None)
    ph = Phases()
    instrument(sim, ph, settings)
    if solver == "newton":
        orig = nw.NewtonRelax.minimize

        def relax_min(self):
            fire_min = self.fire.minimize

            def timed_fire():
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    return fire_min()
                finally:
                    ph.add("fallback", time.perf_counter() - t0, time.process_time() - c0)
            self.fire.minimize = timed_fire
            try:
                return orig(self)
            finally:
                del self.fire.minimize
        nw.NewtonRelax.minimize = relax_min
    t0 = time.perf_counter()
    sim.relax_flat()
    flat = {"wall": time.perf_counter() - t0, "phases_s": dict(ph.t), "calls": dict(ph.n),
            "n_iter": int(sim.step)}
    ph.t.clear()
    ph.n.clear()
    ph.cpu.clear()
    rows = []
    t_last = [time.perf_counter()]
    t0, c0 = t_last[0], time.process_time()

    def on_record(_s, rec):
        now = time.perf_counter()
        rows.append({"depth": rec.depth, "force": rec.force, "n_iter": int(rec.n_iter),
                     "wall": now - t_last[0], "converged": bool(rec.converged)})
        t_last[0] = now
        print(f"{solver} depth {rec.depth:.4f} F {rec.force:.6g} evals {rec.n_iter} "
              f"{rows[-1]['wall']:.2f} s", flush=True)
    sim.run(on_record=on_record, stop_after=stop_after)
    ph.add("total", time.perf_counter() - t0, time.process_time() - c0)
    return {"solver": solver, "config": path, "n": int(sim.system.n), "rows": rows,
            "settings": settings, "phases_s": ph.t, "phases_cpu_s": ph.cpu, "phase_calls": ph.n, "load": os.getloadavg(), "flat": flat,
            "trace": [list(map(lambda v: v if isinstance(v, str) else float(v), e))
                      for e in ph.trace]}


def report(r: dict) -> str:
    t = r["phases_s"]
    tot = t["total"]
    out = [f"{r['solver']} {r.get('settings') or ''}: N={r['n']}, {len(r['rows'])} depths, total {tot:.1f} s, "
           f"evals {sum(x['n_iter'] for x in r['rows'])}, load {r['load']}"]
    why: dict[str, list] = {}
    last = 0
    for e in r["trace"]:
        n_hv = int(e[1]) - last if int(e[1]) >= last else int(e[1])
        last = int(e[1])
        why.setdefault(e[0], []).append(n_hv)
    out.append("  Newton steps by how CG stopped (steps, H.v products): " + ", ".join(
        f"{k} {len(v)} ({sum(v)})" for k, v in why.items()))
    f = r["flat"]
    out.append(f"  flat relaxation (not in total): {f['wall']:.1f} s, {f['n_iter']} evals, "
               + ", ".join(f"{k} {v:.1f} s" for k, v in f["phases_s"].items()))
    c = r["phases_cpu_s"]
    out.append(f"  {'phase':13s} {'wall':>9s}    {'wall%':>5s}  {'cpu':>9s}    {'cpu%':>5s}")
    for k in sorted(t, key=t.get, reverse=True):
        out.append(f"  {k:13s} {t[k]:9.2f} s  {100 * t[k] / tot:5.1f} %  {c[k]:9.2f} s  "
                   f"{100 * c[k] / c['total']:5.1f} %  ({r['phase_calls'][k]} calls)")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("config")
    ap.add_argument("--solver", default="newton", choices=["fire", "newton"])
    ap.add_argument("--n-depths", type=int, default=None)
    ap.add_argument("--stop-after", type=int, default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="NewtonTR attributes after construction, e.g. reuse_precond=1 "
                         "pc.rebuild_every=20 forcing=0.3")
    a = ap.parse_args(argv)
    settings = dict(kv.split("=", 1) for kv in a.set)
    r = run(a.config, a.solver, a.n_depths, a.stop_after, settings)
    print(report(r), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(r, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
