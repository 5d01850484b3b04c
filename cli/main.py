"""``mdfilm``: the command-line front end (a thin layer over the Python API).

Each command lives in its own module of this package and is registered here. Exit status:
0 success, 2 bad config or bad arguments (one line on stderr naming the key), 1 a failure
during the run.
"""
from __future__ import annotations

import importlib
import sys

import click

from mdfilm import __version__

#: command name -> "module:attribute" of its click command
COMMANDS = {
    "run": "mdfilm.cli.run_cmd:run",
    "analyze": "mdfilm.cli.analyze_cmd:analyze",
    "theory": "mdfilm.cli.theory_cmd:theory",
    "export-lammps": "mdfilm.cli.export_cmd:export_lammps",
    "bench": "mdfilm.cli.bench_cmd:bench",
    "sweep": "mdfilm.cli.sweep_cmd:sweep",
}


class LazyGroup(click.Group):
    """Imports a command's module only when that command is used (fast ``--help``)."""

    def list_commands(self, ctx):
        return [name for name in COMMANDS if self._spec_exists(name)]

    @staticmethod
    def _spec_exists(name):
        mod = COMMANDS[name].split(":")[0]
        return importlib.util.find_spec(mod) is not None

    def get_command(self, ctx, name):
        if name not in COMMANDS or not self._spec_exists(name):
            return None
        mod, attr = COMMANDS[name].split(":")
        return getattr(importlib.import_module(mod), attr)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mdfilm")
def cli():
    """Indent a thin elastic film floating on a liquid bath, and compare with theory."""


def main(argv=None):
    try:
        cli.main(args=argv, prog_name="mdfilm", standalone_mode=True)
    except KeyboardInterrupt:
        click.echo("mdfilm: interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
