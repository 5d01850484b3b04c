"""Checkpoints (``checkpoint.h5``) and the failure snapshot (``diagnostic.h5``).

A checkpoint holds everything a run needs to continue bit for bit:

* ``state/``: :meth:`mdfilm.simulation.Simulation.state` (arrays as datasets, scalars as
  attributes, types kept), which includes the step counter (the whole RNG state of the
  counter-based thermostat noise) and the neighbour list;
* ``records/``: every record so far, column by column (reduced units, as in memory);
* the config TOML the run was started with, the thread count (the force sums are reduced per
  thread chunk, so a different count changes the last bits), the number of trajectory frames
  and records written.

It is written to ``checkpoint.h5.tmp`` and moved over ``checkpoint.h5`` with ``os.replace``,
so ``checkpoint.h5`` is always a complete checkpoint.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import h5py
import numpy as np

from .runfiles import TMP, atomic_replace

CHECKPOINT_FORMAT = 1

_SCALARS = ("step", "time", "depth", "force", "volume", "edge_radius", "archimedes", "fmax",
            "converged", "n_iter", "phase")


@dataclass
class Checkpoint:
    """A checkpoint as :func:`read_checkpoint` reads it: the simulation ``state``, the
    ``records`` so far, the run's ``config_toml``, the counts of records and trajectory frames
    written, the thread count it ran with, and ``meta`` (the writer's attributes and the term
    names, ``meta["terms"]``)."""

    state: dict
    records: list
    config_toml: str
    n_records: int
    n_frames: int
    threads: int
    meta: dict

    @property
    def finished(self) -> bool:
        return str(self.state.get("phase")) == "done"


# ---------------------------------------------------------------------------------------------
# records <-> columns
# ---------------------------------------------------------------------------------------------

def records_to_columns(records: Sequence, terms: Sequence[str]) -> dict[str, np.ndarray]:
    cols: dict[str, np.ndarray] = {
        "step": np.array([r.step for r in records], dtype=np.int64),
        "time": np.array([r.time for r in records], dtype=np.float64),
        "depth": np.array([r.depth for r in records], dtype=np.float64),
        "force": np.array([r.force for r in records], dtype=np.float64),
        "volume": np.array([r.volume for r in records], dtype=np.float64),
        "edge_radius": np.array([r.edge_radius for r in records], dtype=np.float64),
        "archimedes": np.array([r.archimedes for r in records], dtype=np.float64),
        "fmax": np.array([r.fmax for r in records], dtype=np.float64),
        "converged": np.array([bool(r.converged) for r in records], dtype=np.bool_),
        "n_iter": np.array([r.n_iter for r in records], dtype=np.int64),
        "phase": np.array([str(r.phase).encode() for r in records], dtype="S16"),
    }
    for t in terms:
        cols[f"energy/{t}"] = np.array([r.energies[t] for r in records], dtype=np.float64)
    return cols


def columns_to_records(group: h5py.Group, terms: Sequence[str]) -> list:
    from ..simulation import Record

    n = group["step"].shape[0]
    arrays = {k: group[k][...] for k in _SCALARS}
    energies = {t: group[f"energy/{t}"][...] for t in terms}
    out = []
    for i in range(n):
        out.append(Record(
            step=int(arrays["step"][i]), time=float(arrays["time"][i]),
            depth=float(arrays["depth"][i]), force=float(arrays["force"][i]),
            energies={t: float(energies[t][i]) for t in terms},
            volume=float(arrays["volume"][i]), edge_radius=float(arrays["edge_radius"][i]),
            archimedes=float(arrays["archimedes"][i]), fmax=float(arrays["fmax"][i]),
            converged=bool(arrays["converged"][i]), n_iter=int(arrays["n_iter"][i]),
            phase=arrays["phase"][i].decode()))
    return out


# ---------------------------------------------------------------------------------------------
# state dict <-> group
# ---------------------------------------------------------------------------------------------

def _put_state(g: h5py.Group, state: Mapping) -> None:
    for k, v in state.items():
        if isinstance(v, np.ndarray):
            g.create_dataset(k, data=v)
        elif isinstance(v, (bool, np.bool_)):
            g.attrs[k] = np.bool_(v)
            g.attrs[f"{k}.type"] = "bool"
        elif isinstance(v, (int, np.integer)):
            g.attrs[k] = np.int64(v)
            g.attrs[f"{k}.type"] = "int"
        elif isinstance(v, (float, np.floating)):
            g.attrs[k] = np.float64(v)
            g.attrs[f"{k}.type"] = "float"
        elif isinstance(v, str):
            g.attrs[k] = v
            g.attrs[f"{k}.type"] = "str"
        elif v is None:
            g.attrs[k] = ""
            g.attrs[f"{k}.type"] = "none"
        else:
            g.create_dataset(k, data=np.asarray(v))


def _get_state(g: h5py.Group) -> dict:
    st: dict = {}
    for k in g:
        st[k] = g[k][...]
    cast = {"bool": bool, "int": int, "float": float, "str": str, "none": lambda v: None}
    for k in g.attrs:
        if k.endswith(".type"):
            continue
        kind = g.attrs.get(f"{k}.type", "str")
        v = g.attrs[k]
        if isinstance(v, bytes):
            v = v.decode()
        st[k] = cast[str(kind)](v)
    return st


# ---------------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------------

def write_checkpoint(path, *, state: Mapping, records: Sequence, terms: Sequence[str],
                     config_toml: str, n_frames: int, threads: int,
                     meta: Mapping | None = None) -> None:
    """Write a checkpoint atomically (temporary file, then ``os.replace``)."""
    path = Path(path)
    tmp = path.with_name(path.name + TMP)
    with h5py.File(tmp, "w") as f:
        f.attrs["format"] = np.int64(CHECKPOINT_FORMAT)
        f.attrs["n_records"] = np.int64(len(records))
        f.attrs["n_frames"] = np.int64(n_frames)
        f.attrs["threads"] = np.int64(threads)
        f.attrs["terms"] = np.array(list(terms), dtype=h5py.string_dtype())
        f.create_dataset("config_toml", data=config_toml, dtype=h5py.string_dtype())
        m = f.create_group("meta")
        for k, v in (meta or {}).items():
            m.attrs[k] = v
        _put_state(f.create_group("state"), state)
        rg = f.create_group("records")
        for k, v in records_to_columns(records, terms).items():
            rg.create_dataset(k, data=v)
    atomic_replace(tmp, path)


def read_checkpoint(path) -> Checkpoint:
    """Read ``checkpoint.h5`` (raises ``OSError``/``KeyError`` on a damaged file)."""
    with h5py.File(path, "r") as f:
        terms = [t.decode() if isinstance(t, bytes) else str(t) for t in f.attrs["terms"]]
        cfg = f["config_toml"][()]
        cfg = cfg.decode() if isinstance(cfg, bytes) else str(cfg)
        meta = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f["meta"].attrs.items()}
        meta["terms"] = terms
        return Checkpoint(state=_get_state(f["state"]),
                          records=columns_to_records(f["records"], terms), config_toml=cfg,
                          n_records=int(f.attrs["n_records"]), n_frames=int(f.attrs["n_frames"]),
                          threads=int(f.attrs["threads"]), meta=meta)


def write_diagnostic(path, *, message: str, traceback_text: str, arrays: Mapping,
                     attrs: Mapping) -> None:
    """The state a run failed in (``diagnostic.h5``), written atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + TMP)
    with h5py.File(tmp, "w") as f:
        f.attrs["message"] = message
        f.create_dataset("traceback", data=traceback_text, dtype=h5py.string_dtype())
        for k, v in attrs.items():
            f.attrs[k] = v
        for k, v in arrays.items():
            ds = f.create_dataset(k, data=np.asarray(v))
            if k.endswith("_m"):
                ds.attrs["unit"] = np.bytes_(b"m")
            elif k.endswith("_N"):
                ds.attrs["unit"] = np.bytes_(b"N")
    atomic_replace(tmp, path)


__all__ = ["Checkpoint", "read_checkpoint", "write_checkpoint", "write_diagnostic"]
