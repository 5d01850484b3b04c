"""Engine benchmark: time one full step (every active term + the BAOAB integrator) of a film
scene at several sizes and thread counts.

The scene is built directly from :mod:`mdfilm.lattice` and the terms (no config, no run code)
and is the one :mod:`scripts.bench_vs_lammps` hands to LAMMPS: a periodic triangular lattice
in reduced units (lengths in ``a``, energies in ``gamma a^2``, mass 1), a sheet disc covering
:data:`SHEET_FRACTION` of the particles, and the terms

* stretch (``Y = 1000 gamma``), bending (``B = 1e-3 gamma a^2``), liquid springs (``gamma = 1``),
* linear gravity on every particle (``rho g = 1/16``: a capillary length of 4 ``a``),
* the spherical indenter (radius 2 ``a``, ``K = 4e4``, 0.5 ``a`` deep, on a particle),
* optionally self-contact with its neighbour list (``contact=True``),

integrated by BAOAB Langevin at ``dt = 0.5 / omega_max``, friction 0.25 and ``kT = 1e-6``
(uniform noise, as LAMMPS ``fix langevin``), from the flat lattice with a 1e-3 ``a`` random
height so that every term works. Times are medians over repeats after a warm-up; the machine
this was written on is shared, so quote medians and repeat.

Public API: :func:`bench_scene`, :func:`measure`, :func:`compile_times`, :func:`run`,
:func:`format_table`, :func:`stream_triad`.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

import numba as nb
import numpy as np
from numba import prange

from .forces.stencil import kernels as _S

SHEET_FRACTION = 0.2
YOUNGS_2D = 1000.0
BENDING = 1e-3
WEIGHT_DENSITY = 1.0 / 16.0
INDENTER_RADIUS = 2.0
INDENTER_STIFFNESS = 4.0e4
INDENTER_DEPTH = 0.5
MAX_FORCE = 100.0
DT_SAFETY = 0.5
DAMPING = 0.25
KT = 1e-6
SEED = 1
HEIGHT_NOISE = 1e-3
CONTACT_STRENGTH = 10.0
CONTACT_CUTOFF = 1.2
CONTACT_SKIN = 0.3


@dataclass
class BenchScene:
    """A benchmark scene: the lattice, the terms and the integrator settings."""

    lattice: object
    terms: list
    positions: np.ndarray
    dt_safety: float = DT_SAFETY
    damping: float = DAMPING
    kT: float = KT
    seed: int = SEED
    params: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.lattice.n

    def system(self, threads=None, fused=True):
        from .system import System

        return System(self.positions, self.lattice.box, self.terms, threads=threads,
                      is_sheet=self.lattice.is_sheet, fused=fused)

    def langevin(self, system, noise="uniform"):
        from .integrate import Langevin

        dt = self.dt_safety / system.omega_max()
        return Langevin(system.compute, system.pos, system.vel, mass=system.mass, dt=dt,
                        damping=self.damping, kT=self.kT, seed=self.seed,
                        force=system.force, noise=noise)


def lattice_columns(n_target: float) -> int:
    """Even column count whose lattice (``ny = 2 round(nx / sqrt 3)`` rows) holds about
    ``n_target`` particles."""
    nx = int(round(np.sqrt(float(n_target) * np.sqrt(3.0) / 2.0)))
    nx = max(8, nx + (nx % 2))
    return nx


def bench_scene(n_target: float = 5e4, sheet_fraction: float = SHEET_FRACTION,
                contact: bool = False) -> BenchScene:
    """The benchmark scene with about ``n_target`` particles (see the module docstring)."""
    from .forces import (Bending, Contact, GravityLinear, Indenter, LiquidSprings, Stretch)
    from .lattice import build_lattice

    nx = lattice_columns(n_target)
    from .lattice import rows_for_width

    ny = rows_for_width(nx)
    area = nx * ny * np.sqrt(3.0) / 2.0
    radius = float(np.sqrt(sheet_fraction * area / np.pi))
    lat = build_lattice(nx, ny, radius)
    sheet = np.flatnonzero(lat.is_sheet)
    terms = [Stretch(lat.sheet_bonds, YOUNGS_2D), Bending(lat.hinges, BENDING),
             LiquidSprings(lat.liquid_bonds, 1.0),
             GravityLinear(np.arange(lat.n), WEIGHT_DENSITY)]
    if contact:
        terms.append(Contact(sheet, lat.sheet_bonds, lat.box, CONTACT_STRENGTH, CONTACT_CUTOFF,
                             CONTACT_SKIN, n_particles=lat.n))
    terms.append(Indenter(INDENTER_RADIUS, INDENTER_STIFFNESS, depth=INDENTER_DEPTH,
                          max_force=MAX_FORCE))
    pos = lat.positions.copy()
    pos[:, 2] += HEIGHT_NOISE * np.random.default_rng(SEED).standard_normal(lat.n)
    params = {"nx": nx, "ny": ny, "film_radius": radius, "n_sheet": int(lat.n_sheet),
              "youngs_2d": YOUNGS_2D, "bending": BENDING, "surface_tension": 1.0,
              "weight_density": WEIGHT_DENSITY, "indenter_radius": INDENTER_RADIUS,
              "indenter_stiffness": INDENTER_STIFFNESS, "indenter_depth": INDENTER_DEPTH,
              "dt_safety": DT_SAFETY, "damping": DAMPING, "kT": KT, "contact": bool(contact)}
    return BenchScene(lat, terms, pos, params=params)


def _median_time(fn, repeats: int, inner: int) -> float:
    """Median over ``repeats`` of the wall time of ``inner`` calls of ``fn``, per call."""
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        ts.append((time.perf_counter() - t0) / inner)
    return float(np.median(ts))


def measure(scene: BenchScene, threads: int, steps: int = 50, repeats: int = 7,
            warmup: int = 20, per_term: bool = True, noise: str = "uniform",
            fused: bool = True) -> dict:
    """One benchmark record (see :func:`run` for the fields)."""
    import numba

    system = scene.system(threads=threads, fused=fused)
    integ = scene.langevin(system, noise=noise)
    n = system.n
    integ.step(warmup)
    t_step = _median_time(lambda: integ.step(steps), repeats, 1) / steps
    pos = system.pos
    out = np.zeros_like(pos)
    inner = max(1, steps // 2)
    system.compute(pos, out)
    t_force = _median_time(lambda: system.compute(pos, out), repeats, inner)
    terms = {}
    if per_term:
        for t in system.terms:
            system.compute(pos, out, [t])  # builds (and caches) this subset's plan
            tt = _median_time(lambda: system.compute(pos, out, [t]), repeats, inner)
            terms[t.name] = tt / n * 1e9
    plan, fused_terms, rest = system.plan()
    passes = None
    if per_term and threads == 1 and plan is not None and not rest:
        passes = profile_passes(scene, repeats=max(2, repeats // 2))
    rec = {
        "n_particles": int(n),
        "n_sheet": int(scene.lattice.n_sheet),
        "threads": int(system.threads),
        "threading_layer": numba.threading_layer(),
        "dtype": "float64",
        "noise": noise,
        "fused": [t.name for t in fused_terms],
        "scatter": [t.name for t in rest],
        "seconds_per_step": t_step,
        "particle_steps_per_s": n / t_step,
        "ns_per_particle_step": t_step / n * 1e9,
        "forces_ns_per_particle": t_force / n * 1e9,
        "integrator_ns_per_particle": max(t_step - t_force, 0.0) / n * 1e9,
        "terms": terms,
        "passes": passes,
        "bytes_per_particle": _bytes_per_particle(system, integ),
        "steps": int(steps),
        "repeats": int(repeats),
    }
    return rec


@nb.njit(cache=True)
def _pass_harness(which, pos, X, NU, ND, GU, GD, TG, F, BT, HM, trow, bc0, bc1, seg_ptr, segs,
                  gw, out, fp, nx, ny, reps):
    """Run one stage of the fused pass over every row ``reps`` times (serial), as
    :func:`mdfilm.forces.stencil.kernels.fused_forces` does, for :func:`profile_passes`."""
    S = _S
    Lx = fp[_S.P_LX]
    Ly = fp[_S.P_LY]
    iLx = 1.0 / Lx
    iLy = 1.0 / Ly
    half = ny // 2
    e = 0.0
    acc = np.zeros(5)
    dummy = np.zeros((1, 1, 3))
    ic = fp[_S.P_CX:_S.P_K + 1]
    for rep in range(reps):
        for R in range(ny):
            q = R + ny
            o = (R + half) % 2
            if which == 0:
                S._transpose_row(pos, X, nx, (q + 2) % ny, (q + 2) & 3)
            elif which == 1:
                S._bend_row(X, NU, ND, GU, GD, HM, trow, bc0, bc1, q + 1, ny, nx, half, Lx,
                            Ly, iLx, iLy, fp[_S.P_CB], 0)
            elif which == 2:
                e += S._bend_row(X, NU, ND, GU, GD, HM, trow, bc0, bc1, q, ny, nx, half, Lx,
                                 Ly, iLx, iLy, fp[_S.P_CB], 1)
            elif which == 3 or which == 4:
                for sg in range(seg_ptr[R], seg_ptr[R + 1]):
                    P0 = segs[sg, 0] + 1
                    P1 = segs[sg, 1] + 1
                    kind = segs[sg, 2]
                    if kind == 1 and which == 3:
                        e += S._liquid_run(X, F, TG, q & 3, (q + 1) & 3, (q - 1) & 3, o, P0,
                                           P1, fp[_S.P_KL], Lx, Ly, iLx, iLy)
                    elif kind == 2 and which == 4:
                        a, b = S._mixed_run_bend(X, BT, GU, GD, TG, F, q & 3, (q + 1) & 3,
                                                 (q - 1) & 3, R, q & 3, (q - 1) & 3, 0, 0, o,
                                                 P0, P1, fp[_S.P_KS], fp[_S.P_R0], fp[_S.P_KL], Lx, Ly,
                                                 iLx, iLy)
                        e += a + b
            elif which == 5:
                eg, hits = S._gravity_row(X, F, gw[R * nx:(R + 1) * nx], fp[_S.P_KG], q & 3, nx, ic,
                                          True, Lx, Ly, iLx, iLy)
                if hits > 0:
                    S._indenter_row(X, F, q & 3, nx, ic, Lx, Ly, iLx, iLy, acc)
            else:
                S._store_row(F, out, dummy, False, nx, R)
    return e


PASSES = ("positions -> SoA", "normals", "G (hinges)", "liquid bonds", "mixed bonds + bending",
          "gravity + indenter", "forces -> (N, 3)")


def profile_passes(scene: BenchScene, repeats: int = 5, inner: int | None = None) -> dict:
    """Serial cost of each stage of the fused force pass and of the integrator, in ns per
    particle of the whole system (minimum over ``repeats``: the stages run back to back on
    warm caches, so this is their compute cost, not a wall-clock share). Keys: the
    :data:`PASSES` labels, ``"integrator (BAOA)"``, ``"sum"``, ``"System.compute"``."""
    import numba

    from .integrate import _baoab_bao_a

    system = scene.system(threads=1)
    pos = system.pos
    out = np.zeros_like(pos)
    system.compute(pos, out)
    P = system.plan()[0]
    n = system.n
    inner = inner or max(2, int(2e6 // n))
    args = (pos, P.Xr[0], P.NUr[0], P.NDr[0], P.GUr[0], P.GDr[0], P.TGr[0], P.Fbuf[0], P.BT,
            P.HM,
            P.trow, P.bc0, P.bc1, P.seg_ptr, P.segs, P.gw, out, P.fp, P.nx, P.ny)
    res = {}
    for w, name in enumerate(PASSES):
        _pass_harness(w, *args, 1)
        best = min(_timed(lambda: _pass_harness(w, *args, inner)) for _ in range(repeats))
        res[name] = best / inner / n * 1e9
    numba.set_num_threads(1)
    x = pos.copy()
    vel = np.zeros_like(pos)
    f = np.zeros_like(pos)

    def bao():
        for s in range(inner):
            _baoab_bao_a(x, vel, f, 1e-3, 1.0, 0.99, 1e-3, 1, s, True, True, 1, "uniform")

    bao()
    res["integrator (BAOA)"] = min(_timed(bao) for _ in range(repeats)) / inner / n * 1e9
    res["sum"] = sum(res.values())
    res["System.compute"] = min(
        _timed(lambda: [system.compute(pos, out) for _ in range(inner)])
        for _ in range(repeats)) / inner / n * 1e9
    return res


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _bytes_per_particle(system, integ) -> float:
    """Resident bytes of the system, its terms, its fused plans and the integrator, per
    particle (the benchmark scene's lattice object is not counted: a run keeps it)."""
    total = system.memory_bytes()
    for a in (integ.f, integ.pos, integ.vel):
        if not any(a is b for b in (system.pos, system.vel, system.force)):
            total += a.nbytes
    return total / system.n


_COMPILE_SCRIPT = r"""
import json, time
t0 = time.perf_counter()
from mdfilm.bench import bench_scene
t1 = time.perf_counter()
sc = bench_scene(2000, contact={contact})
s = sc.system(threads={threads})
it = sc.langevin(s)
it.step(2)
t2 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "first_step_s": t2 - t1}}))
"""


def compile_times(cold: bool = True, threads: int | None = None, contact: bool = False,
                  timeout: float = 900.0) -> dict:
    """Seconds to the first step of a small scene in a fresh interpreter: ``cold`` with an
    empty temporary ``NUMBA_CACHE_DIR`` (every kernel compiled and cached), then ``cached``
    loading them from that cache (or from the default cache when ``cold`` is False)."""
    code = _COMPILE_SCRIPT.format(contact=bool(contact),
                                  threads=repr(threads) if threads else "None")
    res = {"cold": None, "cached": None}

    def once(env):
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, timeout=timeout)
        if p.returncode != 0:
            raise RuntimeError(f"compile-time probe failed: {p.stderr.strip()[-500:]}")
        return json.loads(p.stdout.strip().splitlines()[-1])

    env = dict(os.environ)
    if cold:
        with tempfile.TemporaryDirectory(prefix="mdfilm-numba-") as d:
            env["NUMBA_CACHE_DIR"] = d
            res["cold"] = once(env)["first_step_s"]
            r = once(env)
            res["cached"] = r["first_step_s"]
            res["import_s"] = r["import_s"]
    else:
        r = once(env)
        res["cached"] = r["first_step_s"]
        res["import_s"] = r["import_s"]
    return res


def stream_triad(n: int = 20_000_000, threads: int | None = None, repeats: int = 5) -> dict:
    """STREAM-like triad ``a = b + s c`` in numba (parallel, static chunks): sustained bandwidth
    in GB/s counting 24 bytes per element (no write-allocate correction), and the same in a
    cache-resident size (``n = 2e5``, 4.8 MB)."""
    import numba

    triad = _triad
    if threads:
        numba.set_num_threads(int(threads))
    out = {}
    for label, m in (("dram", int(n)), ("l3", 200_000)):
        a = np.zeros(m)
        b = np.ones(m)
        c = np.full(m, 2.0)
        nch = numba.get_num_threads()
        triad(a, b, c, 3.0, nch)
        inner = max(1, int(2e8 // m))
        t = _median_time(lambda: triad(a, b, c, 3.0, nch), repeats, inner)
        out[label + "_GBps"] = 24.0 * m / t / 1e9
    out["threads"] = numba.get_num_threads()
    return out


@nb.njit(parallel=True, cache=True, fastmath=True)
def _triad(a, b, c, s, nchunk):
    """``a = b + s c`` in ``nchunk`` static chunks."""
    n = a.shape[0]
    for k in prange(nchunk):
        lo = (k * n) // nchunk
        hi = ((k + 1) * n) // nchunk
        aa = a[lo:hi]
        bb = b[lo:hi]
        cc = c[lo:hi]
        for i in range(hi - lo):
            aa[i] = bb[i] + s * cc[i]


def run(sizes=(1e4, 1e5, 1e6), threads=None, steps: int | None = None, repeats: int = 7,
        per_term: bool = True, compile_time: bool = True, cold: bool = True,
        contact: bool = False, noise: str = "uniform", log=None) -> list[dict]:
    """Benchmark records, one per (size, thread count).

    Each record: ``n_particles, threads, dtype, particle_steps_per_s, ns_per_particle_step``
    (median of ``repeats`` timings of ``steps`` steps after a warm-up), ``terms``
    (``{name: ns per particle}`` of each term evaluated alone through ``System.compute``: it
    includes the fused pass's fixed cost of reading the positions and writing the forces),
    ``forces_ns_per_particle`` (all terms), ``integrator_ns_per_particle`` (the step minus
    the forces), ``passes`` (serial records only: :func:`profile_passes`, the cost of each
    stage of the fused pass and of the integrator), ``bytes_per_particle``, ``compile_s``
    (``cold``/``cached`` seconds to the first step in a fresh interpreter, see
    :func:`compile_times`) and the scene's parameters.
    """
    import numba

    if threads is None:
        threads = sorted({1, numba.config.NUMBA_NUM_THREADS})
    comp = compile_times(cold=cold, contact=contact) if compile_time else \
        {"cold": None, "cached": None}
    records = []
    for size in sizes:
        scene = bench_scene(size, contact=contact)
        n = scene.n
        nsteps = steps if steps else int(np.clip(4e6 / n, 5, 400))
        for th in threads:
            if log:
                log(f"N = {n}, threads = {th}: {nsteps} steps x {repeats} repeats ...")
            rec = measure(scene, th, steps=nsteps, repeats=repeats, per_term=per_term,
                          noise=noise, warmup=max(2, nsteps // 2))
            rec["compile_s"] = comp
            rec["scene"] = scene.params
            records.append(rec)
    return records


def format_table(records: list[dict]) -> str:
    """The records as a fixed-width table."""
    names = []
    for r in records:
        for k in r.get("terms", {}):
            if k not in names:
                names.append(k)
    from .forces import TERMS

    # each term's own column label (Term.label), else its name
    short = {k: TERMS[k].label or k for k in names if k in TERMS}
    head = (f"{'N':>9} {'thr':>3} {'dtype':>7} {'Mp-steps/s':>10} {'ns/p-step':>9} "
            f"{'forces':>7} {'integr':>7} " + " ".join(f"{short.get(k, k)[:7]:>7}"
                                                      for k in names) + f" {'B/p':>6}")
    lines = [head, "-" * len(head)]
    for r in records:
        terms = r.get("terms", {})
        lines.append(
            f"{r['n_particles']:>9d} {r['threads']:>3d} {r['dtype']:>7} "
            f"{r['particle_steps_per_s'] / 1e6:>10.1f} {r['ns_per_particle_step']:>9.2f} "
            f"{r['forces_ns_per_particle']:>7.2f} {r['integrator_ns_per_particle']:>7.2f} "
            + " ".join(f"{terms[k]:>7.2f}" if k in terms else f"{'-':>7}" for k in names)
            + f" {r['bytes_per_particle']:>6.0f}")
    if records and records[0].get("compile_s"):
        c = records[0]["compile_s"]
        cold = "n/a" if c.get("cold") is None else f"{c['cold']:.1f} s"
        cached = "n/a" if c.get("cached") is None else f"{c['cached']:.2f} s"
        lines.append(f"compile to first step: cold {cold}, from cache {cached} "
                     "(fresh interpreter, small scene)")
    lines.append("per-term columns: that term alone through System.compute (ns per particle, "
                 "including the fused pass's fixed cost); forces: all terms; integr: step - "
                 "forces")
    for r in records:
        if r.get("passes"):
            lines.append(f"serial stages at N = {r['n_particles']} (ns per particle): " +
                         ", ".join(f"{k} {v:.2f}" for k, v in r["passes"].items()))
    return "\n".join(lines)
