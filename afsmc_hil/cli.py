"""`afsmc-hil`: the control daemon (`run`) and its lockstep demo (`demo`)."""

from __future__ import annotations

from collections.abc import Sequence

from afsmc_hil.cli_support import make_parser, not_built_yet

PROG = "afsmc-hil"


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser(PROG, "AFSMC trajectory-tracking daemon for differential-drive robots.")
    parser.add_argument("command", nargs="?", help="demo | run")
    parser.add_argument("rest", nargs="*", help="arguments of the command")
    args = parser.parse_args(argv)
    return not_built_yet(PROG, f"the command {args.command!r}" if args.command else "the daemon")
