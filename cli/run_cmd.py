"""``mdfilm run CONFIG``: run one indentation (a thin layer over :func:`mdfilm.run.run`)."""
from __future__ import annotations

import os
import signal
import sys
import traceback
from pathlib import Path

import click

from ._errors import EXIT_FAILED, EXIT_OK, EXIT_USAGE, OneLineError, one_line_usage

_OneLineUsage = one_line_usage("run")


HELP = """Run the indentation described by CONFIG (a TOML file, SI units) and write its run
directory.

\b
The run directory (--out; default: <config dir>/<config stem>_run/) holds
  trajectory.h5   H5MD 1.1 trajectory (positions in nm, observables SI), topology, parameters
  force.csv       step,time,depth,force,e_<term>...,volume,edge_radius,archimedes,fmax,
                  converged,n_iter,phase in SI (m, N, J, m^3); time is reduced time
                  (dynamic mode) or the cumulative relaxation count (quasi-static mode)
  run.log         versions, threads, scales, box, active terms and why, time step, errors
  checkpoint.h5   the last checkpoint (every [output] checkpoint_every seconds)

\b
Until the run finishes the results are *.partial files; a killed or failed run keeps them and
its last checkpoint: continue it with --resume (same config), bit for bit.

\b
Exit status: 0 success (or nothing left to resume), 2 bad config or arguments (one line on
stderr naming the key or option; nothing is written; also a run directory in use by another
run, or a run that does not fit in memory), 1 failure during the run (one line on stderr;
traceback in run.log, last good state in checkpoint.h5, failing state in diagnostic.h5),
130 interrupted (Ctrl-C), 143 terminated (SIGTERM): the last checkpoint is kept.
"""


@click.command("run", cls=_OneLineUsage, help=HELP, short_help="Run one indentation.")
@click.argument("config", metavar="CONFIG")
@click.option("--out", "-o", "out", default=None, metavar="DIR",
              help="Run directory [default: <config dir>/<config stem>_run].")
@click.option("--overwrite", is_flag=True,
              help="Replace the run files of an existing run directory (other files stay).")
@click.option("--resume", is_flag=True,
              help="Continue the run in DIR from its checkpoint (the config must not change).")
@click.option("--quiet", "-q", is_flag=True,
              help="No header and no progress on the console (run.log is still written; "
                   "warnings and errors are still shown).")
@click.option("--threads", "-t", type=click.IntRange(min=0), default=None, metavar="N",
              help="numba threads (0 = all cores) [default: [run] threads, or the "
                   "checkpoint's count with --resume].")
def run(config, out, overwrite, resume, quiet, threads):
    # SIGTERM (a batch scheduler's "stop now") is handled like Ctrl-C: the run writes its
    # last good state to checkpoint.h5 before exiting, so --resume can continue it
    from mdfilm.run import request_stop

    got = []

    def _terminate(signum, frame):
        got.append(signum)
        request_stop(signum)  # in case the exception below is swallowed by a finaliser
        raise KeyboardInterrupt(f"signal {signum}")

    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except (ValueError, OSError):  # not the main thread (e.g. some test runners)
        previous = None
    previous_hook = sys.unraisablehook
    sys.unraisablehook = quiet_unraisable(got, previous_hook)
    try:
        _run(config, out, overwrite, resume, quiet, threads)
    except KeyboardInterrupt as e:
        # (click would print "Aborted!"): one line, and the conventional 128 + signal status
        what = "terminated (SIGTERM)" if got else "interrupted"
        raise OneLineError(f"{what}; {_after_interrupt(e, resume)}",
                           128 + (got[0] if got else signal.SIGINT)) from None
    finally:
        sys.unraisablehook = previous_hook
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def quiet_unraisable(got: list, default):
    """A ``sys.unraisablehook`` for the run: the SIGTERM handler's KeyboardInterrupt, when it
    is raised while a finaliser (e.g. a weakref callback) runs, is swallowed there and Python
    prints it as "Exception ignored in ..." with a traceback (seen once in CI);
    ``request_stop`` has already carried the stop, so that one is not printed. Anything
    else, and anything before a signal (``got`` empty), goes to ``default``."""
    def hook(u):
        if got and isinstance(u.exc_value, KeyboardInterrupt):
            return
        default(u)
    return hook


def _after_interrupt(e: KeyboardInterrupt, resume: bool) -> str:
    """What to do next: --resume only when a checkpoint is there for it."""
    out = getattr(e, "out_dir", None)
    resumable = getattr(e, "resumable", None)
    if resumable is None:  # interrupted before the run had its directory
        resumable = resume  # (a resumption's checkpoint is still there, untouched)
    if resumable:
        return (f"the last good state is in {out or 'the run directory'}/checkpoint.h5: "
                "continue with --resume")
    return ("interrupted before the first checkpoint, so there is nothing to resume: start "
            "the run again" + (" with --overwrite" if out is not None else ""))


def _run(config, out, overwrite, resume, quiet, threads):
    from mdfilm.config import ConfigError
    from mdfilm import run as api

    log = None
    if quiet:
        def log(line: str) -> None:
            if line.startswith("warning:"):
                click.echo(line, err=True)
    try:
        res = api.run(config, out=Path(out) if out is not None else None,
                      overwrite=overwrite, resume=resume, quiet=quiet,
                      progress=False if quiet else None, log=log, threads=threads)
    except (ConfigError, api.RunSetupError) as e:
        raise OneLineError(str(e), EXIT_USAGE) from None
    except api.RunFailed as e:
        raise OneLineError(str(e), EXIT_FAILED) from None
    except (KeyboardInterrupt, click.exceptions.Exit, click.ClickException):
        raise
    except Exception as e:  # an unexpected failure outside the run loop (e.g. memory)
        if os.environ.get("MDFILM_DEBUG"):
            traceback.print_exc()
        raise OneLineError(f"{type(e).__name__}: {e} (set MDFILM_DEBUG=1 for the traceback)",
                           EXIT_FAILED) from None
    if res.already_finished:
        click.echo(f"mdfilm: {res.out_dir}: the run has already finished; nothing to resume")
        sys.exit(EXIT_OK)
    if not quiet:
        click.echo(f"mdfilm: wrote {res.out_dir} ({res.n_records} records; "
                   f"force.csv, trajectory.h5, run.log, checkpoint.h5)")
