"""`afsmc-bringup`: motor-driver bring-up over CAN or serial."""

from __future__ import annotations

from collections.abc import Sequence

from afsmc_hil.cli_support import make_parser, not_built_yet

PROG = "afsmc-bringup"


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser(PROG, "Bring up AFSMC motor drivers over CAN or serial.")
    parser.parse_args(argv)
    return not_built_yet(PROG, "motor-driver bring-up")
