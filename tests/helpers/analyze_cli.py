"""`afsmc-analyze` run in this process: its exit code and output, and the report it draws."""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tools.analyze_cli import main as analyze_main


def analyze(*argv: str) -> tuple[int, str, str]:
    """Run `afsmc-analyze`; its exit code, stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = analyze_main(list(argv))
    return code, out.getvalue(), err.getvalue()


@dataclass(frozen=True)
class Report:
    """What `afsmc-analyze report --json` printed, and the folder it drew its page and plots in."""

    record: dict[str, Any]
    out: Path


def report(log: str | Path, out: Path) -> Report:
    """Run `afsmc-analyze report LOG --out OUT --json`, which must succeed."""
    code, text, err = analyze("report", str(log), "--out", str(out), "--json")
    assert code == 0, err
    return Report(json.loads(text), out)
