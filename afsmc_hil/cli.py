"""`afsmc-hil`: the control daemon (`run`) and its lockstep demo (`demo`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from afsmc_hil import demo_cli
from afsmc_hil.cli_support import EXIT_FAILED, EXIT_USAGE, make_parser, not_built_yet
from afsmc_hil.errors import AfsmcHilError

PROG = "afsmc-hil"

Handler = Callable[[argparse.Namespace], int]


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser(PROG, "AFSMC trajectory-tracking daemon for differential-drive robots.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo_cli.add_parser(commands)
    run = commands.add_parser("run", help="run the control daemon on a CAN bus (not there yet)")
    run.set_defaults(handler=_run_not_built)
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return handler(args)
    except AfsmcHilError as exc:
        if args.debug:
            raise
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED


def _run_not_built(args: argparse.Namespace) -> int:
    return not_built_yet(PROG, "the daemon (`run`)")
