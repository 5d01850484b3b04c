"""The header of ``run.log`` and the ``parameters`` group of ``trajectory.h5``: what a run is
(versions, threads, scales, box, terms and why, time step, estimates), for :mod:`mdfilm.run`.

Every function takes the run object ``r`` of :mod:`mdfilm.run` (``r.cfg``, ``r.scene``,
``r.sim``, ``r.log``, ...).
"""
from __future__ import annotations

import os
import platform
import time as _time

import numpy as np

from .. import __version__
from ..config import AUTO
from . import runfiles as rf
from . import walltime as wt


def versions() -> dict:
    import h5py
    import numba

    return {"mdfilm": __version__, "numba": numba.__version__, "numpy": np.__version__,
            "h5py": h5py.__version__, "hdf5": h5py.version.hdf5_version,
            "python": platform.python_version()}


def fmt_m(x: float) -> str:
    if not np.isfinite(x):
        return "nan"
    ax = abs(x)
    if ax >= 1e-3 or ax == 0:
        return f"{x * 1e3:.4g} mm"
    if ax >= 1e-6:
        return f"{x * 1e6:.4g} um"
    return f"{x:.4g} m"


def memory_estimate(sim) -> tuple[float, float]:
    """(bytes per particle, total bytes): the arrays of the system, its terms, the lattice and
    the integrator's work arrays, plus one trajectory frame."""
    sys_ = sim.system
    total = int(sys_.memory_bytes())  # its arrays, its terms', the fused plan
    lat = sim.scene.lattice
    total += sum(v.nbytes for v in {id(v): v for v in vars(lat).values()
                                    if isinstance(v, np.ndarray)}.values())
    n = sys_.n
    total += 2 * n * 3 * 8    # the integrator's velocity/force work arrays
    total += 2 * n * 3 * 8    # the trajectory frame and the last good state
    total += sum(t.pending_bytes() for t in sys_.terms)  # e.g. a neighbour list, once built
    return total / max(n, 1), float(total)


# ---------------------------------------------------------------------------------------------
# run.log's header
# ---------------------------------------------------------------------------------------------

def write_header(r, ck) -> None:
    """The header of ``run.log`` (and the console); sets ``r.threading_layer``, ``r.scales``
    and ``r.est_wall``."""
    from ..presets import describe as describe_preset

    cfg, L = r.cfg, r.log
    v = versions()
    L.line(f"mdfilm {v['mdfilm']}: run of {r.config_path or '<config object>'} -> {r.out}")
    L.line(f"  python {v['python']}, numpy {v['numpy']}, numba {v['numba']}, h5py "
           f"{v['h5py']} (HDF5 {v['hdf5']}), on {platform.node()} pid {os.getpid()}")
    for w in cfg.warnings:
        L.warning(w)
    for ln in describe_preset(cfg):
        L.line(ln)
    t_iter = _time_forces(r, ck)
    _scales(r)
    _box(r)
    _numerics(r)
    _estimate(r, ck, t_iter)


def _time_forces(r, ck) -> float:
    """Force evaluations: the first compiles (or loads) the kernels and makes
    numba.threading_layer() valid (it is only defined after a parallel kernel ran); then the
    cost of one evaluation and of one FIRE iteration, warm, median of batches
    (:func:`mdfilm.io.walltime.time_iteration`). Returns the seconds per iteration."""
    import numba

    sim, L, cfg = r.sim, r.log, r.cfg
    L.line("evaluating the forces (the first run of a fresh install compiles the kernels, "
           "~30 s)...")
    pos = sim.system.pos.copy()
    scratch = np.zeros_like(pos)
    t0 = _time.perf_counter()
    sim.system.compute(pos, scratch)
    t_first = _time.perf_counter() - t0
    t_force, t_iter = wt.time_iteration(sim)
    r.t_force, r.t_iter = t_force, t_iter
    try:
        layer = numba.threading_layer()
    except Exception as e:  # pragma: no cover - "not initialised" on odd builds
        layer = f"unknown ({e})"
    r.threading_layer = layer
    gov = ("; a thread governor picks 1 or all of them, measured while the run goes "
           "([run] threads = 0)" if getattr(sim.system, "governor", None) else "")
    L.line(f"  threads: {sim.system.threads} (numba threading layer {layer}, "
           f"NUMBA_NUM_THREADS = {numba.config.NUMBA_NUM_THREADS}{gov}); first evaluation "
           f"{t_first:.2f} s, then {t_force * 1e3:.3g} ms per force evaluation, "
           f"{t_iter * 1e3:.3g} ms per FIRE iteration (warm, median of 5 batches)")
    if ck is not None and ck.threads != sim.system.threads:
        L.warning(f"resuming with {sim.system.threads} threads, the checkpoint ran with "
                  f"{ck.threads}: the force sums are split per thread, so the result will "
                  "not be bit-identical to an uninterrupted run")
    if cfg.run.threads and cfg.run.threads > sim.system.threads and \
            r.threads_arg is None and ck is None:
        L.warning(f"run.threads = {cfg.run.threads}: only {sim.system.threads} threads "
                  "available")
    return t_iter


def _scales(r) -> None:
    cfg, L = r.cfg, r.log
    try:
        s = cfg.scales
        ds = s.delta_star
        L.line(f"  scales: l_c = {fmt_m(s.capillary_length)}, l_curv = "
               f"{fmt_m(s.curvature_length)}, eps = B rho g/gamma^2 = {s.bendability:.3g}"
               f", gamma/Y = {s.gamma_over_Y:.3g}, R/l_c = {s.R_over_lc:.3g}")
        L.line(f"          delta_* = {fmt_m(ds[0])} - {fmt_m(ds[1])}, delta_** = "
               f"{fmt_m(s.delta_2star)}, delta_*** = {fmt_m(s.delta_3star)}; max depth "
               f"{fmt_m(cfg.indenter.depth)} = {cfg.indenter.depth / s.curvature_length:.3g}"
               " l_curv")
        r.scales = s
    except (ImportError, AttributeError) as e:
        L.line(f"  scales: theory unavailable ({type(e).__name__}: {e}); l_c = "
               f"{fmt_m(cfg.capillary_length)}, l_curv = {fmt_m(cfg.curvature_length)}")
        r.scales = None
    except Exception as e:  # a theory bug must not stop a run
        L.line(f"  scales: theory unavailable ({type(e).__name__}: {e})")
        r.scales = None


def _box(r) -> None:
    cfg, L, units, lat = r.cfg, r.log, r.scene.units, r.scene.lattice
    Lx, Ly = (float(x) * units.length for x in lat.box)
    req = 2.0 * cfg.domain.half_width
    if lat.uniform:
        grid = f"lattice {lat.nx} x {lat.ny}, spacing a = {fmt_m(units.length)}"
    else:
        grid = (f"graded mesh, {len(lat.triangles)} triangles, element size "
                f"{fmt_m(float(lat.rest_length.min()) * units.length)} to "
                f"{fmt_m(float(lat.rest_length.max()) * units.length)}, unit a = "
                f"{fmt_m(units.length)}")
    L.line(f"  box: Lx x Ly = {fmt_m(Lx)} x {fmt_m(Ly)} (requested 2 half_width = "
           f"{fmt_m(req)}; {grid}, periodic in x and y)")
    L.line(f"  particles: {lat.n} ({lat.n_sheet} sheet, {lat.n - lat.n_sheet} liquid); "
           f"film radius {fmt_m(cfg.film.radius)} = {cfg.film.radius / units.length:.3g} a")
    bpp, tot = memory_estimate(r.sim)
    L.line(f"  memory: ~{bpp:.0f} bytes/particle x {lat.n} = {rf.human_bytes(tot)}")
    L.line(f"  units: length a = {units.length:.6g} m, energy gamma a^2 = "
           f"{units.energy:.6g} J, force gamma a = {units.force:.6g} N (engine's reduced "
           "units; every output is SI)")


def _numerics(r) -> None:
    cfg, scene, sim, L = r.cfg, r.scene, r.sim, r.log
    units, p = scene.units, cfg.protocol
    w = sim.system.omega_max()
    L.line(f"  time step: dt = {sim.dt:.4g} tau "
           f"({'auto' if cfg.integrator.dt == AUTO else 'explicit'}), stability limit "
           f"2/omega_max = {sim.dt_limit:.4g} tau (omega_max = {w:.4g}/tau, omega_max dt = "
           f"{w * sim.dt:.3g})")
    sched = np.asarray(sim.schedule[:sim.n_load]) * units.length
    L.line(f"  protocol: {p.mode}, {len(sim.schedule)} records ({sim.n_load} loading"
           f"{', unloading' if p.unload else ''}), depths {fmt_m(sched[0])} to "
           f"{fmt_m(sched[-1])} ({p.spacing_rule}); a frame every "
           f"{cfg.output.trajectory_every} records; checkpoints every "
           f"{cfg.output.checkpoint_every:g} s (inside a depth too)")
    if p.mode == "dynamic":
        ramp = (f" (speed_ramp: x depth/{fmt_m(sched[0])} beyond {fmt_m(sched[0])})"
                if p.speed_ramp else "")
        L.line(f"  dynamics: speed {scene.speed():.4g} a/tau{ramp}, damping "
               f"{scene.damping():.4g}/tau, kT = {cfg.integrator.temperature:g} gamma a^2")
    else:
        backend = ""
        if p.newton_preconditioner == "direct":
            from ..precondition import direct_backend

            backend = f", {direct_backend()}"
        how = {"fire": "FIRE", "sequenced": "FIRE after coarse lattices",
               "newton": f"Newton ({p.newton_preconditioner}-preconditioned trust region"
                         f"{backend})"}
        how = how.get(p.solver, p.solver)
        fallback = "FIRE fallback with " if p.solver == "newton" else ""
        masses = "" if p.preconditioner == "none" else f", {fallback}{p.preconditioner} masses"
        L.line(f"  relaxation: {how}{masses} to max force < {p.relax_ftol:g} gamma a "
               f"(= {p.relax_ftol * units.force:.3g} N), at most {p.relax_max_iter} "
               f"evaluations per depth; probe moves of at most {p.max_move:g} probe radii")
    L.line(f"  indenter: radius {fmt_m(cfg.indenter.radius)}, stiffness "
           f"{scene.indenter_stiffness:.4g} gamma/a")
    L.line("terms (ON/off and why):")
    for ln in scene.describe():
        L.line(ln)


def _lengths(r) -> tuple[float, float]:
    """(l_c, l_curv) in m: the theory's scales when they are known, else the config's."""
    s = getattr(r, "scales", None)
    try:
        return float(s.capillary_length), float(s.curvature_length)
    except (AttributeError, TypeError, ValueError):
        return float(r.cfg.capillary_length), float(r.cfg.curvature_length)


def model_evaluations(r) -> tuple[float, np.ndarray]:
    """(flat start, per record of the schedule): the FIRE evaluations the model predicts
    (:func:`mdfilm.io.walltime.fire_evaluations`)."""
    cfg, scene, sim = r.cfg, r.scene, r.sim
    lc, lcurv = _lengths(r)
    depths = np.asarray(sim.schedule, dtype=np.float64) * scene.units.length / lcurv
    return wt.fire_evaluations(depths, lc / scene.units.length, cfg.protocol.relax_ftol,
                               cfg.film.model, cfg.liquid.model)


def dynamic_steps(r) -> float:
    """Integration steps of the dynamic protocol's probe travel (both legs)."""
    cfg, scene, sim = r.cfg, r.scene, r.sim
    p, travel = cfg.protocol, scene.max_depth
    if p.speed_ramp and 0 < sim.schedule[0] < travel:  # the ramp's coordinate u(depth)
        travel = sim.schedule[0] * (1.0 + np.log(travel / sim.schedule[0]))
    steps = travel / max(scene.speed() * sim.dt, 1e-300)
    return float(steps * (2.0 if p.unload else 1.0))


def _estimate(r, ck, t_iter: float) -> None:
    """The wall-time estimate (docs/WALLTIME.md), ``r.revision`` that revises it after every
    record, and the force.csv columns."""
    cfg, scene, sim, L = r.cfg, r.scene, r.sim, r.log
    p = cfg.protocol
    start = ck.n_records if ck is not None else 0
    flat, per_depth = model_evaluations(r)
    # (a checkpoint is restored after the header: its state says whether the start is relaxed)
    if sim.relaxed or (ck is not None and bool(ck.state.get("relaxed", False))):
        flat = 0.0
    if p.mode == "dynamic":
        steps = dynamic_steps(r) * max(0.0, 1.0 - start / max(len(sim.schedule), 1))
        iters, what = steps + flat, f"{steps:.3g} integration steps + {flat:.3g} flat-start"
        r.revision = wt.Revision(per_depth, start, steps_left=steps)
    else:
        iters = flat + float(per_depth[start:].sum())
        what = (f"{iters:.3g} FIRE evaluations modelled for {len(per_depth) - start} depths "
                f"({per_depth[start]:.3g} at the first, {per_depth[-1]:.3g} at the last)")
        r.revision = wt.Revision(per_depth, start)
    note = ""
    if p.mode != "dynamic" and (p.solver != "fire" or p.preconditioner != "none"):
        note = (f"; calibrated for FIRE without preconditioner, not for solver = {p.solver}, "
                f"preconditioner = {p.preconditioner}: revised after each depth")
    r.est_wall = iters * t_iter
    L.line(f"estimated wall time: ~{rf.human_seconds(r.est_wall)} ({t_iter * 1e3:.3g} ms per "
           f"iteration x {what}; revised in run.log after each record{note})")
    L.line("force.csv columns: " + ",".join(rf.force_columns(scene.active)) + " (SI; time "
           + ("= reduced time t/tau)" if p.mode == "dynamic"
              else "= cumulative relaxation count)"))


# ---------------------------------------------------------------------------------------------
# trajectory.h5's parameters group
# ---------------------------------------------------------------------------------------------

def _numerics_params(r) -> dict:
    cfg, scene, sim = r.cfg, r.scene, r.sim
    units, lat = scene.units, scene.lattice
    num = {"mode": cfg.protocol.mode, "dt_tau": sim.dt, "dt_limit_tau": sim.dt_limit,
           "omega_max_per_tau": sim.system.omega_max(), "threads": sim.system.threads,
           "threading_layer": str(getattr(r, "threading_layer", "unknown")),
           "n_records_planned": len(sim.schedule), "n_load": sim.n_load,
           "trajectory_every": cfg.output.trajectory_every,
           "indenter_stiffness_gamma_per_a": scene.indenter_stiffness,
           "n_particles": lat.n, "n_sheet": lat.n_sheet, "nx": getattr(lat, "nx", 0),
           "ny": getattr(lat, "ny", 0), "mesh": lat.kind,
           "box_Lx_m": float(lat.box[0]) * units.length,
           "box_Ly_m": float(lat.box[1]) * units.length,
           "requested_width_m": 2.0 * cfg.domain.half_width,
           "time_meaning": ("reduced time t/tau" if cfg.protocol.mode == "dynamic"
                            else "cumulative relaxation count")}
    if cfg.protocol.mode == "dynamic":
        num.update(speed_a_per_tau=scene.speed(), damping_per_tau=scene.damping())
    return num


def run_parameters(r, flatten) -> dict:
    """The ``parameters`` group: config, versions, units, terms, numerics, scales."""
    cfg, scene = r.cfg, r.scene
    units = scene.units
    params = {
        "config_toml": cfg.to_toml(),
        "config": flatten(cfg.to_dict()),
        "versions": versions(),
        "units": {"length_m": units.length, "energy_J": units.energy,
                  "force_N": units.force, "volume_m3": units.volume,
                  "tension_N_per_m": units.tension,
                  "note": "one reduced unit in SI: lengths in a, energies in gamma a^2, "
                          "forces in gamma a; every dataset here is SI"},
        "terms": {name: f"{'ON' if d.on else 'off'}: {d.reason}"
                  for name, d in scene.decisions.items()},
        "active_terms": np.array(scene.active, dtype=object),
        "numerics": _numerics_params(r),
    }
    s = getattr(r, "scales", None)
    if s is not None:
        sc = {}
        for k in ("capillary_length", "curvature_length", "bendability", "gamma_over_Y",
                  "R_over_lc", "delta_2star", "delta_3star", "plateau_IV"):
            if hasattr(s, k):
                sc[k] = float(getattr(s, k))
        if hasattr(s, "delta_star"):
            sc["delta_star_low"], sc["delta_star_high"] = map(float, s.delta_star)
        params["scales"] = sc
    return params


__all__ = ["dynamic_steps", "fmt_m", "memory_estimate", "model_evaluations", "run_parameters",
           "versions", "write_header"]
