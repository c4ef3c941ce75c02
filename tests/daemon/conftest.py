"""Fixtures of the daemon tests: `afsmc-sim` on a pseudo-terminal for `afsmc-hil run` as a
process."""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Iterator

import pytest

from tests.helpers.console_scripts import BIN


@pytest.fixture
def emulator() -> Iterator[tuple[subprocess.Popen[str], str]]:
    """`afsmc-sim` on a pseudo-terminal, in real time; yields the process and the pty path."""
    proc = subprocess.Popen(
        [str(BIN / "afsmc-sim"), "--serial-pty", "--scenario", "paper-circle"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    path = proc.stdout.readline().strip()
    assert path.startswith("/dev/"), f"afsmc-sim printed {path!r}"
    yield proc, path
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=10)
    proc.stdout.close()
    assert proc.stderr is not None
    proc.stderr.close()
