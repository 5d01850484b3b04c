"""Reading a run directory for analysis: ``force.csv``, ``trajectory.h5`` and the config.

The layout is the one :mod:`mdfilm.io.h5md` writes (H5MD 1.1; its ``particles/`` group in nm,
converted back here: everything this module returns is SI). Frames are read one at a
time (a long run's trajectory need not fit in memory). A run that is still going (or was
killed) has ``force.csv.partial`` / ``trajectory.h5.partial`` instead of the final names: those
are read too (the HDF5 file in SWMR mode) and :attr:`RunDir.partial` says so.

The config comes from ``parameters/config_toml`` (the full resolved config); the scene is
rebuilt from it, so the lattice topology, units and terms are exactly the run's.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import h5py
import numpy as np

from ..io.h5md import GROUP, to_si
from ..io.runfiles import FORCE_CSV, PARTIAL, TRAJECTORY, read_force_csv

__all__ = ["NotARunDirectory", "RunDir", "Frame", "parse_frames"]


class NotARunDirectory(ValueError):
    """The path is not an mdfilm run directory (one-line message)."""


@dataclass
class Frame:
    """One trajectory frame (SI positions, m) with its observables."""

    index: int
    step: int
    time: float
    position: np.ndarray
    depth: float
    force: float
    observables: dict


class RunDir:
    """A run directory opened for analysis.

    Parameters
    ----------
    path : path
        Directory holding ``force.csv`` and ``trajectory.h5`` (or their ``.partial``
        versions).

    Raises
    ------
    NotARunDirectory
        If it does not exist, is not a directory, or lacks the force curve or the trajectory.
    """

    def __init__(self, path):
        p = Path(path)
        if not p.exists():
            raise NotARunDirectory(f"{path}: no such directory")
        if not p.is_dir():
            raise NotARunDirectory(f"{path}: not a directory (expected a run directory "
                                   f"holding {FORCE_CSV} and {TRAJECTORY})")
        self.path = p
        self.partial = False
        csv = p / FORCE_CSV
        traj = p / TRAJECTORY
        if not csv.is_file() and (p / (FORCE_CSV + PARTIAL)).is_file():
            csv = p / (FORCE_CSV + PARTIAL)
            self.partial = True
        if not traj.is_file() and (p / (TRAJECTORY + PARTIAL)).is_file():
            traj = p / (TRAJECTORY + PARTIAL)
            self.partial = True
        missing = [n for n, q in ((FORCE_CSV, csv), (TRAJECTORY, traj)) if not q.is_file()]
        if missing:
            raise NotARunDirectory(f"{path}: not a run directory (no {' and no '.join(missing)}"
                                   "; make one with `mdfilm run CONFIG --out DIR`)")
        self.csv_path = csv
        self.trajectory_path = traj
        try:
            self.curve = read_force_csv(csv)
        except (OSError, ValueError, UnicodeDecodeError) as e:
            raise NotARunDirectory(f"{csv}: unreadable force curve ({e})") from None
        for col in ("depth", "force"):
            if col not in self.curve:
                raise NotARunDirectory(f"{csv}: no '{col}' column (not an mdfilm force.csv)")
        try:
            self._h5 = h5py.File(traj, "r", swmr=True) if self.partial else h5py.File(traj, "r")
        except OSError as e:
            raise NotARunDirectory(f"{traj}: not a readable HDF5 trajectory ({e})") from None
        if GROUP + "/position/value" not in self._h5:
            self._h5.close()
            raise NotARunDirectory(f"{traj}: no {GROUP}/position (not an mdfilm trajectory)")

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        try:
            self._h5.close()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ config and scene
    @cached_property
    def config_toml(self) -> str:
        key = "parameters/config_toml"
        if key not in self._h5:
            raise NotARunDirectory(f"{self.trajectory_path}: no {key} (the run's config is "
                                   "needed to rebuild its scene)")
        v = self._h5[key][()]
        return v.decode() if isinstance(v, bytes) else str(v)

    @cached_property
    def config(self):
        from ..config import parse_config

        return parse_config(tomllib.loads(self.config_toml), source=str(self.trajectory_path))

    @cached_property
    def scene(self):
        from ..scene import Scene

        return Scene.from_config(self.config)

    @cached_property
    def units(self):
        return self.scene.units

    @cached_property
    def lattice(self):
        return self.scene.lattice

    def build_system(self, threads: int | None = 1):
        """A fresh :class:`~mdfilm.system.System` of the run's scene (for virials, volumes)."""
        return self.scene.build_system(threads=threads)

    @cached_property
    def scales(self):
        return self.config.scales

    # ------------------------------------------------------------------ arrays
    @cached_property
    def species(self) -> np.ndarray:
        return self._h5[GROUP + "/species"][...]

    @cached_property
    def is_sheet(self) -> np.ndarray:
        return self.species == 1

    def connectivity(self, name: str) -> np.ndarray | None:
        key = f"connectivity/{name}"
        return self._h5[key][...] if key in self._h5 else None

    @cached_property
    def triangles(self) -> np.ndarray:
        t = self.connectivity("triangles")
        return self.lattice.triangles if t is None else t

    @property
    def n_frames(self) -> int:
        g = self._h5[GROUP + "/position"]
        return int(min(g["value"].shape[0], g["step"].shape[0]))

    @cached_property
    def frame_steps(self) -> np.ndarray:
        return self._h5[GROUP + "/position/step"][: self.n_frames]

    def observable(self, name: str) -> np.ndarray | None:
        key = f"observables/{name}/value"
        return self._h5[key][: self.n_frames] if key in self._h5 else None

    @cached_property
    def frame_depths(self) -> np.ndarray:
        """Depth (m) of each frame: the ``depth`` observable, else matched by step."""
        d = self.observable("depth")
        if d is not None:
            return np.asarray(d, float)
        steps = self.curve["step"]
        out = np.full(self.n_frames, np.nan)
        for i, s in enumerate(self.frame_steps):
            k = np.flatnonzero(steps == s)
            if len(k):
                out[i] = self.curve["depth"][k[-1]]
        return out

    @cached_property
    def frame_forces(self) -> np.ndarray:
        f = self.observable("force")
        if f is not None:
            return np.asarray(f, float)
        steps = self.curve["step"]
        out = np.full(self.n_frames, np.nan)
        for i, s in enumerate(self.frame_steps):
            k = np.flatnonzero(steps == s)
            if len(k):
                out[i] = self.curve["force"][k[-1]]
        return out

    @cached_property
    def frame_phases(self) -> np.ndarray:
        """"load"/"unload" per frame, from the force curve row with the same step."""
        steps = self.curve["step"]
        ph = self.curve.get("phase")
        out = np.array(["load"] * self.n_frames, dtype=object)
        if ph is None:
            return out
        for i, s in enumerate(self.frame_steps):
            k = np.flatnonzero(steps == s)
            if len(k):
                out[i] = ph[k[-1]]
        return out

    def positions(self, i: int) -> np.ndarray:
        """Positions of frame ``i`` in m, ``(N, 3)`` (the file stores nm)."""
        ds = self._h5[GROUP + "/position/value"]
        return to_si(ds, ds[int(i)])

    def frame(self, i: int) -> Frame:
        n = self.n_frames
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range (the trajectory has {n} frames)")
        i = i % n
        obs = {}
        if "observables" in self._h5:
            for k in self._h5["observables"]:
                v = self._h5[f"observables/{k}/value"]
                if v.shape[0] > i:
                    obs[k] = float(v[i])
        t = self._h5[GROUP + "/position/time"]
        return Frame(index=i, step=int(self.frame_steps[i]),
                     time=float(t[i]) if t.shape[0] > i else float("nan"),
                     position=self.positions(i), depth=float(self.frame_depths[i]),
                     force=float(self.frame_forces[i]), observables=obs)

    @cached_property
    def box(self) -> np.ndarray:
        """Periodic lengths ``(Lx, Ly)`` in m."""
        e = self._h5[GROUP + "/box/edges/value"]
        if e.shape[0]:
            return to_si(e, e[-1][:2])
        return self.lattice.box * self.units.length

    @cached_property
    def flat_position(self) -> np.ndarray | None:
        """The lattice (m), as the run stored it."""
        k = "mdfilm/flat_position"
        return self._h5[k][...] if k in self._h5 else None

    @cached_property
    def relaxed_position(self) -> np.ndarray | None:
        """The relaxed flat start (m), or None if the run did not store it (or not yet)."""
        k = "mdfilm/relaxed_position"
        if k not in self._h5:
            return None
        p = self._h5[k][...]
        return None if not np.isfinite(p).all() else p

    # ------------------------------------------------------------------ force curve
    @property
    def columns(self) -> list[str]:
        return list(self.curve)

    def loading(self) -> np.ndarray:
        """Boolean mask of the loading rows of the force curve."""
        ph = self.curve.get("phase")
        if ph is None:
            return np.ones(len(self.curve["depth"]), bool)
        return np.asarray(ph) != "unload"

    def energy_columns(self) -> list[str]:
        return [c for c in self.curve if c.startswith("e_")]


def parse_frames(spec: str | None, n: int, depths=None, default_count: int = 4) -> list[int]:
    """Frame indices from a selection string.

    ``None``/``"auto"``: ``default_count`` frames spread evenly in log depth over the loading
    frames (always including the last); ``"all"``; ``"last"``/``"first"``; a comma list of
    indices (negative counts from the end) and Python-style ranges ``a:b[:c]``, e.g.
    ``"0,5,-1"`` or ``"10:40:5"``.

    Raises
    ------
    ValueError
        On a malformed spec or an index out of range (one-line message).
    """
    if n <= 0:
        return []
    s = "auto" if spec is None else str(spec).strip().lower()
    if s == "all":
        return list(range(n))
    if s == "last":
        return [n - 1]
    if s == "first":
        return [0]
    if s == "auto":
        if depths is None:
            k = min(default_count, n)
            return sorted(set(np.linspace(0, n - 1, k).round().astype(int).tolist()))
        d = np.asarray(depths, float)
        ok = np.flatnonzero(np.isfinite(d) & (d > 0))
        if len(ok) == 0:
            return [n - 1]
        # loading part: up to the deepest frame
        last = ok[np.argmax(d[ok])]
        ok = ok[ok <= last]
        targets = np.geomspace(d[ok].min(), d[ok].max(), min(default_count, len(ok)))
        picks = {int(ok[np.argmin(np.abs(np.log(d[ok]) - np.log(t)))]) for t in targets}
        picks.add(int(last))
        return sorted(picks)
    out: list[int] = []
    for part in s.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if ":" in part:
                bits = [int(b) if b.strip() else None for b in part.split(":")]
                if len(bits) > 3:
                    raise ValueError
                out.extend(range(n)[slice(*bits)])
            else:
                i = int(part)
                if not -n <= i < n:
                    raise IndexError(i)
                out.append(i % n)
        except IndexError:
            raise ValueError(f"--frames {spec!r}: frame {part} out of range (the trajectory "
                             f"has {n} frames, 0..{n - 1})") from None
        except ValueError:
            raise ValueError(f"--frames {spec!r}: expected 'auto', 'all', 'last', indices "
                             "and ranges like '0,5,-1' or '10:40:5'") from None
    if not out:
        raise ValueError(f"--frames {spec!r}: selects no frame (the trajectory has {n})")
    return sorted(set(out))
