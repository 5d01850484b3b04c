"""Run one indentation from a config and write its run directory: the Python API behind
``mdfilm run``.

>>> import mdfilm.run as mr
>>> res = mr.run("examples/quickstart.toml", out="runs/qs", overwrite=True)   # doctest: +SKIP
>>> res.depth, res.force          # SI arrays (m, N), one entry per record
>>> res.energies["stretch"]       # J, one array per active term
>>> res.final_positions           # (N, 3) m; res.sheet is the sheet mask
>>> mr.load_result("runs/qs")     # the same, read back from force.csv and trajectory.h5

The run directory (``out``; default ``<config dir>/<config stem>_run/``)::

    trajectory.h5   H5MD 1.1: positions, box, species, observables, topology, parameters
                    (see :mod:`mdfilm.io.h5md`)
    force.csv       step,time,depth,force,e_<term>...,volume,edge_radius,archimedes,fmax,
                    converged,n_iter,phase -- SI (m, N, J, m^3), one row per record; ``time``
                    is reduced time t/tau in dynamic mode and the cumulative relaxation
                    count in quasi-static mode (see :data:`mdfilm.io.runfiles.FORCE_CSV_DOC`)
    run.log         header (versions, threads, scales, box, terms and why, time step,
                    estimates), one line per record, errors with their traceback
    checkpoint.h5   the last checkpoint (every ``output.checkpoint_every`` s of wall time,
                    inside a depth too, after the relaxation, at the end of each loading
                    phase, at the end)
    diagnostic.h5   only after a failure: the state the run failed in
    run.lock        while the run goes: who holds the directory's lock (pid, host, since)

(every file, column and unit: docs/OUTPUTS.md). The directory is locked for the run's whole
life (:mod:`mdfilm.io.lock`): a second run, ``--resume`` or ``--overwrite`` into it is refused
(:class:`RunSetupError`). Before anything is allocated the run's peak memory is estimated
and compared with what the process may use (:mod:`mdfilm.io.resources`).

While running, the results are ``trajectory.h5.partial`` and ``force.csv.partial``; they get
their final names only when the run has finished, so a final name is a complete result. A
killed run leaves readable ``.partial`` files (the trajectory is written in HDF5 SWMR mode:
read it with ``h5py.File(p, "r", swmr=True)``) and its last checkpoint;
``run(..., resume=True)`` (``mdfilm run CONFIG --out DIR --resume``) continues it, and the
finished result is bit for bit the one an uninterrupted run gives (same thread count).

Errors: a bad config raises :class:`mdfilm.config.ConfigError` and bad arguments (an
existing output directory, nothing to resume, ...) :class:`RunSetupError`, both before any
file is written; a failure during the run raises :class:`RunFailed` after writing
``checkpoint.h5`` (the last good state), ``diagnostic.h5`` and the traceback in ``run.log``;
Ctrl-C (or SIGTERM in ``mdfilm run``) raises :class:`RunInterrupted`, whose ``resumable``
says whether a checkpoint is there for ``--resume``.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time as _time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import __version__
from .config import Config, ConfigError, load_config, parse_config
from .io import runfiles as rf
from .io.checkpoint import Checkpoint, read_checkpoint, write_checkpoint, write_diagnostic
from .io.h5md import TrajectoryWriter, count_rows, read_trajectory
from .io.lock import LOCK_FILES, RunDirLock, RunDirLocked
from .io.resources import budget_problem
from .io.runheader import fmt_m, run_parameters, write_header

__all__ = ["RunFailed", "RunInterrupted", "RunResult", "RunSetupError", "default_out_dir",
           "load_result", "run"]

#: Config keys that may differ between a run and its resumption (they do not change results).
RESUME_IGNORED_KEYS = ("output.checkpoint_every", "run.threads")

#: Seconds between the plain progress lines (when stderr is not a terminal).
PROGRESS_LINE_EVERY = 10.0

#: A stop signal received (its number), or None. A KeyboardInterrupt raised from a signal
#: handler is lost when it lands inside a finaliser or weakref callback ("Exception ignored
#: in ..."); the run then looks for this flag at every record and progress offer as well.
_STOP: list = [None]


def request_stop(signum: int) -> None:
    """Ask the running run to stop as after Ctrl-C (called from a signal handler)."""
    _STOP[0] = signum


def _check_stop() -> None:
    if _STOP[0] is not None:
        raise KeyboardInterrupt(f"signal {_STOP[0]}")


class RunSetupError(ValueError):
    """Bad arguments to a run (found before anything is written); ``str()`` is one line.

    ``option`` names the command-line option or argument concerned (``"--out"``, ...)."""

    def __init__(self, message: str, option: str | None = None):
        self.option = option
        super().__init__(" ".join(str(message).split()))


class RunFailed(RuntimeError):
    """A failure during the run. The run directory keeps the last good state
    (``checkpoint.h5``), ``diagnostic.h5`` and the traceback in ``run.log``."""

    def __init__(self, message: str, out_dir: Path | None = None):
        self.out_dir = out_dir
        super().__init__(" ".join(str(message).split()))


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a run. ``resumable``: a checkpoint is in ``out_dir``, so
    ``--resume`` continues the run; otherwise nothing can be resumed yet."""

    def __init__(self, out_dir: Path | None, resumable: bool):
        self.out_dir, self.resumable = out_dir, bool(resumable)
        super().__init__("interrupted")


# ---------------------------------------------------------------------------------------------
# The result
# ---------------------------------------------------------------------------------------------

@dataclass
class RunResult:
    """A run's force curve (SI) and final state.

    Attributes
    ----------
    depth, force : (R,) float64
        Depth (m) and force on the indenter (N) at each record.
    energies : dict str -> (R,) float64
        Energy of each active term (J), keyed by term name (``"stretch"``, ...).
    volume, edge_radius : (R,) float64
        Lifted volume (m^3) and mean radius of the sheet's perimeter (m).
    archimedes : (R,) float64
        ``|F - rho g V| / F`` (NaN when gravity is not on the whole interface).
    step : (R,) int64
        Integration steps / relaxation iterations at each record.
    time : (R,) float64
        Reduced time (dynamic mode) or cumulative relaxation count (quasi-static mode).
    phase : (R,) str
        ``"load"`` / ``"unload"``.
    columns : dict
        Every ``force.csv`` column.
    final_positions : (N, 3) float64
        Positions at the last record (m).
    sheet : (N,) bool
        The sheet mask.
    out_dir : Path
    wall_time : float
        Wall-clock seconds of this call (of the whole run for :func:`load_result`, if known).
    config : Config
    scene : Scene
        Built on first access for :func:`load_result`.
    already_finished : bool
        ``run(..., resume=True)`` found a finished run and did nothing.
    """

    depth: np.ndarray
    force: np.ndarray
    energies: dict
    volume: np.ndarray
    edge_radius: np.ndarray
    archimedes: np.ndarray
    step: np.ndarray
    time: np.ndarray
    phase: np.ndarray
    columns: dict
    final_positions: np.ndarray
    sheet: np.ndarray
    out_dir: Path
    wall_time: float
    config: Config
    _scene: Any = field(default=None, repr=False)
    already_finished: bool = False

    @property
    def scene(self):
        if self._scene is None:
            from .scene import Scene

            self._scene = Scene.from_config(self.config)
        return self._scene

    @property
    def n_records(self) -> int:
        return len(self.depth)


def _result_from_columns(cols: dict, *, final_positions, sheet, out_dir, wall_time, config,
                         scene=None, already_finished=False) -> RunResult:
    return RunResult(
        depth=cols["depth"], force=cols["force"],
        energies={c[2:]: cols[c] for c in cols if c.startswith("e_")},
        volume=cols["volume"], edge_radius=cols["edge_radius"], archimedes=cols["archimedes"],
        step=cols["step"], time=cols["time"], phase=cols["phase"], columns=cols,
        final_positions=final_positions, sheet=sheet, out_dir=Path(out_dir),
        wall_time=wall_time, config=config, _scene=scene, already_finished=already_finished)


def _rows_to_columns(rows: list[dict], columns: list[str]) -> dict:
    return {c: rf.column_array(c, [r[c] for r in rows]) for c in columns}


def load_result(out_dir, partial: bool = False) -> RunResult:
    """Read a run directory back: ``force.csv`` and the last frame of ``trajectory.h5``.

    With ``partial=True`` the ``.partial`` files of an unfinished (or killed) run are read
    when the final ones are absent. Raises ``FileNotFoundError`` when there is no result.
    """
    out = Path(out_dir)
    csv, traj = out / rf.FORCE_CSV, out / rf.TRAJECTORY
    if partial:
        if not csv.exists():
            csv = out / (rf.FORCE_CSV + rf.PARTIAL)
        if not traj.exists():
            traj = out / (rf.TRAJECTORY + rf.PARTIAL)
    for p in (csv, traj):
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such file (is {out} a finished run directory?)")
    cols = rf.read_force_csv(csv)
    n = count_rows(traj)[1]
    tr = read_trajectory(traj, frames=slice(n - 1, n) if n else slice(0, 0))
    cfg = parse_config(tomllib.loads(tr["config_toml"]))
    pos = tr["position"][-1] if len(tr["position"]) else tr["relaxed_position"]
    wall = float("nan")
    ck = out / rf.CHECKPOINT
    if ck.exists():
        try:
            wall = float(read_checkpoint(ck).meta.get("wall_total", float("nan")))
        except Exception:  # pragma: no cover - a damaged checkpoint does not hide the result
            pass
    return _result_from_columns(cols, final_positions=np.asarray(pos),
                                sheet=np.asarray(tr["species"]) == 1, out_dir=out,
                                wall_time=wall, config=cfg)


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------

def default_out_dir(config_path) -> Path:
    """``<config dir>/<config stem>_run``: where a run goes without ``--out``."""
    p = Path(config_path)
    return p.with_name(p.stem + "_run")


def frame_due(k: int, n_total: int, every: int) -> bool:
    """Is record ``k`` (0-based) of ``n_total`` a trajectory frame? Every ``every``-th record
    from the first, and always the last."""
    return k % every == 0 or k == n_total - 1


def _flatten(d: dict) -> dict:
    return {f"{t}.{k}": v for t, body in d.items() for k, v in body.items()}


def _default_of(dotted: str):
    """The documented default of a config key, or ``"<absent>"`` (required or unknown keys)."""
    import dataclasses

    from .config import TABLES

    t, _, k = dotted.partition(".")
    for f in dataclasses.fields(TABLES.get(t, ())) if t in TABLES else ():
        if f.name == k and f.default is not dataclasses.MISSING:
            return f.default
    return "<absent>"


def config_difference(stored: dict, current: dict,
                      ignored=RESUME_IGNORED_KEYS) -> tuple[str, Any, Any] | None:
    """The first key (in file order) whose value differs: ``(key, stored, current)``.

    A key absent on one side counts as its documented default (a run directory written before
    a key existed resumes, as long as the key is left at its default)."""
    a, b = _flatten(stored), _flatten(current)
    for k in list(b) + [k for k in a if k not in b]:
        if k in ignored:
            continue
        va, vb = a.get(k, _default_of(k)), b.get(k, _default_of(k))
        if type(va) is not type(vb) or va != vb:
            return k, va, vb
    return None


# ---------------------------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------------------------

class _Progress:
    """A tqdm bar (``"bar"``), plain lines every ~10 s (``"lines"``) or nothing."""

    def __init__(self, mode: str | None, total: int, initial: int, log: rf.RunLog):
        self.mode = mode
        self.total = total
        self.log = log
        self.t0 = _time.perf_counter()
        self.last_line = self.t0
        self.done0 = initial
        self.step0 = None
        self.bar = None
        if mode == "bar":
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover
                self.mode = "lines"
            else:
                import shutil

                # an explicit size: tqdm shows nothing where it reads the terminal's height as
                # unknown (-1), as in some pseudo-terminals
                cols, rows = shutil.get_terminal_size((100, 24))
                self.bar = tqdm(total=total, initial=initial, unit="rec", file=sys.stderr,
                                leave=True, ncols=cols if cols > 20 else 100,
                                nrows=rows if rows > 1 else 24, desc="indenting")

    def start(self, step: int) -> None:
        self.step0 = step
        self.t0 = _time.perf_counter()

    def update(self, k_done: int, step: int, depth_m: float, force_n: float,
               eta: float | None = None) -> None:
        """``eta``: the run's revised estimate of the time left (mdfilm.io.walltime); the
        bar's own ETA (records at a constant rate) underestimates, the depths cost more as
        the film folds."""
        now = _time.perf_counter()
        el = max(now - self.t0, 1e-9)
        rate = (step - (self.step0 or 0)) / el
        if self.bar is not None:
            self.bar.set_postfix_str(f"depth {depth_m * 1e3:.4g} mm, F {force_n * 1e3:.4g} mN, "
                                     f"{rate:.3g} steps/s"
                                     + (f", left ~{rf.human_seconds(eta)}" if eta is not None
                                        else ""), refresh=False)
            self.bar.update(k_done - self.bar.n)
        elif self.mode == "lines":
            if now - self.last_line >= PROGRESS_LINE_EVERY or k_done == self.total:
                self.last_line = now
                done = k_done - self.done0
                left = self.total - k_done
                if eta is None:
                    eta = el / done * left if done > 0 else float("nan")
                msg = (f"record {k_done}/{self.total}: depth {depth_m * 1e3:.4g} mm, "
                       f"F {force_n * 1e3:.4g} mN, {rate:.3g} steps/s, "
                       f"ETA {rf.human_seconds(eta)}")
                rf.echo_stderr(msg)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


# ---------------------------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------------------------

def run(config_or_path, out=None, overwrite: bool = False, resume: bool = False,
        quiet: bool = True, progress=None, log: Callable[[str], None] | None = None,
        threads: int | None = None) -> RunResult:
    """Run one indentation and write its run directory (see the module docstring).

    Parameters
    ----------
    config_or_path : Config or path
        A validated :class:`~mdfilm.config.Config` or a TOML file.
    out : path, optional
        The run directory. Default: ``<config dir>/<config stem>_run`` next to the config
        file, or a new temporary directory for a config that did not come from a file.
    overwrite : bool
        Replace the mdfilm files of an existing, non-empty ``out`` (other files are kept).
        Without it an existing non-empty ``out`` is refused.
    resume : bool
        Continue the run in ``out`` from its checkpoint. The config must be the one the run
        was started with (except ``output.checkpoint_every`` and ``run.threads``); a finished
        run is left alone (the result is returned with ``already_finished = True``).
    quiet : bool
        Print nothing (the default for the API; ``run.log`` is written regardless).
        Otherwise the header goes to stdout, warnings to stderr.
    progress : None, bool or "bar"/"lines"
        ``None``: a tqdm bar when stderr is a terminal, plain lines every ~10 s otherwise,
        nothing when ``quiet``. ``False`` for none.
    log : callable, optional
        Receives every line written to ``run.log`` (warnings prefixed ``warning:``) instead
        of the console.
    threads : int, optional
        numba threads (0 = all cores); default ``[run] threads``, or the checkpoint's count
        when resuming (bit-identical continuation needs the same count).

    Returns
    -------
    RunResult
    """
    _STOP[0] = None  # a stop asked of an earlier run in this process is not this one's
    return _Run(config_or_path, out, overwrite, resume, quiet, progress, log, threads).execute()


class _RunSetup:
    """The part of a run before anything is computed: arguments, the lock, the checks, the
    memory budget, the log."""

    def __init__(self, config_or_path, out, overwrite, resume, quiet, progress, log, threads):
        self.t_start = _time.perf_counter()
        if isinstance(config_or_path, Config):
            self.cfg = config_or_path
            self.config_path = Path(self.cfg.source) if self.cfg.source else None
        else:
            self.config_path = Path(config_or_path)
            self.cfg = load_config(self.config_path)
        self.overwrite, self.resume, self.quiet = bool(overwrite), bool(resume), bool(quiet)
        self.progress_mode = progress
        self.user_log = log
        self.threads_arg = threads
        if out is not None:
            self.out = Path(out)
        elif self.config_path is not None:
            self.out = default_out_dir(self.config_path)
        else:
            self.out = None  # a temporary directory, made when the checks have passed
        self.pending_log: list[str] = []
        self.log: rf.RunLog | None = None
        self.csv: rf.ForceCSV | None = None
        self.traj: TrajectoryWriter | None = None
        self.lock: RunDirLock | None = None
        self._made_out = False
        self.good = None          # (state, n_records, n_frames) after the last written record
        self.ck_records = -1      # records in the last checkpoint written
        self.rows: list[dict] = []

    # ------------------------------------------------------------------ paths
    def path(self, name: str) -> Path:
        return self.out / name

    @property
    def partial_csv(self) -> Path:
        return self.path(rf.FORCE_CSV + rf.PARTIAL)

    @property
    def partial_traj(self) -> Path:
        return self.path(rf.TRAJECTORY + rf.PARTIAL)

    # ------------------------------------------------------------------ logging
    def _sim_log(self, msg: str) -> None:
        msg = str(msg)
        if self.log is None:
            self.pending_log.append(msg)
        elif msg.startswith("warning: "):
            self.log.warning(msg[len("warning: "):])
        else:
            self.log.line(msg)

    def _open_log(self, append: bool) -> None:
        if self.user_log is not None:
            echo = warn = self.user_log
        elif self.quiet:
            echo = warn = None
        else:
            echo, warn = rf.echo_stdout, rf.echo_stderr
        self.log = rf.RunLog(self.path(rf.RUN_LOG), echo=echo, warn=warn, append=append)
        pending, self.pending_log = self.pending_log, []
        for m in pending:
            self._sim_log(m)

    # ------------------------------------------------------------------ the lock
    def _lock(self) -> None:
        """Take the run directory's lock (made first when absent) for the run's whole life."""
        out = self.out
        if out is None or (out.exists() and not out.is_dir()):
            return  # refused by _check_out
        if not out.exists():
            if self.resume:
                return  # refused by _check_out
            try:
                out.mkdir(parents=True)
            except OSError as e:
                raise RunSetupError(f"--out {out}: cannot create the directory "
                                    f"({e.strerror or type(e).__name__})", "--out") from None
            self._made_out = True
        self.lock = RunDirLock(out)
        try:
            warning = self.lock.acquire()
        except RunDirLocked as e:
            self.lock = None
            raise RunSetupError(str(e), "--out") from None
        except OSError as e:
            self.lock = None
            raise RunSetupError(f"--out {out}: cannot write in the directory "
                                f"({e.strerror or type(e).__name__})", "--out") from None
        if warning:
            self.pending_log.append("warning: " + warning)

    def _unlock(self, refused: bool = False) -> None:
        if self.lock is not None:
            self.lock.release(tidy=refused)  # a refused run leaves no trace
            self.lock = None
        if refused and self._made_out:
            try:
                self.out.rmdir()
            except OSError:
                pass

    # ------------------------------------------------------------------ checks (no files)
    def _check_threads(self) -> None:
        import numba

        t = self.threads_arg
        if t is None:
            return
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)):
            raise RunSetupError(f"--threads = {t!r}: expected an integer >= 0 (0 = all cores)",
                                "--threads")
        limit = int(numba.config.NUMBA_NUM_THREADS)
        if t < 0 or t > limit:
            raise RunSetupError(f"--threads = {t}: expected an integer in [0, {limit}] "
                                f"(0 = all cores; numba can use {limit} here)", "--threads")

    def _check_budget(self) -> None:
        """Refuse, before allocating, a run that does not fit in the memory it may use."""
        p = self.cfg.protocol
        n_rec = 2 * p.n_depths - 1 if p.unload else p.n_depths
        if self.cfg.domain.mesh == "graded":
            n = self.cfg.n_particles
            problem = budget_problem(n, n_rec, None)
        else:
            nx, ny = self.cfg.lattice_shape
            problem = budget_problem(nx * ny, n_rec, (nx, ny))
        if problem:
            raise RunSetupError(problem, "config")

    def _check_out(self) -> Checkpoint | None:
        if self.out is None:
            if self.resume:
                raise RunSetupError("--resume needs the run directory (--out)", "--out")
            return None
        out = self.out
        if self.resume and self.overwrite:
            raise RunSetupError("--overwrite and --resume cannot be used together: "
                                "--resume continues the run in --out, --overwrite replaces it",
                                "--resume")
        if out.exists() and not out.is_dir():
            raise RunSetupError(f"--out {out}: exists and is not a directory", "--out")
        if self.resume:
            return self._resume_checkpoint()
        if out.is_dir() and not self.overwrite and \
                any(p.name not in LOCK_FILES for p in out.iterdir()):
            raise RunSetupError(f"--out {out}: the directory exists and is not empty; use "
                                "--overwrite to replace its run files or --resume to continue "
                                "the run in it", "--out")
        return None

    def _resume_checkpoint(self) -> Checkpoint:
        out = self.out
        ckp = out / rf.CHECKPOINT
        if not out.is_dir():
            raise RunSetupError(f"--resume: {out} does not exist (nothing to resume)",
                                "--resume")
        if not ckp.is_file():
            raise RunSetupError(f"--resume: no {rf.CHECKPOINT} in {out} (nothing to "
                                "resume; start the run again, with --overwrite if the "
                                "directory is not empty)", "--resume")
        try:
            ck = read_checkpoint(ckp)
        except Exception as e:
            raise RunSetupError(f"--resume: cannot read {ckp}: "
                                f"{type(e).__name__}: {e}", "--resume") from None
        self._check_same_config(ck)
        return ck

    def _check_same_config(self, ck: Checkpoint) -> None:
        try:
            stored = tomllib.loads(ck.config_toml)
        except tomllib.TOMLDecodeError as e:  # pragma: no cover - we wrote it
            raise RunSetupError(f"--resume: the checkpoint's config is damaged ({e})",
                                "--resume") from None
        diff = config_difference(stored, self.cfg.to_dict())
        if diff is not None:
            key, old, new = diff
            from .config import _fmt_value  # the config module's TOML-style formatting

            raise ConfigError(key, new, f"{_fmt_value(old)}, the value the run in {self.out} "
                              "was started with", problem="differs from the checkpoint's "
                              "config", hint="a resumed run must use the same config; start a "
                              "new run (another --out, or --overwrite) to change it",
                              source=self.cfg.source)

    def _finished(self) -> bool:
        return (self.path(rf.TRAJECTORY).is_file() and self.path(rf.FORCE_CSV).is_file()
                and not self.partial_traj.exists() and not self.partial_csv.exists())

    def _resume_source(self, ck: Checkpoint, n: int) -> Path:
        src = self.partial_traj if self.partial_traj.exists() else self.path(rf.TRAJECTORY)
        if not src.exists():
            raise RunSetupError(f"--resume: no {rf.TRAJECTORY}{rf.PARTIAL} in {self.out} "
                                "to continue", "--resume")
        try:
            n_part, n_frames, n_records = count_rows(src)
        except Exception as e:
            raise RunSetupError(f"--resume: cannot read {src}: {type(e).__name__}: {e}",
                                "--resume") from None
        if n_part != n:
            raise RunSetupError(f"--resume: {src} holds {n_part} particles, the config "
                                f"makes {n}", "--resume")
        if n_frames < ck.n_frames or n_records < ck.n_records:
            raise RunSetupError(f"--resume: {src} holds {n_frames} frames and {n_records} "
                                f"records, fewer than the checkpoint's {ck.n_frames} and "
                                f"{ck.n_records}", "--resume")
        return src

    def _build(self, ck: Checkpoint | None):
        """The scene, the system and the simulation (the first allocations)."""
        from .scene import Scene
        from .simulation import Simulation

        scene = Scene.from_config(self.cfg)
        if self.threads_arg is not None:
            threads = int(self.threads_arg)
        elif ck is not None:
            threads = ck.threads
        else:
            threads = int(self.cfg.run.threads)
        system = scene.build_system(threads=threads or None)
        # the Simulation refuses an explicit dt above this scene's stability limit (ConfigError)
        sim = Simulation(scene, system=system, log=self._sim_log)
        self.scene, self.sim = scene, sim


class _Run(_RunSetup):
    """One run: the setup, the writers, the loop, the checkpoints, the failure and the end."""

    # ------------------------------------------------------------------ main
    def execute(self) -> RunResult:
        self._check_threads()
        self._check_budget()
        self._lock()
        try:
            ck = self._setup()
        except BaseException:
            self._unlock(refused=True)
            raise
        if isinstance(ck, RunResult):  # a finished run, nothing to resume
            self._unlock()
            return ck
        try:
            return self._start(ck)
        finally:
            self._unlock()

    def _setup(self):
        """Every check (nothing written yet): the checkpoint to resume from, or the result
        of a finished run."""
        ck = self._check_out()
        if ck is not None and ck.finished and self._finished():
            res = load_result(self.out)
            res.already_finished = True
            if self.user_log is not None:
                self.user_log(f"{self.out}: the run has already finished; nothing to do")
            return res
        self._build(ck)
        self.src = self._resume_source(ck, self.scene.lattice.n) if ck is not None else None
        return ck

    def _start(self, ck: Checkpoint | None) -> RunResult:
        # ---- every check has passed: from here on, files are written
        if self.out is None:
            self.out = Path(tempfile.mkdtemp(prefix="mdfilm_run_"))
        removed = []
        if self.overwrite and self.out.is_dir():
            removed = rf.remove_run_files(self.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self._open_log(append=ck is not None)
        if ck is not None:
            self.log.file_only("=" * 78)
            mid = str(ck.state.get("mid_kind", "")) if ck.state.get("mid_kind") else ""
            self.log.line(f"resuming {self.out} from its checkpoint: {ck.n_records} records, "
                          f"{ck.n_frames} frames" + (f" (inside a depth: {_MID_NAMES[mid]}, "
                                                     f"step {ck.state['step']})" if mid else ""))
        if removed:
            self.log.line(f"--overwrite: removed {', '.join(removed)} from {self.out}")
        try:
            write_header(self, ck)
            self._open_writers(ck, self.src)
        except BaseException as e:
            self._close_writers()
            self.log.file_only(traceback.format_exc())
            msg = " ".join(f"{type(e).__name__}: {e}".split())
            self.log.line(f"run failed before it started: {msg}")
            self.log.close()
            if isinstance(e, KeyboardInterrupt):
                raise RunInterrupted(self.out, self.path(rf.CHECKPOINT).exists()) from e
            if isinstance(e, SystemExit):
                raise
            raise RunFailed(f"{msg} (before the run started; traceback in "
                            f"{self.path(rf.RUN_LOG)})", self.out) from e
        return self._loop(ck)

    # ------------------------------------------------------------------ writers
    def _open_writers(self, ck: Checkpoint | None, src: Path | None) -> None:
        scene, sim, cfg = self.scene, self.sim, self.cfg
        units = scene.units
        lat = scene.lattice
        self.columns = rf.force_columns(scene.active)
        self.n_total = len(sim.schedule)
        self.every = int(cfg.output.trajectory_every)
        dynamic = cfg.protocol.mode == "dynamic"
        kw = dict(
            flat_positions=lat.positions * units.length,
            box=np.asarray(lat.box, dtype=np.float64) * units.length,
            z_edge=2.0 * (cfg.indenter.depth + cfg.indenter.radius),
            species=lat.is_sheet.astype(np.int32),
            connectivity={"bonds": lat.sheet_bonds, "liquid_bonds": lat.liquid_bonds,
                          "triangles": lat.triangles, "hinges": lat.hinges},
            columns=self.columns, energy_columns=[f"e_{t}" for t in scene.active],
            parameters=run_parameters(self, _flatten), velocity=dynamic,
            time_unit=("reduced time t/tau" if dynamic else "cumulative relaxation count"),
            creator_version=__version__)
        if ck is None:
            self.rows = []
            self.csv = rf.ForceCSV(self.partial_csv, self.columns)
            self.traj = TrajectoryWriter(self.partial_traj, **kw)
            self.n_frames = 0
            return
        # resume: the records and frames up to the checkpoint, nothing after it
        self.rows = [rf.record_row(r, units, scene.active) for r in ck.records]
        tmp = self.path(rf.TRAJECTORY + rf.PARTIAL + rf.TMP)
        self.traj = TrajectoryWriter(tmp, prefill=(src, ck.n_records, ck.n_frames), **kw)
        os.replace(tmp, self.partial_traj)
        self.traj.path = self.partial_traj
        if src != self.partial_traj and src.exists():
            src.unlink()  # a final trajectory.h5 left by a run killed while finishing
        final_csv = self.path(rf.FORCE_CSV)
        if final_csv.exists():
            final_csv.unlink()
        self.csv = rf.ForceCSV(self.partial_csv, self.columns, self.rows)
        self.n_frames = ck.n_frames
        sim.restore(ck.state, ck.records)
        self.good = (ck.state, ck.n_records, ck.n_frames)
        self.ck_records = ck.n_records

    def _close_writers(self) -> None:
        for w in (self.csv, self.traj):
            if w is not None:
                try:
                    w.close()
                except Exception:  # pragma: no cover - closing after a disk error
                    pass

    # ------------------------------------------------------------------ checkpoints
    def _checkpoint(self, state, n_records: int, n_frames: int) -> None:
        records = self.sim.records[:n_records]
        write_checkpoint(self.path(rf.CHECKPOINT), state=state, records=records,
                         terms=self.scene.active, config_toml=self.cfg.to_toml(),
                         n_frames=n_frames, threads=self.sim.system.threads,
                         meta={"mdfilm_version": __version__,
                               "wall_total": self.wall_before + _time.perf_counter()
                               - self.t_start})
        self.ck_records = n_records
        self.last_ck = _time.perf_counter()
        mid = state.get("mid_kind")
        self.log.file_only(f"checkpoint: {n_records} records, {n_frames} frames"
                           + (f", inside a depth ({_MID_NAMES[mid]}, step {state['step']})"
                              if mid else ""))

    def _on_progress(self, sim, mid: Callable[[], dict]) -> None:
        """Every ~100 iterations/steps inside a depth: a checkpoint when it is due."""
        _check_stop()
        if _time.perf_counter() - self.last_ck < self.cfg.output.checkpoint_every:
            return
        state = sim.state()
        state.update(mid())
        self._checkpoint(state, len(sim.records), self.n_frames)

    def _on_record(self, sim, rec) -> None:
        _check_stop()
        units = self.scene.units
        k = len(sim.records) - 1
        row = rf.record_row(rec, units, self.scene.active)
        self.rows.append(row)
        self.csv.write(row)
        self.traj.append_record(row, flush=False)
        frame = frame_due(k, self.n_total, self.every)
        if frame:
            vel = sim.system.vel * units.length if self.traj.velocity else None
            self.traj.append_frame(row, sim.system.pos * units.length, vel, flush=False)
            self.n_frames += 1
        self.traj.f.flush()
        self.log.file_only(
            f"record {k + 1}/{self.n_total} [{rec.phase}]: depth {row['depth']:.6g} m, force "
            f"{row['force']:.6g} N, step {row['step']}, n_iter {row['n_iter']}, fmax "
            f"{rec.fmax:.3g} gamma a, converged {row['converged']}"
            + (", frame" if frame else ""))
        state = getattr(sim, "last_good", None)
        if not isinstance(state, dict) or int(state.get("index", -1)) != sim.index:
            state = sim.state()
        self.good = (state, k + 1, self.n_frames)
        eta = self.revision.log_record(self.log, k + 1, int(row["n_iter"]))  # io.walltime
        self.prog.update(k + 1, sim.step, row["depth"], row["force"], eta)
        # the end of the loading leg (the end of the run gets its own checkpoint)
        end_of_phase = sim.index == sim.n_load < len(sim.schedule)
        last = sim.index >= len(sim.schedule)  # the final checkpoint follows at once
        if not last and (end_of_phase or _time.perf_counter() - self.last_ck
                         >= self.cfg.output.checkpoint_every):
            self._checkpoint(*self.good)

    # ------------------------------------------------------------------ the loop
    def _progress_mode(self) -> str | None:
        p = self.progress_mode
        if p is False or (p is None and self.quiet):
            return None
        if p in ("bar", "lines"):
            return p
        try:
            tty = sys.stderr.isatty()
        except Exception:  # pragma: no cover
            tty = False
        return "bar" if tty else "lines"

    def _loop(self, ck: Checkpoint | None) -> RunResult:
        sim, L, units = self.sim, self.log, self.scene.units
        self.wall_before = float(ck.meta.get("wall_total", 0.0)) if ck is not None else 0.0
        self.last_ck = _time.perf_counter()
        n_done = ck.n_records if ck is not None else 0
        self.prog = _Progress(self._progress_mode(), len(sim.schedule), n_done, L)
        sim.on_progress = self._on_progress
        try:
            if not sim.relaxed:
                L.line("relaxing the flat start...")
                sim.relax_flat()
                self.traj.set_relaxed(sim.system.pos * units.length)
                self.good = (sim.state(), 0, 0)
                self._checkpoint(*self.good)
            self.prog.start(sim.step)
            self.revision.mark()
            L.line(f"indenting: {len(sim.schedule) - sim.index} records to go")
            sim.run(on_record=self._on_record)
            self.prog.close()
            sim.on_progress = None
            self._checkpoint(sim.state(), len(sim.records), self.n_frames)
        except BaseException as e:
            sim.on_progress = None
            self.prog.close()
            self._fail(e)
            raise AssertionError("unreachable")  # pragma: no cover
        return self._finish()

    def _fail(self, e: BaseException):
        from .simulation import StopRun

        L = self.log
        tb = traceback.format_exc()
        interrupted = isinstance(e, KeyboardInterrupt)
        if isinstance(e, StopRun):
            msg = f"the run stopped: {e}"
        elif interrupted:
            msg = "interrupted"
        else:
            msg = f"{type(e).__name__}: {e}"
        msg = " ".join(msg.split())
        L.file_only(f"error: {msg}")
        L.file_only(tb)
        kept = self._keep_state(e, msg, tb)
        self._close_writers()
        L.line(f"run failed: {msg}; kept {', '.join(kept) or 'nothing'}; the traceback is in "
               f"{rf.RUN_LOG}")
        L.close()
        if interrupted:
            raise RunInterrupted(self.out, self.path(rf.CHECKPOINT).exists()) from e
        hint = f" (last good state in {self.out / rf.CHECKPOINT}; traceback in " \
               f"{self.out / rf.RUN_LOG})" if self.good is not None else \
               f" (traceback in {self.out / rf.RUN_LOG})"
        raise RunFailed(msg + hint, self.out) from e

    def _keep_state(self, e: BaseException, msg: str, tb: str) -> list[str]:
        """After a failure: diagnostic.h5 (the state it failed in) and the last good
        checkpoint, unless a later one (inside a depth) is already written."""
        sim, L, units = self.sim, self.log, self.scene.units
        kept = []
        try:
            arrays = {"position_m": sim.system.pos * units.length,
                      "velocity_m_per_tau": sim.system.vel * units.length,
                      "force_N": sim.system.force * units.force,
                      "is_sheet": self.scene.lattice.is_sheet.astype(np.int8)}
            diag = getattr(e, "diagnostic", None)
            if isinstance(diag, np.ndarray) and diag.shape == sim.system.pos.shape:
                arrays["stop_position_m"] = diag * units.length
            write_diagnostic(self.path(rf.DIAGNOSTIC), message=msg, traceback_text=tb,
                             arrays=arrays,
                             attrs={"depth_m": float(sim.indenter.depth) * units.length,
                                    "step": int(sim.step), "n_records": len(sim.records),
                                    "config_toml": self.cfg.to_toml()})
            kept.append(rf.DIAGNOSTIC)
        except Exception as e2:  # pragma: no cover - e.g. the disk is full
            L.file_only(f"could not write {rf.DIAGNOSTIC}: {e2}")
        if self.good is not None:
            try:
                if self.good[1] != self.ck_records or not self.path(rf.CHECKPOINT).exists():
                    self._checkpoint(*self.good)
                kept.append(f"{rf.CHECKPOINT} ({self.good[1]} records)")
            except Exception as e2:  # pragma: no cover
                L.file_only(f"could not write {rf.CHECKPOINT}: {e2}")
        elif self.path(rf.CHECKPOINT).exists():
            kept.append(f"{rf.CHECKPOINT} (inside the flat relaxation)")
        return kept

    def _finish(self) -> RunResult:
        sim, L, units = self.sim, self.log, self.scene.units
        self._close_writers()
        rf.atomic_replace(self.partial_traj, self.path(rf.TRAJECTORY))
        rf.atomic_replace(self.partial_csv, self.path(rf.FORCE_CSV))
        diag = self.path(rf.DIAGNOSTIC)
        if diag.exists():  # an earlier failure's snapshot; its traceback stays in run.log
            diag.unlink()
            L.line(f"removed the {rf.DIAGNOSTIC} of the earlier failure (now resumed)")
        wall = _time.perf_counter() - self.t_start
        last = self.rows[-1] if self.rows else None
        if sim.system.governor is not None:
            L.line(f"threads: {sim.system.governor.describe()}")
        L.line(f"done: {len(self.rows)} records, {self.n_frames} frames in {rf.human_seconds(wall)}"
               + (f"; last depth {fmt_m(last['depth'])}, force {last['force'] * 1e3:.4g} mN"
                  if last else ""))
        for name in (rf.FORCE_CSV, rf.TRAJECTORY, rf.RUN_LOG, rf.CHECKPOINT):
            L.file_only(f"  wrote {self.out / name}")
        L.close()
        cols = _rows_to_columns(self.rows, self.columns)
        return _result_from_columns(cols, final_positions=sim.system.pos * units.length,
                                    sheet=self.scene.lattice.is_sheet.copy(), out_dir=self.out,
                                    wall_time=wall, config=self.cfg, scene=self.scene)


#: What a mid-depth checkpoint interrupted (its state's ``mid_kind``).
_MID_NAMES = {"flat": "the flat relaxation", "qs": "a relaxation", "dyn": "the dynamics"}
