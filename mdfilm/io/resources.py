"""What a run may use of the machine: its memory budget, checked before anything is allocated.

The estimate is the engine's measured peak resident memory per particle (quasi-static run of
1.06e6 particles, one thread: 642 B per particle above the interpreter and its compiled
kernels; docs/PERFORMANCE.md lists the 152-167 B of the system's own arrays, to which the
lattice, the integrator's work arrays, the saved states and the checkpoint writer add) with a
margin, plus a fixed ~0.4 GB for Python, numba and the kernels, plus ~1 kB per record.

The limit is the smallest of: the memory the OS reports available (``MemAvailable``), the
address space ``ulimit -v`` (RLIMIT_AS) leaves this process, and a cgroup's limit minus its
usage (``memory.max`` in cgroup v2, ``memory.limit_in_bytes`` in v1), as batch schedulers set.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

#: Peak resident bytes per particle (measured 642 B, see the module docstring; margin 25 %).
PEAK_BYTES_PER_PARTICLE = 800
#: Memory per record (a Record, its force.csv row, its checkpoint columns).
BYTES_PER_RECORD = 1000


@dataclass
class MemoryLimit:
    """The smallest limit (bytes) and every limit found, for the message."""

    bytes: float
    sources: dict = field(default_factory=dict)

    def describe(self) -> str:
        return ", ".join(f"{k} {_gb(v)}" for k, v in self.sources.items())


def _gb(x: float) -> str:
    return f"{x / 1e9:.3g} GB"


def _cgroup_room() -> dict:
    """Room left under the cgroup's memory limit (v2, else v1), if it has one."""
    out = {}
    for limit_f, usage_f, name in (("memory.max", "memory.current", "cgroup memory.max"),
                                   ("memory/memory.limit_in_bytes",
                                    "memory/memory.usage_in_bytes",
                                    "cgroup memory.limit_in_bytes")):
        try:
            raw = (Path("/sys/fs/cgroup") / limit_f).read_text().strip()
        except OSError:
            continue
        if raw == "max" or not raw.isdigit() or int(raw) >= 2**60:
            continue
        try:
            used = int((Path("/sys/fs/cgroup") / usage_f).read_text().strip())
        except (OSError, ValueError):
            used = 0
        out[name] = max(0.0, float(int(raw) - used))
        break
    return out


def memory_limit() -> MemoryLimit:
    """What this process may still allocate (bytes), and from which limit."""
    import psutil

    src = {"available (OS)": float(psutil.virtual_memory().available)}
    try:
        import resource
    except ImportError:  # pragma: no cover - Windows: no rlimits
        return MemoryLimit(min(src.values()), src)
    for rlim, name in ((resource.RLIMIT_AS, "ulimit -v room"),
                       (getattr(resource, "RLIMIT_DATA", None), "ulimit -d room")):
        if rlim is None:
            continue
        soft = resource.getrlimit(rlim)[0]
        if soft != resource.RLIM_INFINITY:
            vms = float(psutil.Process().memory_info().vms)
            src[name] = max(0.0, float(soft) - vms)
    src.update(_cgroup_room())
    return MemoryLimit(min(src.values()), src)


def run_memory_estimate(n_particles: int, n_records: int) -> float:
    """Peak bytes of a run of ``n_particles`` and ``n_records`` records, beyond what is
    already allocated (the interpreter's base is counted once)."""
    return PEAK_BYTES_PER_PARTICLE * float(n_particles) + BYTES_PER_RECORD * float(n_records)


def budget_problem(n_particles: int, n_records: int, shape: tuple[int, int] | None,
                   limit: MemoryLimit | None = None) -> str | None:
    """One line naming the config key to change when the run does not fit, else ``None``
    (``shape``: the lattice's (nx, ny), or None for a graded mesh)."""
    limit = memory_limit() if limit is None else limit
    need = run_memory_estimate(n_particles, n_records)
    if need <= limit.bytes:
        return None
    part = PEAK_BYTES_PER_PARTICLE * float(n_particles)
    if part >= BYTES_PER_RECORD * float(n_records) and shape is None:
        return (f"domain.min_spacing / domain.spacing: this graded mesh of about "
                f"{n_particles:,} nodes needs ~{_gb(need)} ({PEAK_BYTES_PER_PARTICLE} B per "
                f"node), more than this process may use: {_gb(limit.bytes)} "
                f"({limit.describe()}); coarsen domain.spacing or domain.min_spacing")
    if part >= BYTES_PER_RECORD * float(n_records):
        nx, ny = shape
        return (f"domain.spacing / domain.half_width: this lattice of nx x ny = {nx} x {ny} = "
                f"{n_particles:,} particles needs ~{_gb(need)} ({PEAK_BYTES_PER_PARTICLE} B per "
                f"particle), more than this process may use: {_gb(limit.bytes)} "
                f"({limit.describe()}); coarsen domain.spacing or shrink domain.half_width")
    return (f"protocol.n_depths: {n_records:,} records need ~{_gb(need)} ({BYTES_PER_RECORD} B "
            f"per record), more than this process may use: {_gb(limit.bytes)} "
            f"({limit.describe()}); record fewer depths")


__all__ = ["BYTES_PER_RECORD", "PEAK_BYTES_PER_PARTICLE", "MemoryLimit",
           "budget_problem", "memory_limit", "run_memory_estimate"]
