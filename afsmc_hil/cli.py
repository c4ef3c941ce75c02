"""`afsmc-hil`: the control daemon (`run`) and its lockstep demo (`demo`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from afsmc_hil import demo_cli, run_cli, sweep_cli
from afsmc_hil.cli_support import EXIT_FAILED, EXIT_USAGE, make_parser, quiet_on_broken_pipe
from afsmc_hil.errors import AfsmcHilError, ConfigError
from afsmc_hil.log_sink import LogSinkError
from afsmc_hil.transport import TransportError

PROG = "afsmc-hil"
EXIT_INTERRUPTED = 130
"""The shell's code for a command ended by Ctrl-C (128 + SIGINT)."""

Handler = Callable[[argparse.Namespace], int]


@quiet_on_broken_pipe
def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser(PROG, "AFSMC trajectory-tracking daemon for differential-drive robots.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo_cli.add_parser(commands)
    run_cli.add_parser(commands)
    sweep_cli.add_parsers(commands)
    args = parser.parse_args(argv)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return handler(args)
    except ConfigError as exc:
        # A configuration error stops before anything touches the bus.
        if args.debug:
            raise
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (AfsmcHilError, TransportError, LogSinkError) as exc:
        if args.debug:
            raise
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        # Only before the safe-stop handlers are in place (or after them): nothing is enabled.
        if args.debug:
            raise
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
