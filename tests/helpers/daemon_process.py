"""`afsmc-hil run` as systemd runs it, a process of its own: its configuration file for a
serial device, the process and its log folder."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

from tests.helpers.console_scripts import BIN


def write_config(tmp_path: Path, device: str, extra: str = "") -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(
        'scenario = "paper-circle"\n'
        f'[bus]\ninterface = "serial"\nchannel = "{device}"\n'
        "[loop]\nforever = true\n"
        # Two processes on a shared 2-core machine can stall for tens of milliseconds, which a
        # robot computer would not: wider windows and a 250 ms driver watchdog keep these
        # tests about stopping and logging, not about the test machine's load.
        "receive_window = 0.8\nmiss_limit = 50\n"
        "[safety]\nheartbeat_timeout_s = 2.0\ndriver_watchdog_ms = 250\n" + extra,
        encoding="utf-8",
    )
    return path


@contextlib.contextmanager
def running_daemon(config: Path, log_dir: Path) -> Iterator[subprocess.Popen[str]]:
    """`afsmc-hil run` in its own process group, killed with its log writer if still alive."""
    daemon = subprocess.Popen(
        [str(BIN / "afsmc-hil"), "run", "--config", str(config), "--log-dir", str(log_dir)],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, like a systemd unit's cgroup
    )
    try:
        yield daemon
    finally:
        if daemon.poll() is None:
            os.killpg(daemon.pid, signal.SIGKILL)
            daemon.wait(timeout=10)
        assert daemon.stderr is not None
        daemon.stderr.close()


def wait_for_running(proc: subprocess.Popen[str], timeout_s: float = 30.0) -> list[str]:
    """The daemon's stderr lines up to RUNNING."""
    assert proc.stderr is not None
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if "RUNNING" in line:
            return lines
    raise AssertionError("the daemon never reached RUNNING:\n" + "".join(lines))


def only_log(log_dir: Path) -> Path:
    logs = list(log_dir.glob("*.mcap"))
    assert len(logs) == 1, logs
    return logs[0]
