"""The run directory's lock: one run (or resumption, or overwrite) at a time.

Two files in the run directory:

``.mdfilm.lock``
    The operating-system lock (:class:`filelock.FileLock`, ``flock``): held for the run's
    whole life and released by the kernel when the process ends, however it ends. The file
    itself stays (an empty file; removing a lock file others may be opening is a race).
``run.lock``
    Who holds it: one JSON object ``{"pid", "host", "since", "command"}``, written
    atomically by the holder after it has the OS lock, removed when it releases it.

A second run into a locked directory is refused (:class:`RunDirLocked`, naming the owner).
A ``run.lock`` left behind while the OS lock is free is *stale*: its writer ended without
releasing it (SIGKILL, a node crash). When its pid is dead on this host that is certain and
the lock is taken over, with a warning that names the dead owner; when the pid is alive, or
the owner ran on another host (its pid cannot be checked from here), the run is refused with
how to clear it: nothing is broken silently.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import socket
import sys
from pathlib import Path

import filelock

#: The OS lock file and the owner record, in the run directory.
OS_LOCK = ".mdfilm.lock"
OWNER = "run.lock"
LOCK_FILES = (OS_LOCK, OWNER)


class RunDirLocked(RuntimeError):
    """The run directory is in use (or holds a stale lock it is not safe to take over)."""

    def __init__(self, message: str, owner: dict | None = None):
        self.owner = owner
        super().__init__(" ".join(str(message).split()))


def read_owner(directory) -> dict | None:
    """The owner record of ``directory`` (``None`` when absent or unreadable)."""
    try:
        data = json.loads((Path(directory) / OWNER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def describe_owner(owner: dict | None) -> str:
    if not owner:
        return "an unknown process (no readable run.lock)"
    return (f"pid {owner.get('pid', '?')} on host {owner.get('host', '?')} since "
            f"{owner.get('since', '?')}")


def pid_alive(pid) -> bool:
    """Is process ``pid`` running on this host?"""
    import psutil

    try:
        return bool(psutil.pid_exists(int(pid)))
    except (TypeError, ValueError):
        return False


def owner_state(directory) -> tuple[str, dict | None]:
    """Read-only look at a directory's lock: ``("free", None)``, ``("live", owner)`` (its pid
    runs here, or it ran on another host) or ``("dead", owner)`` (a stale record)."""
    owner = read_owner(directory)
    if owner is None:
        return "free", None
    if owner.get("host") != socket.gethostname() or pid_alive(owner.get("pid")):
        return "live", owner
    return "dead", owner


class RunDirLock:
    """The lock of one run directory (which must exist)."""

    def __init__(self, directory, command: str = "mdfilm run"):
        self.dir = Path(directory)
        self.command = command
        self._lock = filelock.FileLock(str(self.dir / OS_LOCK))
        self._new_file = not (self.dir / OS_LOCK).exists()
        self.held = False

    def acquire(self) -> str | None:
        """Take the lock or raise :class:`RunDirLocked`. Returns a warning (one line) when a
        stale lock of a dead process was taken over, else ``None``."""
        try:
            self._lock.acquire(timeout=0)
        except filelock.Timeout:
            owner = read_owner(self.dir)
            raise RunDirLocked(f"{self.dir} is in use by another mdfilm run "
                               f"({describe_owner(owner)}); wait for it to end, or use "
                               "another --out", owner) from None
        except OSError as e:
            raise RunDirLocked(f"{self.dir}: cannot lock the run directory "
                               f"({e.strerror or type(e).__name__})") from None
        warning = None
        state, owner = owner_state(self.dir)
        if state == "live":
            self.held = True
            self.release(tidy=True, keep_owner=True)
            raise RunDirLocked(
                f"{self.dir} holds a stale lock of {describe_owner(owner)}: that process holds "
                "no lock on it (a file system without locks, or a run on another host); if no "
                f"run is using {self.dir}, delete {self.dir / OWNER} and try again", owner)
        if state == "dead":
            warning = (f"{self.dir / OWNER}: took over the stale lock of "
                       f"{describe_owner(owner)} (that process is dead: killed or crashed)")
        try:
            self._write_owner()
        except OSError:
            self._lock.release()
            raise
        self.held = True
        return warning

    def _write_owner(self) -> None:
        rec = {"pid": os.getpid(), "host": socket.gethostname(),
               "since": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
               "command": " ".join([self.command] + sys.argv[1:])[:500]}
        tmp = self.dir / (OWNER + f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(rec) + "\n", encoding="utf-8")
        os.replace(tmp, self.dir / OWNER)

    def release(self, tidy: bool = False, keep_owner: bool = False) -> None:
        """Release the lock. ``tidy``: also remove the OS lock file when this lock made it
        (a refused run leaves the directory as it found it; a contender never waits for the
        lock, so it cannot be left holding the removed file's lock)."""
        if not self.held:
            return
        self.held = False
        for name in (() if keep_owner else (OWNER,)) + ((OS_LOCK,) if tidy and self._new_file
                                                        else ()):
            try:
                (self.dir / name).unlink()
            except OSError:
                pass
        self._lock.release()


__all__ = ["LOCK_FILES", "OS_LOCK", "OWNER", "RunDirLock", "RunDirLocked", "describe_owner",
           "owner_state", "pid_alive", "read_owner"]
