"""Parameter sweeps: many ordinary runs of one base config, run in parallel, then tabulated and
set beside the theory (``mdfilm sweep SWEEP.toml``).

The sweep file
--------------
::

    [sweep]
    base = "quickstart.toml"     # the base config: a path (relative to this file) ...
    out = "runs/my_sweep"        # optional; relative to this file (default <stem>_sweep/)
    workers = 2                  # optional; local processes (default: one per core)
    threads = 1                  # optional; numba threads per scene (default cores/workers)
    analyze = true               # optional; analyse every finished run (default true)

    [base.film]                  # ... or an inline base config (tables as in a config file)
    radius = 11e-3               #     (exactly one of sweep.base and [base])

    [overrides]                  # optional: applied to every scene
    "protocol.n_depths" = 30

    [grid]                       # optional: the cartesian product of these values
    "film.thickness" = [100e-9, 213e-9, 490e-9]
    "liquid.density" = [1000.0, 2000.0]

    [[scene]]                    # optional: an explicit list of override tables
    name = "soft"                # optional scene name
    "film.youngs_modulus" = 0.5e9

Keys are dotted config keys (``"film.thickness"``, quoted) or nested tables
(``[grid.film] thickness = [...]``). Scenes are the explicit list crossed with the grid (either
alone if the other is absent; the base alone if both are): 3 x 2 grid points and 2 listed
scenes make 12 scenes. Every scene is validated like a config file before anything runs: a
problem is one line naming the scene and the key (exit 2).

Names and directories
---------------------
Each scene is an ordinary run (:func:`mdfilm.run.run`) in ``OUT/<scene-name>/``. The name is
``name`` when given, else its overrides as ``key=value`` joined by ``_`` (the last component
of the dotted key unless two keys share it), made filesystem-safe; ``base`` for no overrides.

Execution
---------
Locally on a process pool (``workers``; spawned processes, each scene with ``threads`` numba
threads), or on a Dask distributed cluster (``scheduler="tcp://host:8786"``: one task per
scene, submitted with :meth:`distributed.Client.submit`; ``OUT`` must then be on a file system
the workers share). ``workers = 0`` runs the scenes one after another in this process.

Resuming
--------
``OUT/sweep.json`` (the manifest) records every scene's status (``pending``, ``running``,
``done``, ``failed``, ``interrupted``), its overrides, a hash of its resolved config, the times
and the error. Re-running the same sweep skips the finished scenes (status ``done`` and a
complete run directory: ``force.csv`` and ``trajectory.h5`` under their final names), resumes
interrupted ones from their checkpoint (or restarts them), and leaves failed ones alone unless
``retry_failed`` (``--retry-failed``). A scene whose worker died (a killed process, a lost Dask
connection) is ``interrupted``, not ``failed``, and resumes on the next run. A finished scene
whose resolved config no longer matches the sweep file is run again. Scenes that did not
finish are listed at the end (exit status 1).

Analysis
--------
Every finished run is analysed in its worker with :func:`mdfilm.analysis.analyze_run`
(``OUT/<scene>/analysis/summary.json``; without figures unless ``pictures``). Then
``OUT/sweep_table.csv`` gets one row per scene: status, the swept parameters, the scales
(``l_c``, ``l_curv``, ``eps``, ``gamma/Y``, ``R/l_c``), and for every regime coefficient
(``C_I``, ``C_II``, ``C_III``, ``F_IV``) and transition (``delta_star``, ``delta_2star``,
``delta_3star``) the measured value, its uncertainty, the prediction and their ratio. The
Fig. 5-style plots ``OUT/sweep_<quantity>.png`` show measured against predicted, log-log,
with the line y = x.

Public API: :func:`load_sweep`, :func:`run_sweep`, :class:`Sweep`, :class:`SceneSpec`,
:class:`SweepResult`, :class:`SweepError`, :data:`QUANTITIES`.
"""
from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import re
import socket
import time as _time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from .analysis.regimes import _f as _num  # float, or None for anything else (NaN too)
from .config import CHECKS, Config, ConfigError, _fmt_value, load_config, parse_config

__all__ = ["QUANTITIES", "SceneSpec", "Sweep", "SweepError", "SweepResult", "load_sweep",
           "run_sweep"]

MANIFEST = "sweep.json"
TABLE = "sweep_table.csv"
TOP_LEVEL = ("sweep", "base", "overrides", "grid", "scene")
SWEEP_KEYS = ("base", "name", "out", "workers", "threads", "analyze", "pictures")

#: table column stem -> (label, kind, regime/transition name in summary.json, unit)
QUANTITIES = {
    "C_I": ("regime I coefficient F/delta", "regime", "I", "N/m"),
    "C_II": ("regime II coefficient F/delta^2", "regime", "II", "N/m^2"),
    "C_III": ("regime III coefficient F/delta", "regime", "III", "N/m"),
    "F_IV": ("regime IV plateau force", "regime", "IV", "N"),
    "delta_star": ("delta_* (I -> II)", "transition", "delta_star", "m"),
    "delta_2star": ("delta_** (II -> III)", "transition", "delta_2star", "m"),
    "delta_3star": ("delta_*** (III -> IV)", "transition", "delta_3star", "m"),
}


class SweepError(ValueError):
    """A bad sweep file or bad sweep arguments; ``str()`` is one line."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


# ---------------------------------------------------------------------------------------------
# The sweep file
# ---------------------------------------------------------------------------------------------

@dataclass
class SceneSpec:
    """One scene of a sweep: its name, overrides (dotted key -> value) and config."""

    name: str
    overrides: dict
    config: Config
    index: int

    @property
    def config_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.config.identity(), sort_keys=True,
                                         default=str).encode()).hexdigest()[:16]


@dataclass
class Sweep:
    """A validated sweep (see the module docstring)."""

    path: Path | None
    name: str
    base: Config
    scenes: list
    out: Path
    workers: int | None = None
    threads: int | None = None
    analyze: bool = True
    pictures: bool = False
    swept_keys: list = field(default_factory=list)


def _flatten(d: Mapping, prefix: str = "") -> dict:
    """Nested tables into dotted keys; a key that already has a dot stays as it is."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _check_key(key: str, where: str, source) -> None:
    t, _, k = key.partition(".")
    if not k or "." in k:
        raise SweepError(f"{source}: {where} key {key!r}: expected a dotted config key such as "
                         '"film.thickness"')
    if t not in CHECKS:
        raise SweepError(f"{source}: {where} key {key!r}: unknown table [{t}] (expected one "
                         f"of {', '.join(CHECKS)})")
    if k not in CHECKS[t]:
        import difflib

        close = difflib.get_close_matches(k, list(CHECKS[t]), n=1, cutoff=0.6)
        hint = f'; did you mean "{t}.{close[0]}"?' if close else ""
        raise SweepError(f"{source}: {where} key {key!r}: unknown key of [{t}] (expected one "
                         f"of {', '.join(CHECKS[t])}){hint}")


def _value_text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


_SAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


def _safe(s: str) -> str:
    s = _SAFE.sub("_", s).strip("._")
    return s[:120] or "scene"


def scene_name(overrides: Mapping, all_keys=None) -> str:
    """Filesystem-safe name from overrides (``thickness=2.13e-07_radius=0.011``)."""
    if not overrides:
        return "base"
    keys = list(all_keys or overrides)
    short = {}
    for k in overrides:
        last = k.rsplit(".", 1)[-1]
        clash = sum(1 for q in keys if q.rsplit(".", 1)[-1] == last) > 1
        short[k] = k if clash else last
    return _safe("_".join(f"{short[k]}={_value_text(v)}" for k, v in overrides.items()))


def _load_base(data: dict, root: Path, source: str) -> Config:
    sw = data.get("sweep", {})
    has_path = "base" in sw
    has_table = "base" in data
    if has_path == has_table:
        raise SweepError(f"{source}: give the base config either as sweep.base = \"PATH\" or "
                         "as an inline [base] table" + (" (not both)" if has_path else ""))
    if has_path:
        p = sw["base"]
        if not isinstance(p, str) or not p:
            raise SweepError(f"{source}: sweep.base = {_fmt_value(p)}: expected the path of a "
                             "config file (relative to the sweep file)")
        path = (root / p) if not os.path.isabs(p) else Path(p)
        try:
            return load_config(path)
        except ConfigError as e:
            raise SweepError(f"{source}: sweep.base: {e}") from None
    body = data["base"]
    if not isinstance(body, Mapping):
        raise SweepError(f"{source}: base = {_fmt_value(body)}: expected a table [base] with the "
                         "config tables ([base.film], [base.liquid], ...)")
    try:
        return parse_config(body, source=f"{source} [base]")
    except ConfigError as e:
        raise SweepError(f"{source}: [base]: {e}") from None


def load_sweep(path_or_data, out=None, source: str | None = None) -> Sweep:
    """Read and validate a sweep file (or an already-parsed mapping).

    ``out`` overrides ``[sweep] out``. Raises :class:`SweepError` (one line) on any problem,
    before anything runs; every scene's config is validated.
    """
    data, root, path, src = _read_sweep_file(path_or_data, source)
    for k in data:
        if k not in TOP_LEVEL:
            raise SweepError(f"{src}: unknown top-level key or table {k!r} (expected "
                             f"{', '.join('[' + t + ']' for t in TOP_LEVEL[:-1])}, [[scene]])")
    sw = _table(data, "sweep", "a table [sweep]", src)
    for k in sw:
        if k not in SWEEP_KEYS:
            raise SweepError(f"{src}: sweep.{k}: unknown key (expected one of "
                             f"{', '.join(SWEEP_KEYS)})")
    workers = _int_option(sw, "workers", 0, src)
    threads = _int_option(sw, "threads", 0, src)
    analyze = _bool_option(sw, "analyze", True, src)
    pictures = _bool_option(sw, "pictures", False, src)
    name = sw.get("name", path.stem if path else "sweep")
    if not isinstance(name, str):
        raise SweepError(f"{src}: sweep.name = {_fmt_value(name)}: expected a string")
    out_dir = _out_dir(sw, out, root, path, src)
    base = _load_base(data, root, src)
    common = _dotted_table(data, "overrides", "a table [overrides] of dotted config keys", src)
    grid = _grid(data, src)
    scenes, all_keys = _scenes(base, common, grid, _listed_scenes(data, grid, src), src)
    return Sweep(path=path, name=name, base=base, scenes=scenes, out=out_dir, workers=workers,
                 threads=threads, analyze=analyze, pictures=pictures, swept_keys=all_keys)


def _read_sweep_file(path_or_data, source: str | None):
    """``(data, root, path, src)``: the parsed sweep, the directory its relative paths start
    from, its path (None for a mapping) and its name in messages."""
    if isinstance(path_or_data, Mapping):
        return dict(path_or_data), Path.cwd(), None, source or "<sweep>"
    path = Path(path_or_data)
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise SweepError(f"{src}: cannot read the sweep file ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise SweepError(f"{src}: not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SweepError(f"{src}: not valid TOML: {e}") from None
    return data, path.resolve().parent, path, src


def _table(data: Mapping, key: str, expected: str, src: str) -> Mapping:
    """``data[key]`` (default empty), which must be a table."""
    t = data.get(key, {})
    if not isinstance(t, Mapping):
        raise SweepError(f"{src}: {key} = {_fmt_value(t)}: expected {expected}")
    return t


def _dotted_table(data: Mapping, key: str, expected: str, src: str,
                  check_value: Callable[[str, Any], None] | None = None) -> dict:
    """The table ``data[key]`` flattened to dotted config keys, each key checked (then its
    value, by ``check_value``)."""
    flat = _flatten(_table(data, key, expected, src))
    for k, v in flat.items():
        _check_key(k, f"[{key}]", src)
        if check_value is not None:
            check_value(k, v)
    return flat


def _int_option(sw: Mapping, key: str, lo: int, src: str) -> int | None:
    v = sw.get(key)
    if v is None:
        return None
    if not isinstance(v, int) or isinstance(v, bool) or v < lo:
        raise SweepError(f"{src}: sweep.{key} = {_fmt_value(v)}: expected an integer >= {lo}")
    return int(v)


def _bool_option(sw: Mapping, key: str, default: bool, src: str) -> bool:
    v = sw.get(key, default)
    if not isinstance(v, bool):
        raise SweepError(f"{src}: sweep.{key} = {_fmt_value(v)}: expected true or false")
    return v


def _out_dir(sw: Mapping, out, root: Path, path: Path | None, src: str) -> Path:
    """The output directory: ``out``, else ``sweep.out`` (relative to the sweep file), else
    ``<stem>_sweep`` beside it."""
    if out is not None:
        return Path(out)
    if "out" in sw:
        if not isinstance(sw["out"], str) or not sw["out"]:
            raise SweepError(f"{src}: sweep.out = {_fmt_value(sw['out'])}: expected a directory "
                             "path")
        return Path(sw["out"]) if os.path.isabs(sw["out"]) else root / sw["out"]
    return root / f"{path.stem if path else 'sweep'}_sweep"


def _grid(data: Mapping, src: str) -> dict:
    """``[grid]``: dotted key -> non-empty array of distinct values."""
    def check_values(k, vals):
        if not isinstance(vals, list) or not vals:
            raise SweepError(f"{src}: grid.{k!r} = {_fmt_value(vals)}: expected a non-empty "
                             "array of values")
        if len(set(map(repr, vals))) != len(vals):
            raise SweepError(f"{src}: grid.{k!r} = {_fmt_value(vals)}: repeated values")

    return _dotted_table(data, "grid", "a table [grid] of dotted config keys and arrays of "
                         "values", src, check_values)


def _listed_scenes(data: Mapping, grid: dict, src: str) -> list:
    """``[[scene]]`` as (name or None, dotted overrides); the base alone if there are none."""
    listed = data.get("scene", [])
    if isinstance(listed, Mapping):
        listed = [listed]
    if not isinstance(listed, list) or not all(isinstance(s, Mapping) for s in listed):
        raise SweepError(f"{src}: scene: expected an array of tables [[scene]]")
    scene_over = []
    for i, s in enumerate(listed):
        s = dict(s)
        nm = s.pop("name", None)
        if nm is not None and (not isinstance(nm, str) or not _safe(nm) or _safe(nm) != nm):
            raise SweepError(f"{src}: scene[{i}].name = {_fmt_value(nm)}: expected a "
                             "non-empty name of letters, digits and . _ = + -")
        flat = _flatten(s)
        for k in flat:
            _check_key(k, f"scene[{i}]", src)
            if k in grid:
                raise SweepError(f"{src}: scene[{i}] key {k!r} is also a [grid] key: a value "
                                 "can be swept one way only")
        scene_over.append((nm, flat))
    return scene_over or [(None, {})]


def _scenes(base: Config, common: dict, grid: dict, scene_over: list, src: str):
    """The listed scenes crossed with the grid points, each named and its config validated;
    also every swept key (grid keys first)."""
    gkeys = list(grid)
    combos = list(itertools.product(*[grid[k] for k in gkeys])) if gkeys else [()]
    all_keys = list(dict.fromkeys(gkeys + [k for _, o in scene_over for k in o]))
    scenes: list[SceneSpec] = []
    seen: dict[str, int] = {}
    for (nm, so), combo in itertools.product(scene_over, combos):
        ov = dict(so)
        ov.update(dict(zip(gkeys, combo)))
        gname = scene_name(dict(zip(gkeys, combo)), all_keys) if gkeys else ""
        if nm is not None:
            sname = nm + (f"_{gname}" if gname else "")
        else:
            sname = scene_name(ov, all_keys)
        full = dict(common)
        full.update(ov)
        try:
            cfg = base.with_overrides(full) if full else base
        except ConfigError as e:
            raise SweepError(f"{src}: scene {sname!r}: {e}") from None
        if sname in seen:
            raise SweepError(f"{src}: scene {sname!r} appears twice (scenes {seen[sname]} and "
                             f"{len(scenes)}): give the [[scene]] entries distinct names or "
                             "overrides")
        seen[sname] = len(scenes)
        scenes.append(SceneSpec(name=sname, overrides=ov, config=cfg, index=len(scenes)))
    return scenes, all_keys


# ---------------------------------------------------------------------------------------------
# One scene (runs in a worker: a spawned process, a Dask worker, or this process)
# ---------------------------------------------------------------------------------------------

def run_complete(run_dir: Path) -> bool:
    """A finished run directory: the results under their final names."""
    from .io import runfiles as rf

    return (run_dir / rf.FORCE_CSV).is_file() and (run_dir / rf.TRAJECTORY).is_file()


def stored_config_matches(run_dir: Path, cfg: Config) -> bool:
    """Does the finished run in ``run_dir`` hold this config (``parameters/config_toml`` of its
    trajectory; ``run.threads`` and ``output.checkpoint_every`` may differ)?"""
    try:
        import h5py

        from .io import runfiles as rf
        from .run import config_difference

        with h5py.File(Path(run_dir) / rf.TRAJECTORY, "r") as f:
            raw = f["parameters/config_toml"][()]
        text = raw.decode() if isinstance(raw, bytes) else str(raw)
        stored = parse_config(tomllib.loads(text))
        return config_difference(stored.to_dict(), cfg.to_dict()) is None
    except Exception:  # noqa: BLE001 - unreadable: not a match
        return False


def summary_path(run_dir: Path) -> Path:
    return Path(run_dir) / "analysis" / "summary.json"


def _one_line(s) -> str:
    return " ".join(str(s).split())


def _scene_task(spec: dict) -> dict:
    """Run (or resume) one scene and analyse it; never raises (the result says what
    happened). ``spec``: name, out (absolute run directory), config (dict), source, threads,
    analyze, pictures, fresh (ignore an existing directory)."""
    from . import run as api
    from .io import runfiles as rf

    t0 = _time.time()
    res = {"name": spec["name"], "status": "failed", "error": None, "started": t0,
           "host": socket.gethostname(), "pid": os.getpid(), "ran": False,
           "analysis": "skipped", "analysis_error": None, "n_records": None}
    out = Path(spec["out"])
    try:
        cfg = parse_config(spec["config"], source=spec.get("source"))
        threads = spec.get("threads")
        if spec.get("fresh") or not run_complete(out):
            kwargs = dict(quiet=True, progress=False, threads=threads)
            if out.exists() and (out / rf.CHECKPOINT).exists() and not spec.get("fresh"):
                try:
                    r = api.run(cfg, out=out, resume=True, **kwargs)
                except api.RunSetupError:
                    r = api.run(cfg, out=out, overwrite=True, **kwargs)
            elif out.exists() and any(out.iterdir()):
                r = api.run(cfg, out=out, overwrite=True, **kwargs)
            else:
                r = api.run(cfg, out=out, **kwargs)
            res["ran"] = True
            res["n_records"] = int(r.n_records)
        res["status"] = "done"
    except BaseException as e:  # noqa: BLE001 - a scene's failure must not stop the sweep
        if isinstance(e, KeyboardInterrupt):
            res["status"] = "interrupted"
        res["error"] = _one_line(f"{type(e).__name__}: {e}")
        res["traceback"] = traceback.format_exc()
    res["run_wall_time"] = _time.time() - t0
    if res["status"] == "done" and spec.get("analyze", True) and \
            (res["ran"] or not summary_path(out).exists()):
        try:
            from .analysis import analyze_run

            analyze_run(out, pictures=bool(spec.get("pictures", False)), threads=threads)
            res["analysis"] = "done"
        except Exception as e:  # noqa: BLE001
            res["analysis"] = "failed"
            res["analysis_error"] = _one_line(f"{type(e).__name__}: {e}")
    elif res["status"] == "done" and summary_path(out).exists():
        res["analysis"] = "done"
    res["finished"] = _time.time()
    res["wall_time"] = res["finished"] - t0
    return res


# ---------------------------------------------------------------------------------------------
# The manifest
# ---------------------------------------------------------------------------------------------

def read_manifest(out: Path) -> dict:
    p = Path(out) / MANIFEST
    if not p.exists():
        return {}
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SweepError(f"{p}: unreadable manifest ({e}); move it away to start the sweep "
                         "afresh") from None


def write_manifest(out: Path, manifest: dict) -> None:
    p = Path(out) / MANIFEST
    tmp = p.with_suffix(".json.tmp")
    manifest["updated"] = _time.strftime("%Y-%m-%dT%H:%M:%S")
    tmp.write_text(json.dumps(manifest, indent=1, default=str))
    os.replace(tmp, p)


# ---------------------------------------------------------------------------------------------
# The sweep
# ---------------------------------------------------------------------------------------------

@dataclass
class SweepResult:
    """What a sweep did. ``ran``: scenes run (or resumed) in this call, successfully or not;
    ``skipped``: already finished; ``failed``: name -> one-line error (this call's failures
    and the earlier ones not retried)."""

    out: Path
    manifest: Path
    table: Path | None
    plots: list
    ran: list
    skipped: list
    failed: dict
    wall_time: float
    rows: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed


def _default_workers(n_todo: int) -> int:
    return max(1, min(n_todo, os.cpu_count() or 1))


def _executor(scheduler: str | None, workers: int | None, n_todo: int):
    """``(executor, n_workers)``: the Dask cluster at ``scheduler``, else ``workers`` local
    processes (default one per core, at most one per scene to run)."""
    if scheduler:
        executor = _DaskExecutor(scheduler)
        return executor, executor.n_workers or 1
    n_workers = _default_workers(n_todo) if workers is None else workers
    return _LocalExecutor(n_workers), n_workers


def run_sweep(sweep, out=None, workers: int | None = None, scheduler: str | None = None,
              retry_failed: bool = False, threads: int | None = None,
              analyze: bool | None = None, log: Callable[[str], None] | None = None,
              plots: bool = True) -> SweepResult:
    """Run a sweep (a :class:`Sweep` or the path of a sweep file); see the module docstring.

    Parameters
    ----------
    out : path, optional
        Output directory (overrides the sweep file's).
    workers : int, optional
        Local worker processes (0: serially in this process); default ``[sweep] workers`` or
        one per core (at most one per scene to run). Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler: the scenes become Dask tasks.
    retry_failed : bool
        Run the scenes that failed before again.
    threads : int, optional
        numba threads per scene (default ``[sweep] threads`` or cores/workers).
    analyze : bool, optional
        Analyse the finished runs (default ``[sweep] analyze``, true).
    log : callable, optional
        Progress lines (default: none).
    plots : bool
        Write the ``sweep_*.png`` plots (default true).
    """
    t_start = _time.perf_counter()
    log = log or (lambda s: None)
    sw = sweep if isinstance(sweep, Sweep) else load_sweep(sweep, out=out)
    if out is not None:
        sw.out = Path(out)
    outdir = Path(sw.out).resolve()
    if outdir.exists() and not outdir.is_dir():
        raise SweepError(f"--out {outdir}: not a directory")
    outdir.mkdir(parents=True, exist_ok=True)
    do_analyze = sw.analyze if analyze is None else bool(analyze)

    manifest, plan = _plan(sw, outdir, read_manifest(outdir), retry_failed, do_analyze, log)
    write_manifest(outdir, manifest)
    n_run = len(plan.todo)
    log(f"sweep {sw.name}: {len(sw.scenes)} scenes, {len(plan.skipped)} already finished, "
        f"{len(plan.failed_before)} failed before (not retried), {n_run} to "
        f"{'run' if n_run else 'do'} -> {outdir}")
    ran, failed = [], dict(plan.failed_before)
    if plan.todo:
        executor, n_workers = _executor(scheduler, workers if workers is not None
                                        else sw.workers, n_run)
        per_scene = threads if threads is not None else sw.threads
        if per_scene is None:
            per_scene = max(1, (os.cpu_count() or 1) // max(1, n_workers)) \
                if not scheduler else 1
        specs = _submit(sw, plan, outdir, manifest, per_scene, do_analyze)
        write_manifest(outdir, manifest)
        _run_scenes(executor, specs, outdir, manifest, plan.skipped, ran, failed, log)
    # ------------------------------------------------------------------ table and plots
    rows = [_table_row(sc, manifest["scenes"][sc.name], outdir) for sc in sw.scenes]
    table = _write_table(outdir / TABLE, rows, sw.swept_keys)
    plots = _write_plots(outdir, rows) if plots else []
    manifest["table"] = str(table)
    manifest["plots"] = [str(p) for p in plots]
    write_manifest(outdir, manifest)
    return SweepResult(out=outdir, manifest=outdir / MANIFEST, table=table, plots=plots,
                       ran=ran, skipped=plan.skipped, failed=failed,
                       wall_time=_time.perf_counter() - t_start, rows=rows)


@dataclass
class _Plan:
    """What a sweep call does with each scene. ``todo``: (scene, fresh) to hand to a worker
    (fresh: ignore its directory); ``skipped``: finished (some of them also in ``todo`` for
    their analysis only); ``failed_before``: name -> error of the failures not retried."""

    todo: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    failed_before: dict = field(default_factory=dict)


def _plan(sw: Sweep, outdir: Path, old: dict, retry_failed: bool, do_analyze: bool,
          log: Callable[[str], None]):
    """The new manifest (every scene's entry carried over from the ``old`` one and updated)
    and the :class:`_Plan`."""
    entries = old.get("scenes", {})
    manifest = {"mdfilm_sweep": 1, "sweep_file": str(sw.path) if sw.path else None,
                "name": sw.name, "created": old.get("created",
                                                   _time.strftime("%Y-%m-%dT%H:%M:%S")),
                "swept_keys": sw.swept_keys, "scenes": {}}
    plan = _Plan()
    for sc in sw.scenes:
        manifest["scenes"][sc.name] = _plan_scene(sc, entries, outdir, plan, retry_failed,
                                                  do_analyze, log)
    return manifest, plan


def _plan_scene(sc: SceneSpec, entries: dict, outdir: Path, plan: _Plan, retry_failed: bool,
                do_analyze: bool, log: Callable[[str], None]) -> dict:
    """Decide one scene (skip it, leave its failure alone, or run it) into ``plan``; returns
    its manifest entry."""
    e = dict(entries.get(sc.name, {}))
    e.update({"index": sc.index, "overrides": sc.overrides, "config_hash": sc.config_hash,
              "directory": str(outdir / sc.name)})
    status = e.get("status", "pending")
    stale = entries.get(sc.name, {}).get("config_hash") not in (None, sc.config_hash)
    complete = run_complete(outdir / sc.name)
    if sc.name not in entries and complete and \
            stored_config_matches(outdir / sc.name, sc.config):
        status = "done"  # a finished run the manifest does not know (lost manifest)
        e["status"] = "done"
        e["note"] = "found finished (its stored config matches)"
    if status == "done" and complete and not stale:
        plan.skipped.append(sc.name)
        if do_analyze and not summary_path(outdir / sc.name).exists():
            plan.todo.append((sc, False))  # analysis only (the task skips the run)
    elif status == "failed" and not retry_failed and not stale:
        plan.failed_before[sc.name] = e.get("error") or "failed"
    else:
        if stale:
            e["note"] = "the scene's resolved config changed: run again"
            log(f"{sc.name}: the resolved config changed since it ran: running it again")
        elif status in ("running", "interrupted"):
            e["note"] = "resumed after an interruption"
        fresh = stale or (status == "pending" and complete)
        plan.todo.append((sc, fresh))
        e["status"] = "pending"
    return e


def _submit(sw: Sweep, plan: _Plan, outdir: Path, manifest: dict, per_scene: int,
            do_analyze: bool) -> list:
    """The task specs of ``plan.todo`` (see :func:`_scene_task`); their entries marked running
    and their attempts counted (an analysis-only task is no attempt)."""
    specs = []
    for sc, fresh in plan.todo:
        specs.append({"name": sc.name, "out": str(outdir / sc.name),
                      "config": sc.config.to_dict(), "source": sc.config.source,
                      "threads": per_scene, "analyze": do_analyze,
                      "pictures": sw.pictures, "fresh": fresh})
        ent = manifest["scenes"][sc.name]
        ent["status"] = "running"
        ent["submitted"] = _time.time()
        ent["attempts"] = int(ent.get("attempts", 0)) + (
            0 if sc.name in plan.skipped else 1)
    return specs


def _run_scenes(executor, specs: list, outdir: Path, manifest: dict, skipped: list, ran: list,
                failed: dict, log: Callable[[str], None]) -> None:
    """Run the tasks, recording each result in the manifest as it comes; on an interruption
    the scenes still running become ``interrupted`` and the executor is cancelled."""
    try:
        for res in executor.map(specs):
            _record_result(res, manifest["scenes"][res["name"]], skipped, ran, failed, log)
            write_manifest(outdir, manifest)
    except BaseException:
        for ent in manifest["scenes"].values():
            if ent.get("status") == "running":
                ent["status"] = "interrupted"
        write_manifest(outdir, manifest)
        executor.shutdown(cancel=True)
        raise
    executor.shutdown()


def _record_result(res: dict, ent: dict, skipped: list, ran: list, failed: dict,
                   log: Callable[[str], None]) -> None:
    """One task's result into its manifest entry ``ent``, ``ran`` and ``failed``."""
    name = res["name"]
    for k in ("status", "error", "started", "finished", "wall_time", "run_wall_time", "host",
              "pid", "analysis", "analysis_error", "n_records"):
        if res.get(k) is not None or k in ("error", "analysis_error"):
            ent[k] = res.get(k)
    if name in skipped:
        ent["status"] = "done"
    if res.get("traceback"):
        ent["traceback"] = res["traceback"][-4000:]
    else:
        ent.pop("traceback", None)
    if name not in skipped:
        ran.append(name)
    if res["status"] == "done":
        failed.pop(name, None)
        log(f"{name}: done in {res['wall_time']:.1f} s"
            + ("" if name not in skipped else " (analysis only)")
            + (f"; analysis failed: {res['analysis_error']}"
               if res.get("analysis") == "failed" else ""))
    else:
        failed[name] = res.get("error") or res["status"]
        log(f"{name}: {res['status']}: {res.get('error')}")


class _LocalExecutor:
    """Scenes on a pool of spawned processes (or serially in this process with 0 workers)."""

    def __init__(self, n: int):
        self.n = int(n)
        self.pool = None

    def map(self, specs):
        if self.n <= 0:
            for s in specs:
                yield _scene_task(s)
            return
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        self.pool = ProcessPoolExecutor(max_workers=min(self.n, len(specs)),
                                        mp_context=mp.get_context("spawn"))
        futs = {self.pool.submit(_scene_task, s): s for s in specs}
        for f in as_completed(futs):
            try:
                yield f.result()
            except Exception as e:  # a worker died (killed, out of memory): the pool is
                s = futs[f]        # broken and every pending scene with it -> resume later
                yield {"name": s["name"], "status": "interrupted",
                       "error": _one_line(f"worker process failed: {type(e).__name__}: {e}")}

    def shutdown(self, cancel: bool = False) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=not cancel, cancel_futures=cancel)
            self.pool = None


class _DaskExecutor:
    """Scenes as tasks of a Dask distributed cluster."""

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover
            raise SweepError("--scheduler needs dask.distributed (pip install "
                             "'mdfilm[sweep]')") from None
        try:
            self.client = Client(address, timeout="20s")
        except Exception as e:  # noqa: BLE001
            raise SweepError(f"--scheduler {address}: cannot connect to the Dask scheduler "
                             f"({type(e).__name__}: {e})") from None
        try:
            self.n_workers = len(self.client.scheduler_info().get("workers", {}))
        except Exception:  # pragma: no cover
            self.n_workers = None
        self.futures = []

    def map(self, specs):
        from distributed import as_completed

        futs = {}
        for s in specs:
            f = self.client.submit(_scene_task, s, pure=False,
                                   key=f"mdfilm-scene-{s['name']}-{os.urandom(4).hex()}")
            futs[f] = s
        self.futures = list(futs)
        for f in as_completed(self.futures):
            try:
                yield f.result()
            except Exception as e:  # noqa: BLE001 - the task never returned
                s = futs[f]
                # KilledWorker: the task took down several workers (memory?): a failure;
                # anything else (cancelled, lost connection): run it again next time
                killed = type(e).__name__ == "KilledWorker"
                yield {"name": s["name"], "status": "failed" if killed else "interrupted",
                       "error": _one_line(f"Dask task failed: {type(e).__name__}: {e}")}

    def shutdown(self, cancel: bool = False) -> None:
        if cancel and self.futures:
            try:
                self.client.cancel(self.futures)
            except Exception:  # pragma: no cover
                pass
        self.client.close()


# ---------------------------------------------------------------------------------------------
# Table and plots
# ---------------------------------------------------------------------------------------------

def _predictions(cfg: Config) -> dict:
    """The theory's value of every quantity for a config (SI); C_II at the middle of regime
    II, sqrt(delta_* delta_**)."""
    from .analysis.regimes import Predictions

    s = cfg.scales
    p = Predictions.from_scales(s, spacing=cfg.domain.spacing)
    ds = s.delta_star
    mid = math.sqrt(ds[0] * ds[1])
    c2 = p.coefficient("II", [math.sqrt(mid * s.delta_2star)]) if s.delta_2star else None
    return {"C_I": _num(s.coeff_I), "C_II": _num(c2), "C_III": _num(s.coeff_III),
            "F_IV": _num(s.plateau_IV), "delta_star": _num(mid),
            "delta_star_lo": _num(ds[0]), "delta_star_hi": _num(ds[1]),
            "delta_2star": _num(s.delta_2star), "delta_3star": _num(s.delta_3star),
            "C_I_cutoff": _num(p.coeff_I_cutoff), "scales": s}


def _simple_fits(run_dir: Path, cfg: Config) -> dict:
    """Regime fits from force.csv alone (when ``analysis/summary.json`` is absent)."""
    from .analysis.regimes import Predictions, analyze_force_curve
    from .io.runfiles import FORCE_CSV, read_force_csv

    cols = read_force_csv(run_dir / FORCE_CSV)
    load = cols["phase"] != "unload" if "phase" in cols else slice(None)
    pred = Predictions.from_scales(cfg.scales, spacing=cfg.domain.spacing)
    ra = analyze_force_curve(cols["depth"][load], cols["force"][load], pred)
    return ra.to_dict()


def _table_row(sc: SceneSpec, ent: dict, outdir: Path) -> dict:
    cfg = sc.config
    pr = _predictions(cfg)
    s = pr.pop("scales")
    row: dict[str, Any] = {"scene": sc.name, "status": ent.get("status", "pending")}
    row.update({k: v for k, v in sc.overrides.items()})
    row.update({"l_c": s.capillary_length, "l_curv": s.curvature_length,
                "eps": s.bendability, "gamma_over_Y": s.gamma_over_Y,
                "R_over_lc": s.R_over_lc, "n_particles": cfg.n_particles})
    fits = None
    run_dir = outdir / sc.name
    src = None
    if row["status"] == "done":
        sp = summary_path(run_dir)
        if sp.exists():
            try:
                fits = json.loads(sp.read_text())
                src = "analysis/summary.json"
            except (OSError, json.JSONDecodeError):
                fits = None
        if fits is None and run_complete(run_dir):
            try:
                fits = _simple_fits(run_dir, cfg)
                src = "force.csv (regime fits)"
            except Exception as e:  # noqa: BLE001
                row["analysis_error"] = _one_line(f"{type(e).__name__}: {e}")
    row["analysis_source"] = src
    for q, (_, kind, key, _unit) in QUANTITIES.items():
        meas = err = ratio = None
        pred = pr.get(q)
        if fits is not None:
            f = fits.get("regimes" if kind == "regime" else "transitions", {}).get(key, {})
            meas = _num(f.get("value"))
            err = _num(f.get("uncertainty"))
            fp = f.get("prediction")
            if kind == "regime" and _num(fp) is not None:
                pred = _num(fp)  # e.g. C_II over the measured window
            ratio = _num(f.get("ratio"))
        if ratio is None and meas is not None and pred:
            ratio = meas / pred
        row[q] = meas
        row[f"{q}_err"] = err
        row[f"{q}_pred"] = pred
        row[f"{q}_ratio"] = ratio
        if q == "delta_star":
            row["delta_star_pred_lo"] = pr["delta_star_lo"]
            row["delta_star_pred_hi"] = pr["delta_star_hi"]
    row["C_I_pred_cutoff"] = pr["C_I_cutoff"]
    row["wall_time"] = _num(ent.get("wall_time"))
    row["error"] = ent.get("error")
    if ent.get("analysis_error"):
        row["analysis_error"] = ent["analysis_error"]
    return row


def _write_table(path: Path, rows: list, swept: list) -> Path:
    cols = ["scene", "status"] + list(swept) + ["l_c", "l_curv", "eps", "gamma_over_Y",
                                                 "R_over_lc", "n_particles"]
    for q in QUANTITIES:
        cols += [q, f"{q}_err", f"{q}_pred", f"{q}_ratio"]
        if q == "delta_star":
            cols += ["delta_star_pred_lo", "delta_star_pred_hi"]
    cols += ["C_I_pred_cutoff", "analysis_source", "wall_time", "error", "analysis_error"]
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            out = []
            for c in cols:
                v = r.get(c)
                if v is None:
                    out.append("")
                elif isinstance(v, float):
                    out.append(repr(v))
                else:
                    out.append(str(v))
            w.writerow(out)
    os.replace(tmp, path)
    return path


def _write_plots(outdir: Path, rows: list) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for q, (label, _kind, _key, unit) in QUANTITIES.items():
        pts = [(r[f"{q}_pred"], r[q], r.get(f"{q}_err"), r["scene"]) for r in rows
               if r.get(q) is not None and r.get(f"{q}_pred") and r[q] > 0]
        fig, ax = plt.subplots(figsize=(4.6, 4.2))
        if pts:
            x = [p[0] for p in pts]
            y = [p[1] for p in pts]
            e = [p[2] or 0.0 for p in pts]
            ax.errorbar(x, y, yerr=e, fmt="o", ms=5, capsize=2, color="C0")
            lo = min(min(x), min(y)) / 1.5
            hi = max(max(x), max(y)) * 1.5
            if len(pts) <= 12:
                for xi, yi, _, nm in pts:
                    ax.annotate(nm, (xi, yi), fontsize=6, xytext=(3, 3),
                                textcoords="offset points")
        else:
            preds = [r[f"{q}_pred"] for r in rows if r.get(f"{q}_pred")]
            lo = min(preds) / 3 if preds else 1e-3
            hi = max(preds) * 3 if preds else 1.0
            ax.text(0.5, 0.5, "not measured in any scene\n(see sweep_table.csv)",
                    transform=ax.transAxes, ha="center", va="center", fontsize=9,
                    color="0.4")
        ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="y = x")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_xlabel(f"predicted [{unit}]")
        ax.set_ylabel(f"measured [{unit}]")
        ax.set_title(f"{label}: {len(pts)} of {len(rows)} scenes", fontsize=9)
        ax.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        p = outdir / f"sweep_{q}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
