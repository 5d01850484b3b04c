"""Checkpoints inside a depth (``[output] checkpoint_every``): a run interrupted in the middle
of a relaxation (quasi-static), of the flat relaxation, or between two records of the dynamics
resumes from that point, and the finished result is the uninterrupted run's, bit for bit.

Deterministic: the interruption is a KeyboardInterrupt raised from the run's own progress
hook (``_Run._on_progress``, offered every 100 iterations/steps) at the k-th offer, *before*
that offer's checkpoint. With ``checkpoint_every = 1e-9`` s every offer checkpoints, so the work
redone on resumption is exactly one offer interval (100 iterations): the checkpoint on disk
is the previous offer's.
"""
from __future__ import annotations

import numpy as np
import pytest

import mdfilm.run as mr
from mdfilm.config import parse_config
from mdfilm.integrate import PROGRESS_EVERY
from run_configs import h5_datasets, small_config


def _total(step: int, mid: dict) -> int:
    """Iterations (steps) done at a progress offer: the completed relaxations' plus the
    current one's (the dynamics sets ``step`` itself)."""
    return int(step) + int(mid.get("mid_fire_it", 0))


def _interrupt_at(monkeypatch, kind: str, k: int):
    """Raise KeyboardInterrupt at the k-th progress offer of this kind (0-based)."""
    original = mr._Run._on_progress
    seen = {"n": 0, "total": None}

    def on_progress(self, sim, mid):
        m = mid()
        if m.get("mid_kind") == kind:
            if seen["n"] == k:
                seen["total"] = _total(sim.step, m)
                raise KeyboardInterrupt("test")
            seen["n"] += 1
        original(self, sim, mid)

    monkeypatch.setattr(mr._Run, "_on_progress", on_progress)
    return seen, original


def _config(kind: str, checkpoint_every: float):
    if kind == "qs_block_jacobi":  # the preconditioned FIRE (mdfilm.relax)
        return parse_config(small_config(n_depths=3, protocol={
            "relax_ftol": 1e-4, "preconditioner": "block_jacobi"},
            output={"checkpoint_every": checkpoint_every}))
    if kind != "dyn":
        ftol = 1e-4 if kind == "qs" else 1e-5
        return parse_config(small_config(n_depths=3, protocol={"relax_ftol": ftol},
                                         output={"checkpoint_every": checkpoint_every}))
    # a fast probe (40x the automatic speed) over a short depth: ~2000 steps
    from mdfilm.scene import Scene

    d = small_config(n_depths=2, depth_over_lcurv=0.05, protocol={"mode": "dynamic"},
                     output={"checkpoint_every": checkpoint_every})
    d["protocol"]["speed"] = 40 * Scene.from_config(parse_config(d)).speed()
    return parse_config(d)


# case: the offer to interrupt at
CASES = {"qs": 12, "flat": 2, "dyn": 20, "qs_block_jacobi": 3}


@pytest.mark.parametrize("case", sorted(CASES))
def test_interrupted_inside_a_depth_resumes_bit_identically(tmp_path, monkeypatch, case):
    k, kind = CASES[case], case.split("_")[0]
    # the reference writes no checkpoint inside a depth: checkpoints change nothing
    ref = mr.run(_config(case, 3600.0), out=tmp_path / "ref")
    cfg = _config(case, 1e-9)  # (checkpoint_every may differ between a run and its resumption)

    out = tmp_path / "out"
    seen, original = _interrupt_at(monkeypatch, kind, k)
    with pytest.raises(mr.RunInterrupted) as info:
        mr.run(cfg, out=out)
    assert info.value.resumable
    # the checkpoint on disk is inside a depth (or inside the flat relaxation), one offer
    # interval behind the interruption: that is all the work the resumption redoes
    ck = mr.read_checkpoint(out / "checkpoint.h5")
    assert ck.state["mid_kind"] == kind
    interval = 50 if kind == "dyn" else PROGRESS_EVERY  # between two offers
    redo = seen["total"] - _total(ck.state["step"], ck.state)
    assert 0 < redo <= 2 * interval, redo  # one interval (+ a record's or a move's remainder)
    if kind == "dyn":
        assert int(ck.state["mid_n"]) % 50 == 0 and int(ck.state["mid_n"]) > 0
        assert int(ck.state["step"]) > (ck.records[-1].step if ck.records else 0)
    else:
        assert int(ck.state["mid_fire_it"]) % PROGRESS_EVERY == 0
        assert int(ck.state["mid_fire_it"]) >= PROGRESS_EVERY
    if kind == "flat":
        assert ck.n_records == 0 and not ck.state["relaxed"]

    monkeypatch.setattr(mr._Run, "_on_progress", original)
    res = mr.run(cfg, out=out, resume=True)
    assert "inside a depth" in (out / "run.log").read_text()
    assert (out / "force.csv").read_bytes() == (ref.out_dir / "force.csv").read_bytes()
    a, b = h5_datasets(out / "trajectory.h5"), h5_datasets(ref.out_dir / "trajectory.h5")
    assert sorted(a) == sorted(b)
    for key in a:
        assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), key
    assert np.array_equal(res.final_positions, ref.final_positions)


def _spy_checkpoints(monkeypatch) -> list:
    """The ``mid_kind`` (None outside a depth) of every checkpoint the run writes."""
    written = []
    original = mr._Run._checkpoint

    def spy(self, state, n_records, n_frames):
        written.append(state.get("mid_kind"))
        original(self, state, n_records, n_frames)

    monkeypatch.setattr(mr._Run, "_checkpoint", spy)
    return written


def test_checkpoint_every_large_writes_none_inside_a_depth(tmp_path, monkeypatch):
    """The interval is honoured: with an hour between checkpoints, none is written inside a
    depth (only the ones after the flat relaxation, the end of a phase and the end)."""
    written = _spy_checkpoints(monkeypatch)
    cfg = parse_config(small_config(n_depths=3, output={"checkpoint_every": 3600.0}))
    mr.run(cfg, out=tmp_path / "out")
    assert written and not any(written)


def test_newton_writes_no_checkpoint_inside_a_relaxation(tmp_path, monkeypatch):
    """``solver = "newton"`` has no resumable state inside a relaxation (docs/CONFIG.md,
    ``checkpoint_every``): even with a checkpoint due at every offer, none is written inside a
    depth -- not from the FIRE fallback either, whose iteration count would not resume -- and
    the run finishes. Newton is made to fail at once so that FIRE, which offers progress, does
    every relaxation (the flat start included)."""
    import mdfilm.newton as mn

    def fail(self):
        return mn.NewtonResult(False, 0, float("inf"), float("nan"), "test: forced fallback")

    monkeypatch.setattr(mn.NewtonTR, "minimize", fail)
    written = _spy_checkpoints(monkeypatch)
    cfg = parse_config(small_config(n_depths=3, protocol={"solver": "newton",
                                                          "relax_ftol": 1e-4},
                                    output={"checkpoint_every": 1e-9}))
    res = mr.run(cfg, out=tmp_path / "out")
    assert len(res.depth) == 3 and written and not any(written)
    assert "falling back to FIRE" in (tmp_path / "out" / "run.log").read_text()
