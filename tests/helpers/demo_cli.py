"""`afsmc-hil demo --json` run in this process, for the tests that need a run log of the demo."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any

from afsmc_hil.cli import main as afsmc_hil_main


def demo(directory: Path, controller: str, duration_s: float | None) -> dict[str, Any]:
    """Run `afsmc-hil demo --json` on the paper circle; its printed record."""
    argv = ["demo", "--scenario", "paper-circle", "--controller", controller, "--json"]
    argv += ["--log-dir", str(directory)]
    if duration_s is not None:
        argv += ["--duration", str(duration_s)]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert afsmc_hil_main(argv) == 0
    record: dict[str, Any] = json.loads(out.getvalue())
    return record
