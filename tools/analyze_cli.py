"""`afsmc-analyze`: metrics, plots and checks from the daemon's MCAP run logs."""

from __future__ import annotations

from collections.abc import Sequence

from afsmc_hil.cli_support import make_parser, not_built_yet

PROG = "afsmc-analyze"


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser(PROG, "Analyse afsmc-hil MCAP run logs.")
    parser.parse_args(argv)
    return not_built_yet(PROG, "log analysis")
