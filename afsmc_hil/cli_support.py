"""Pieces shared by the four command-line programs: version flag, errors, not-yet-built commands."""

from __future__ import annotations

import argparse
import sys

from afsmc_hil import __version__

EXIT_FAILED = 1
EXIT_USAGE = 2


def make_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """An argument parser with the project's `--version` and `--debug` flags."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--version", action="version", version=f"{prog} {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback when a command fails"
    )
    return parser


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    """`--debug` on a subcommand too, without overriding the top-level flag's value."""
    parser.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the full traceback when the command fails",
    )


def not_built_yet(prog: str, what: str) -> int:
    """Say plainly that a command does not exist yet, and return the usage exit code."""
    print(f"{prog}: {what} is not there yet in this version ({__version__}).", file=sys.stderr)
    return EXIT_USAGE
