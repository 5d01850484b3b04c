"""``mdfilm bench``: time one full engine step of a film scene (a thin layer over
:mod:`mdfilm.bench`)."""
from __future__ import annotations

import json
import sys

import click

EXIT_USAGE = 2


def _sizes(ctx, param, value):
    try:
        sizes = [float(s) for s in value.replace(" ", "").split(",") if s]
    except ValueError:
        raise click.BadParameter(f"expected comma-separated particle counts, got {value!r}")
    if not sizes or any(s < 100 for s in sizes):
        raise click.BadParameter(f"particle counts must be >= 100, got {value!r}")
    return sizes


def _threads(ctx, param, value):
    if value is None:
        return None
    import numba

    out = []
    for s in value.replace(" ", "").split(","):
        if s in ("max", "all"):
            out.append(numba.config.NUMBA_NUM_THREADS)
            continue
        try:
            k = int(s)
        except ValueError:
            raise click.BadParameter(f"expected thread counts like '1,2' or 'max', got {value!r}")
        if k < 1:
            raise click.BadParameter(f"thread counts must be >= 1, got {k}")
        out.append(min(k, numba.config.NUMBA_NUM_THREADS))
    return sorted(set(out))


HELP = """Time one full step (every active term + the BAOAB Langevin integrator) of a film
scene built straight from the lattice: 20 % sheet, stretch, bending, liquid springs, linear
gravity, indenter (and contact with --contact), in reduced units. Prints the median
particle-steps per second, ns per particle-step, the per-term cost, the memory per particle
and the numba compile time (cold, in a fresh cache, and from the cache).

The machine's other load changes the numbers: repeat, and quote medians."""


@click.command("bench", help=HELP, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--sizes", default="1e4,1e5,1e6", show_default=True, callback=_sizes,
              help="Comma-separated approximate particle counts.")
@click.option("--threads", default=None, callback=_threads,
              help="Comma-separated thread counts ('max' = all); default: 1 and all.")
@click.option("--steps", type=click.IntRange(1), default=None,
              help="Steps per timing (default: about 4e6 particle-steps, 5 to 400).")
@click.option("--repeats", type=click.IntRange(1), default=7, show_default=True,
              help="Timings per case; the median is reported.")
@click.option("--contact", is_flag=True, help="Add sheet self-contact (with its neighbour list).")
@click.option("--noise", type=click.Choice(["uniform", "gaussian"]), default="uniform",
              show_default=True, help="Thermostat noise distribution.")
@click.option("--no-terms", is_flag=True, help="Skip the per-term breakdown.")
@click.option("--no-compile", is_flag=True, help="Skip the compile-time probes.")
@click.option("--quick", is_flag=True,
              help="Smoke run: sizes 1e3 and 4e3, 3 steps, 2 repeats, no cold compile.")
@click.option("--json", "as_json", is_flag=True, help="Print the records as JSON instead.")
def bench(sizes, threads, steps, repeats, contact, noise, no_terms, no_compile, quick,
          as_json):
    from mdfilm import bench as B

    cold = True
    if quick:
        sizes = [1e3, 4e3]
        steps = steps or 3
        repeats = min(repeats, 2)
        cold = False

    def log(msg):
        if not as_json:
            click.echo(msg, err=True)

    try:
        records = B.run(sizes=sizes, threads=threads, steps=steps, repeats=repeats,
                        per_term=not no_terms, compile_time=not no_compile, cold=cold,
                        contact=contact, noise=noise, log=log)
    except KeyboardInterrupt:
        raise
    except Exception as e:  # a failure during the benchmark
        click.echo(f"mdfilm: error: {' '.join(str(e).split())}", err=True)
        sys.exit(1)
    if as_json:
        click.echo(json.dumps(records, indent=1))
    else:
        click.echo(B.format_table(records))
