"""Pieces shared by the four command-line programs: version, debug and verbosity flags, errors,
not-yet-built commands."""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import ParamSpec

from afsmc_hil import __version__
from afsmc_hil.cli.reporting import Level
from afsmc_hil.compiled import core_build
from afsmc_hil.errors import ConfigError

EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE
"""What the shell shows for a program that wrote to a pipe whose reader had gone (`| head`)."""

_P = ParamSpec("_P")


def quiet_on_broken_pipe(main: Callable[_P, int]) -> Callable[_P, int]:
    """`main`, ending with EXIT_BROKEN_PIPE and no traceback when its output's reader has gone
    (`afsmc-analyze export --csv - | head`). What a `finally` does on the way (a motion's stop
    sequence, a log's close) has run by then."""

    @functools.wraps(main)
    def wrapped(*args: _P.args, **kwargs: _P.kwargs) -> int:
        try:
            try:
                code = main(*args, **kwargs)
            except SystemExit:  # argparse's --help, --version and usage errors
                sys.stdout.flush()
                raise
            sys.stdout.flush()  # here, not at exit, where the error would be a traceback
            return code
        except BrokenPipeError:
            # Python would flush stdout again at exit and print the error: point it elsewhere.
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
            except (OSError, ValueError):  # no real file behind stdout (a test's capture)
                pass
            return EXIT_BROKEN_PIPE

    return wrapped


def number_arg(text: str) -> float:
    """`text` as a float, for an argparse type; ArgumentTypeError naming it if it is not one."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


class _VersionAction(argparse.Action):
    """`--version`: one line, as printed (argparse's own action wraps it at the terminal's
    width)."""

    def __init__(self, option_strings: list[str], dest: str, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: object,
        option_string: str | None = None,
    ) -> None:
        print(f"{parser.prog} {__version__}; {core_build()}")
        parser.exit()


def make_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """An argument parser with the project's `--version`, `--debug`, `-q` and `-v` flags."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="show the version and whether the control core runs compiled, then exit",
    )
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback when a command fails"
    )
    add_verbosity_flags(parser, default=Level.INFO)
    return parser


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    """`--debug`, `-q` and `-v` on a subcommand too, without overriding the values the
    top-level flags gave."""
    parser.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the full traceback when the command fails",
    )
    add_verbosity_flags(parser)


def add_verbosity_flags(
    parser: argparse.ArgumentParser, *, default: Level | str = argparse.SUPPRESS
) -> None:
    """`-q` and `-v`, as `args.verbosity`: the `reporting.Level` of the last stderr lines
    shown. With the default SUPPRESS (a subcommand's) a flag not given leaves the top-level
    parser's value, so that either flag goes before or after the command; the last one wins."""
    parser.add_argument(
        "-q",
        "--quiet",
        dest="verbosity",
        action="store_const",
        const=Level.WARNING,
        default=default,
        help="show warnings and errors only",
    )
    parser.add_argument(
        "-v",
        "--verbose",
        dest="verbosity",
        action="store_const",
        const=Level.DEBUG,
        default=default,
        help="show debug lines too",
    )


def not_built_yet(prog: str, what: str) -> int:
    """Say plainly that a command does not exist yet, and return the usage exit code."""
    print(f"{prog}: {what} is not there yet in this version ({__version__}).", file=sys.stderr)
    return EXIT_USAGE


def usable_log_directory(directory: Path, origin: str) -> Path:
    """`directory`, created if need be, if the run logs can go there; else a ConfigError that
    starts with `origin` (where the directory was set)."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        reason = "it exists and is not a directory"
    except OSError as exc:
        reason = exc.strerror or str(exc)
    else:
        if os.access(directory, os.W_OK | os.X_OK):
            return directory
        reason = "not writable"
    raise ConfigError(f"{origin}: cannot use the log directory {directory}: {reason}")
