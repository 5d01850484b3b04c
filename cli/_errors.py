"""The one error convention every ``mdfilm`` subcommand shares.

A failure is one line on stderr, ``mdfilm: error: <message>``, and an exit status:
0 success, 1 a failure during the work (a run that stopped, a benchmark that failed),
2 bad input (config, arguments, a path that is not a run directory). No tracebacks.
"""
from __future__ import annotations

import sys

import click

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def one_line(s) -> str:
    """``s`` with every run of whitespace (newlines included) collapsed to one space."""
    return " ".join(str(s).split())


class OneLineError(click.ClickException):
    """An error shown as a single line ``mdfilm: error: <message>`` on stderr."""

    def __init__(self, message: str, exit_code: int = EXIT_USAGE):
        super().__init__(one_line(message))
        self.exit_code = exit_code

    def show(self, file=None) -> None:
        click.echo(f"mdfilm: error: {self.message}", err=True)


def fail(message, code: int = EXIT_USAGE):
    """Print the one-line error and exit with ``code`` (for code outside click's handling)."""
    click.echo(f"mdfilm: error: {one_line(message)}", err=True)
    sys.exit(code)


def one_line_usage(command_name: str) -> type:
    """A ``click.Command`` class whose argument errors (a bad option value, a missing
    argument) become one line naming ``mdfilm <command_name> --help``, exit 2."""

    class _OneLineUsage(click.Command):
        def parse_args(self, ctx, args):
            try:
                return super().parse_args(ctx, args)
            except click.UsageError as e:
                raise OneLineError(
                    f"{e.format_message()} (see 'mdfilm {command_name} --help')") from None

    return _OneLineUsage
