"""Run logs made by the lockstep demo, once per test session, and the JSON it printed."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any

import pytest

from afsmc_hil.cli import main as afsmc_hil_main
from tools.analyze_cli import main as analyze_main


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


def analyze(*argv: str) -> tuple[int, str, str]:
    """Run `afsmc-analyze`; its exit code, stdout and stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = analyze_main(list(argv))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="session")
def full_afsmc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The full 20 s AFSMC demo run."""
    return demo(tmp_path_factory.mktemp("full"), "afsmc", None)


@pytest.fixture(scope="session")
def short_afsmc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 3 s AFSMC demo run."""
    return demo(tmp_path_factory.mktemp("short-afsmc"), "afsmc", 3.0)


@pytest.fixture(scope="session")
def short_smc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A 3 s SMC demo run."""
    return demo(tmp_path_factory.mktemp("short-smc"), "smc", 3.0)
