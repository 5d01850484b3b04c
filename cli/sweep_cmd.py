"""``mdfilm sweep SWEEP.toml``: many runs of one base config (a thin layer over
:func:`mdfilm.sweep.run_sweep`)."""
from __future__ import annotations

import sys

import click

from ._errors import EXIT_FAILED, EXIT_USAGE, one_line, one_line_usage
from ._errors import OneLineError as _Error

_OneLineUsage = one_line_usage("sweep")


HELP = """Run every scene of SWEEP.toml (a base config plus a [grid] of values and/or a list
of [[scene]] overrides) as an ordinary run in OUT/<scene>/, analyse each, and write
OUT/sweep_table.csv and the measured-vs-predicted plots OUT/sweep_*.png.

\b
Scenes run on a local process pool (--workers) or on a Dask cluster (--scheduler ADDRESS;
OUT must be on a file system the workers share). OUT/sweep.json records every scene's status:
re-running the same command skips finished scenes, resumes interrupted ones and leaves failed
ones alone unless --retry-failed.

\b
Exit status: 0 every scene finished, 1 some scene failed (listed on stderr), 2 bad sweep file
or arguments (one line on stderr naming the scene and key; nothing runs).
"""


@click.command("sweep", cls=_OneLineUsage, help=HELP,
               short_help="Run a parameter sweep and tabulate it against the theory.")
@click.argument("sweep_file", metavar="SWEEP.toml")
@click.option("--out", "-o", default=None, metavar="DIR",
              help="Output directory [default: [sweep] out, or <sweep dir>/<stem>_sweep].")
@click.option("--workers", "-w", type=click.IntRange(min=0), default=None, metavar="N",
              help="Local worker processes (0 = serially in this process) [default: [sweep] "
                   "workers, or one per core].")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Dask distributed scheduler address (e.g. tcp://host:8786): run the scenes "
                   "as Dask tasks.")
@click.option("--threads", "-t", type=click.IntRange(min=0), default=None, metavar="N",
              help="numba threads per scene [default: [sweep] threads, or cores/workers].")
@click.option("--retry-failed", is_flag=True, help="Run the scenes that failed before again.")
@click.option("--no-analyze", is_flag=True, help="Do not analyse the runs (the table then "
              "has the predictions only, or fits from force.csv).")
@click.option("--quiet", "-q", is_flag=True, help="Only errors and the final summary.")
def sweep(sweep_file, out, workers, scheduler, threads, retry_failed, no_analyze, quiet):
    from mdfilm import sweep as api
    from mdfilm.config import ConfigError

    log = None if quiet else (lambda line: click.echo(f"mdfilm sweep: {line}"))
    try:
        sw = api.load_sweep(sweep_file, out=out)
        res = api.run_sweep(sw, workers=workers, scheduler=scheduler,
                            retry_failed=retry_failed, threads=threads,
                            analyze=False if no_analyze else None, log=log)
    except (api.SweepError, ConfigError) as e:
        raise _Error(str(e), EXIT_USAGE) from None
    except KeyboardInterrupt:
        click.echo("mdfilm: interrupted; run the same command again to continue", err=True)
        sys.exit(130)
    n = len(res.rows)
    click.echo(f"mdfilm: sweep {sw.name}: {n - len(res.failed)}/{n} scenes finished "
               f"({len(res.ran)} run now, {len(res.skipped)} already done) in "
               f"{res.wall_time:.1f} s; wrote {res.table} and {len(res.plots)} plots in "
               f"{res.out}")
    if res.failed:
        click.echo(f"mdfilm: error: {len(res.failed)} scene(s) did not finish (see "
                   f"{res.manifest}; interrupted ones resume on the next run, failed ones with "
                   "--retry-failed):", err=True)
        for name, err in res.failed.items():
            click.echo(f"  {name}: {one_line(err)}", err=True)
        sys.exit(EXIT_FAILED)
