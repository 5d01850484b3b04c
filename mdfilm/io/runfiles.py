"""The files of a run directory: names, ``force.csv``, ``run.log`` and atomic writes.

A run directory (``mdfilm run CONFIG --out DIR``) holds::

    trajectory.h5     H5MD 1.1 trajectory, observables, topology and parameters (mdfilm.io.h5md)
    force.csv         the force curve, one row per record, SI (see FORCE_CSV_DOC)
    run.log           the run header (versions, scales, terms and why), progress, errors
    checkpoint.h5     the last checkpoint: enough to continue the run bit for bit
    diagnostic.h5     only after a failure: the state the run failed in

While the run is going, the two result files are written as ``trajectory.h5.partial`` and
``force.csv.partial`` and renamed to their final names only when the run finishes, so a final
name always means a complete result. ``checkpoint.h5`` is written to a temporary name and
moved into place with :func:`os.replace`, so it is always a complete checkpoint.
"""
from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

TRAJECTORY = "trajectory.h5"
FORCE_CSV = "force.csv"
RUN_LOG = "run.log"
CHECKPOINT = "checkpoint.h5"
DIAGNOSTIC = "diagnostic.h5"
PARTIAL = ".partial"
TMP = ".tmp"

#: Every file name mdfilm may write into a run directory (``--overwrite`` removes only these).
RUN_FILES = (TRAJECTORY, FORCE_CSV, RUN_LOG, CHECKPOINT, DIAGNOSTIC,
             TRAJECTORY + PARTIAL, FORCE_CSV + PARTIAL, CHECKPOINT + TMP,
             TRAJECTORY + PARTIAL + TMP, DIAGNOSTIC + TMP, FORCE_CSV + PARTIAL + TMP)

FORCE_CSV_DOC = """\
force.csv: one row per record (every scheduled depth), comma separated, one header line.

  step          integration steps (dynamic) or relaxation iterations (quasi-static) so far
  time          reduced time t/tau (dynamic mode) or the cumulative relaxation count
                (quasi-static mode): not a physical time, the model's dynamics is fictitious
  depth         indenter depth delta [m] (its lowest point below the flat interface z = 0)
  force         F [N] on the indenter, > 0 when the film pushes it up
  e_<term>      energy of each active term [J], in the order the terms run
  volume        lifted volume [m^3], weighted as the active gravity term weights it
  edge_radius   mean distance of the sheet's perimeter particles from the axis [m]
  archimedes    |F - rho g V| / F (-): 0 at equilibrium when gravity acts on the whole
                interface; nan otherwise
  fmax          largest per-particle force norm at the record [N]
  converged     1 if the quasi-static relaxation met its tolerance (always 0 in dynamic mode)
  n_iter        iterations (quasi-static) or steps (dynamic) since the previous record
  phase         "load" or "unload"
"""


# ---------------------------------------------------------------------------------------------
# force.csv
# ---------------------------------------------------------------------------------------------

def force_columns(active: Sequence[str]) -> list[str]:
    """The ``force.csv`` columns for a run with these active terms."""
    return (["step", "time", "depth", "force"] + [f"e_{t}" for t in active]
            + ["volume", "edge_radius", "archimedes", "fmax", "converged", "n_iter", "phase"])


#: SI unit of each column (``e_*`` are J); ``time`` is reduced, see FORCE_CSV_DOC.
COLUMN_UNITS = {"step": "1", "time": "reduced (tau, or relaxation count)", "depth": "m",
                "force": "N", "volume": "m^3", "edge_radius": "m", "archimedes": "1",
                "fmax": "N", "converged": "1", "n_iter": "1", "phase": ""}


def column_unit(name: str) -> str:
    return "J" if name.startswith("e_") else COLUMN_UNITS.get(name, "")


def record_row(rec, units, active: Sequence[str]) -> dict:
    """One :class:`mdfilm.simulation.Record` (reduced) as a ``force.csv`` row (SI).

    The conversions are plain float64 products, so the same record always gives the same bits.
    """
    row = {"step": int(rec.step), "time": float(rec.time),
           "depth": float(rec.depth) * units.length, "force": float(rec.force) * units.force}
    for t in active:
        row[f"e_{t}"] = float(rec.energies[t]) * units.energy
    row["volume"] = float(rec.volume) * units.volume
    row["edge_radius"] = float(rec.edge_radius) * units.length
    row["archimedes"] = float(rec.archimedes)
    row["fmax"] = float(rec.fmax) * units.force
    row["converged"] = int(bool(rec.converged))
    row["n_iter"] = int(rec.n_iter)
    row["phase"] = str(rec.phase)
    return row


def format_value(v) -> str:
    """A CSV field: ``repr`` of floats (shortest string that reads back to the same bits)."""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    return str(v)


class ForceCSV:
    """Writer of ``force.csv`` (flushed after every row).

    Parameters
    ----------
    path : path
        Usually ``force.csv.partial``; created (truncated).
    columns : list of str
        From :func:`force_columns`.
    rows : iterable of dict, optional
        Rows to write first (a resumed run rewrites the checkpointed records).
    """

    def __init__(self, path, columns: Sequence[str], rows: Iterable[dict] = ()):
        self.path = Path(path)
        self.columns = list(columns)
        self._f = open(self.path, "w", newline="", encoding="utf-8")
        self._f.write(",".join(self.columns) + "\n")
        self.n_rows = 0
        for r in rows:
            self._write(r)
        self.flush()

    def _write(self, row: dict) -> None:
        self._f.write(",".join(format_value(row[c]) for c in self.columns) + "\n")
        self.n_rows += 1

    def write(self, row: dict) -> None:
        self._write(row)
        self.flush()

    def flush(self) -> None:
        self._f.flush()
        try:
            os.fsync(self._f.fileno())
        except OSError:  # pragma: no cover - e.g. a pipe
            pass

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            self._f.close()


class ForceCSVError(ValueError):
    """A damaged ``force.csv`` (one line naming the file and the line)."""


def _parse_row(fields: list[str], header: list[str]) -> list:
    out = []
    for c, v in zip(header, fields):
        if c == "phase":
            out.append(v)
        elif c in ("step", "converged", "n_iter"):
            out.append(int(v))
        else:
            out.append(float(v))
    return out


def read_force_csv(path, cut_tail: bool | None = None) -> dict[str, np.ndarray]:
    """``force.csv`` as a dict column -> array (numbers as float64/int64, ``phase`` as str).

    A run writes whole rows, flushed one by one, but a run killed mid-write (or a file cut
    short by a full disk) can end in a partial row. ``cut_tail`` (default: for a
    ``.partial`` file) drops such a last row, and :attr:`dropped_rows` (the function's) says
    how many were; otherwise, and for a damaged row anywhere else, :class:`ForceCSVError`.
    """
    p = Path(path)
    cut_tail = p.name.endswith(PARTIAL) if cut_tail is None else cut_tail
    with open(p, encoding="utf-8") as f:
        text = f.read()
    lines = text.split("\n")
    header = lines[0].strip().split(",")
    complete = text.endswith("\n")
    rows = []
    read_force_csv.dropped_rows = 0
    for k, line in enumerate(lines[1:], 2):
        line = line.strip()
        if not line:
            continue
        fields = line.split(",")
        last = k == len(lines) or (k == len(lines) - 1 and not lines[-1].strip())
        try:
            if len(fields) != len(header) or (last and not complete):
                raise ValueError(f"{len(fields)} of {len(header)} fields"
                                 + ("" if complete or not last else ", no end of line"))
            rows.append(_parse_row(fields, header))
        except ValueError as e:
            if last and cut_tail:
                read_force_csv.dropped_rows = 1
                break
            raise ForceCSVError(f"{p}: line {k} is damaged ({e}): the file was cut "
                                "mid-row or edited") from None
    return {c: column_array(c, [r[j] for r in rows]) for j, c in enumerate(header)}


def column_array(column: str, values) -> np.ndarray:
    """The values of one ``force.csv`` column as an array of its type: ``phase`` str;
    ``step``, ``converged``, ``n_iter`` int64; the rest float64."""
    if column == "phase":
        return np.array(values, dtype=str)
    if column in ("step", "converged", "n_iter"):
        return np.array(values, dtype=np.int64)
    return np.array(values, dtype=np.float64)


read_force_csv.dropped_rows = 0


# ---------------------------------------------------------------------------------------------
# run.log
# ---------------------------------------------------------------------------------------------

class RunLog:
    """``run.log`` plus the console.

    :meth:`line` writes a line to the file (time-stamped) and passes it to ``echo`` (the
    console, or the caller's ``log`` callable); :meth:`warning` prefixes ``warning:`` and uses
    ``warn`` instead; :meth:`file_only` writes to the file only (tracebacks, per-record lines).
    """

    def __init__(self, path, echo: Callable[[str], None] | None = None,
                 warn: Callable[[str], None] | None = None, append: bool = False):
        self.path = Path(path)
        self._f = open(self.path, "a" if append else "w", encoding="utf-8")
        self.echo = echo
        self.warn = warn
        self._t0 = time.perf_counter()

    def _file(self, text: str) -> None:
        if self._f.closed:
            return
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        for ln in str(text).splitlines() or [""]:
            self._f.write(f"{stamp} {ln}\n")
        self._f.flush()

    def line(self, text: str = "") -> None:
        self._file(text)
        if self.echo is not None:
            self.echo(text)

    def warning(self, text: str) -> None:
        msg = f"warning: {text}"
        self._file(msg)
        if self.warn is not None:
            self.warn(msg)

    def file_only(self, text: str) -> None:
        self._file(text)

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def echo_stdout(text: str) -> None:
    print(text, file=sys.stdout, flush=True)


def echo_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------
# atomic files
# ---------------------------------------------------------------------------------------------

def fsync_path(path) -> None:
    """Flush a closed file's data to disk (best effort)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def atomic_replace(tmp, final) -> None:
    """``os.replace(tmp, final)`` after flushing ``tmp`` to disk."""
    fsync_path(tmp)
    os.replace(tmp, final)


#: Directories mdfilm writes in a run directory (``analysis/`` by ``mdfilm analyze``): they
#: describe the old run, so ``--overwrite`` removes them too.
RUN_DIRS = ("analysis",)


def remove_run_files(out_dir) -> list[str]:
    """Delete what mdfilm writes in ``out_dir`` (``--overwrite``): :data:`RUN_FILES` and
    :data:`RUN_DIRS`; return their names. Other files are left alone."""
    import shutil

    removed = []
    for name in RUN_FILES:
        p = Path(out_dir) / name
        if p.is_file() or p.is_symlink():
            p.unlink()
            removed.append(name)
    for name in RUN_DIRS:
        p = Path(out_dir) / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
            removed.append(name + "/")
    return removed


def human_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000.0
    return f"{n:.3g} TB"  # pragma: no cover


def human_seconds(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    if s < 60:
        return f"{s:.1f} s"
    if s < 3600:
        return f"{s / 60:.1f} min"
    if s < 86400:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


__all__ = [
    "CHECKPOINT", "DIAGNOSTIC", "FORCE_CSV", "FORCE_CSV_DOC", "PARTIAL", "RUN_DIRS", "RUN_FILES",
    "RUN_LOG",
    "TMP", "TRAJECTORY", "ForceCSV", "ForceCSVError", "RunLog", "atomic_replace", "column_unit", "force_columns",
    "format_value", "read_force_csv", "record_row", "remove_run_files",
]
