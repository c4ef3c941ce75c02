"""The same commands over the protocol's serial framing: `afsmc-sim --serial-pty` as a process,
the tool on the pty it prints, in this process or as a process of its own."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from firmware_protocol import COMMAND_ID, TORQUE_ID, Command, CommandCode, Frame, Torque
from tests.bringup.conftest import Result, killed_if_left, stopped_by
from tests.mcap_messages import messages_by_topic
from tools.bringup_cli import main

pytestmark = pytest.mark.wallclock

SLACK = ("--watchdog-ms", "100")
"""The tests share two loaded cores: give the drivers' watchdog room for a host's hiccup."""


def _script(name: str) -> str:
    found = shutil.which(name, path=str(Path(sys.executable).parent))
    assert found is not None, f"{name} is not installed next to {sys.executable}"
    return found


@contextmanager
def emulator_on_pty(flash_dir: Path) -> Iterator[str]:
    """`afsmc-sim --serial-pty` running; its device path."""
    process = subprocess.Popen(
        [_script("afsmc-sim"), "--serial-pty", "--flash-dir", str(flash_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert process.stdout is not None
        path = process.stdout.readline().strip()
        assert path.startswith("/dev/"), f"no device path printed: {path!r}"
        yield path
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            process.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.communicate()


class SerialBench:
    def __init__(self, capsys: pytest.CaptureFixture[str], port: str) -> None:
        self.capsys = capsys
        self.port = port

    def run(self, *argv: str) -> Result:
        self.capsys.readouterr()
        try:
            code = main([*argv, "--serial", self.port])
        except SystemExit as exc:
            code = int(exc.code or 0)
        captured = self.capsys.readouterr()
        return Result(code, captured.out, captured.err)


@pytest.fixture
def serial_bench(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> Iterator[SerialBench]:
    with emulator_on_pty(tmp_path) as port:
        yield SerialBench(capsys, port)


def test_scan_over_serial_finds_both_drivers(serial_bench: SerialBench) -> None:
    result = serial_bench.run("scan", "--json")
    assert result.code == 0, result.err
    assert [d["node_id"] for d in json.loads(result.out)] == [1, 2]


def test_params_over_serial_survive_save_and_reboot(serial_bench: SerialBench) -> None:
    run = serial_bench.run
    assert run("params", "set", "1", "current_limit_a", "7.5").code == 0
    assert run("save", "1").code == 0
    assert run("reboot", "1").code == 0
    result = run("params", "get", "1", "current_limit_a", "--json")
    assert json.loads(result.out) == {"current_limit_a": 7.5}


def test_monitor_over_serial_sees_encoder_frames(serial_bench: SerialBench) -> None:
    result = serial_bench.run("monitor", "--duration", "0.5", "--json")
    assert result.code == 0, result.err
    last = json.loads(result.out.splitlines()[-1])["drivers"]
    assert [d["node_id"] for d in last] == [1, 2]
    assert all(d["encoder_hz"] > 20 for d in last)


def test_spin_over_serial_moves_the_wheel(serial_bench: SerialBench) -> None:
    result = serial_bench.run(
        "spin", "2", "--torque", "0.02", "--seconds", "0.3", "--yes", "--json", *SLACK
    )
    assert result.code == 0, result.err
    assert json.loads(result.out)["moved_counts"] > 50


def _logged(path: Path) -> list[tuple[bool, Frame]]:
    frames = [
        (t_ns, topic.endswith("tx"), Frame(m["id"], m["data"][: m["dlc"]]))
        for topic, messages in messages_by_topic(path, ("/afsmc/can/tx", "/afsmc/can/rx")).items()
        for t_ns, m in messages
    ]
    frames.sort(key=lambda row: row[0])
    return [(tx, frame) for _, tx, frame in frames]


def signal_a_spin(port: str, log: Path, signum: signal.Signals) -> tuple[int, str]:
    """`afsmc-bringup spin` (node 1, 0.02 N m, 4 s, watchdog 100 ms) as a process, sent
    `signum` mid-spin; its exit code and standard error."""
    spin = subprocess.Popen(
        [
            *(_script("afsmc-bringup"), "spin", "1", "--torque", "0.02", "--seconds", "4"),
            *("--yes", "--serial", port, "--log", str(log), "--watchdog-ms", "100"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    with killed_if_left(spin):
        assert spin.stderr is not None
        started = spin.stderr.readline()  # the wheel is powered: stop it mid-spin
        assert "N m for 4 s" in started, started
        time.sleep(0.5)
        err = stopped_by(spin, signum)
    return spin.returncode, err


def test_spin_as_a_process_stops_on_sigint_with_zero_torque_last(tmp_path: Path) -> None:
    log = tmp_path / "spin.mcap"
    with emulator_on_pty(tmp_path) as port:
        code, err = signal_a_spin(port, log, signal.SIGINT)
    assert code == 130, err
    assert_spin_ended_safely(log)


def assert_spin_ended_safely(log: Path) -> None:
    """The spin's log: its torque went out, then zero torque, and DISABLE came last."""
    sent = [f for tx, f in _logged(log) if tx]
    torques = [Torque.decode(f) for f in sent if f.arbitration_id == TORQUE_ID]
    assert any(t.left_nm == 0.02 for t in torques)
    assert torques[-1].left_nm == torques[-1].right_nm == 0.0
    assert Command.decode([f for f in sent if f.arbitration_id == COMMAND_ID][-1]) == Command(
        1, CommandCode.DISABLE
    )
