"""`afsmc-sim`: the motor-driver and robot emulator as a bus peer."""

from __future__ import annotations

from collections.abc import Sequence

from afsmc_hil.cli_support import make_parser, not_built_yet

PROG = "afsmc-sim"


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser(PROG, "Emulator of two AFSMC motor drivers and the robot they move.")
    parser.parse_args(argv)
    return not_built_yet(PROG, "the emulator")
