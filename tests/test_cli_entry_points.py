"""Every console script answers --help and --version."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from afsmc_hil import __version__
from afsmc_hil.compiled import core_build
from tests.helpers.closed_pipe import run_into_a_closed_pipe

SCRIPTS = ["afsmc-hil", "afsmc-sim", "afsmc-analyze", "afsmc-bringup"]


def _script(name: str) -> str:
    found = shutil.which(name, path=str(Path(sys.executable).parent))
    assert found is not None, f"console script {name} is not installed next to {sys.executable}"
    return found


@pytest.mark.parametrize("name", SCRIPTS)
def test_console_script_prints_version(name: str) -> None:
    out = subprocess.run([_script(name), "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"{name} {__version__}; {core_build()}"


@pytest.mark.parametrize("name", SCRIPTS)
def test_console_script_prints_help(name: str) -> None:
    out = subprocess.run([_script(name), "--help"], capture_output=True, text=True, check=True)
    assert name in out.stdout


def test_output_into_a_pipe_whose_reader_has_gone_ends_quietly() -> None:
    """`afsmc-hil demo --json | head`: no traceback, the shell's code for SIGPIPE (128 + 13)."""
    demo = [_script("afsmc-hil"), "demo", "--json", "--compare", "--duration", "0.2", "--no-log"]
    assert run_into_a_closed_pipe(demo) == (141, "")
