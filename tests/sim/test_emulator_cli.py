"""`afsmc-sim` as a process: the serial link on a real pty, fault flags, signals and errors."""

from __future__ import annotations

import errno
import os
import signal
import time
from pathlib import Path

import pytest

from firmware_protocol import (
    Command,
    CommandCode,
    DriverState,
    Encoder,
    Heartbeat,
    Sync,
    Torque,
    TruePose,
    decode,
)
from sim_device.cli import main
from sim_device.emulator import RobotEmulator
from tests.helpers.emulator_rig import LEFT, RIGHT
from tests.helpers.sim_process import collect, emulator_process, stopped_with

pytestmark = pytest.mark.wallclock


def test_a_serial_client_runs_lockstep_cycles_over_the_pty_and_sigterm_stops_it() -> None:
    with emulator_process("--lockstep") as (process, client):
        boot = collect(client, 5.0, until=4)
        client.send(Command(0, CommandCode.ENABLE).encode())
        enabled = collect(client, 5.0, until=2)
        for k in range(20):
            client.send(Sync(k).encode())
            replies = [m for m in collect(client, 5.0, until=3) if not isinstance(m, Heartbeat)]
            assert [type(m) for m in replies] == [Encoder, Encoder, TruePose]
            client.send(Torque(k & 0xF, 0.1, 0.1).encode())
        last = [m for m in replies if isinstance(m, Encoder)]
        code, stderr = stopped_with(process, signal.SIGTERM)
    assert [h.state for h in boot if isinstance(h, Heartbeat)] == [
        DriverState.BOOT,
        DriverState.IDLE,
    ] * 2
    assert {(h.node_id, h.state) for h in enabled if isinstance(h, Heartbeat)} == {
        (LEFT, DriverState.ENABLED),
        (RIGHT, DriverState.ENABLED),
    }
    assert all(e.enabled and e.position_counts > 0 for e in last)
    assert code == 0, stderr
    assert "afsmc-sim: drivers 1 (left) and 2 (right) of scenario paper-circle" in stderr


def test_garbage_on_the_pty_line_does_not_stop_the_drivers_answering() -> None:
    with emulator_process("--lockstep") as (process, client):
        collect(client, 5.0, until=4)
        client.port.write(b"\x00\xde\xad\xbe\xef" * 40 + b"\x00" + bytes(range(1, 255)) + b"\x00")
        client.send(Sync(0).encode())
        replies = collect(client, 5.0, until=3)
        code, stderr = stopped_with(process, signal.SIGINT)
    assert {m.node_id for m in replies if isinstance(m, Encoder)} == {LEFT, RIGHT}
    assert code == 0, stderr


def test_fault_flags_override_the_scenario() -> None:
    with emulator_process("--lockstep", "--mute-node-id", "2") as (process, client):
        collect(client, 5.0, until=4)
        client.send(Sync(0).encode())
        replies = collect(client, 5.0, until=2)  # ENCODER of the left driver, TRUE_POSE
        replies += collect(client, 0.2)
        code, _ = stopped_with(process, signal.SIGTERM)
    assert [m.node_id for m in replies if isinstance(m, Encoder)] == [LEFT]
    assert code == 0


def test_sigint_stops_a_real_time_emulator_cleanly() -> None:
    with emulator_process("--left-node-id", "5", "--right-node-id", "6") as (process, client):
        heartbeats = [m for m in collect(client, 5.0, until=4) if isinstance(m, Heartbeat)]
        code, stderr = stopped_with(process, signal.SIGINT)
    assert {h.node_id for h in heartbeats} == {5, 6}
    assert code == 0, stderr


def test_a_spinning_emulator_answers_each_sync_at_once_and_sigterm_stops_it() -> None:
    with emulator_process("--spin", "--rate-hz", "1000") as (process, client):
        collect(client, 1.0, until=2)  # the boot-up heartbeats
        answered = 0
        for counter in range(20):
            client.send(Sync(counter).encode())
            encoders, end_s = 0, time.monotonic() + 0.05
            while encoders < 2 and (left_s := end_s - time.monotonic()) > 0:
                frame = client.recv(left_s)
                encoders += frame is not None and isinstance(decode(frame), Encoder)
            answered += encoders == 2
        code, stderr = stopped_with(process, signal.SIGTERM)
    assert answered >= 18, f"{answered} of 20 SYNCs answered by both drivers within 50 ms"
    assert code == 0, stderr


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--drop-probability", "1.5"], "--drop-probability: Faults.drop_probability"),
        (["--left-node-id", "200"], "--left-node-id: 200 is outside [1, 127]"),
        (["--left-node-id", "40"], "--protocol afsmc: node ids are 1 to 31"),
        (["--left-node-id", "2"], "--left-node-id and --right-node-id are both 2"),
        (["--interface", "pcan", "--bitrate", "-500000"], "argument --bitrate: -500000 is not > 0"),
        (
            # pyserial takes 0, which on a real tty is the hang-up rate (B0): DTR drops
            ["--interface", "serial", "--channel", "/dev/ttyUSB0", "--serial-baud", "0"],
            "argument --serial-baud: 0 is not > 0",
        ),
        (
            ["--interface", "serial", "--channel", "/dev/ttyUSB0", "--serial-baud", "-9600"],
            "argument --serial-baud: -9600 is not > 0",
        ),
        (["--serial-pty", "--interface", "virtual"], "--serial-pty opens its own link"),
        (["--spin", "--lockstep"], "--spin is for the real-time clock"),
        (["--interface", "serial"], "--interface serial needs --channel PORT, the serial device"),
        (
            ["--mute-node-id", "9"],
            "--mute-node-id: node 9 is neither the left driver (1) nor the right driver (2)",
        ),
        (
            ["--left-node-id", "5", "--reset-node-id", "1"],
            "--reset-node-id: node 1 is neither the left driver (5) nor the right driver (2)",
        ),
    ],
)
def test_bad_usage_exits_2_naming_the_flag(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--interface", "no-such-interface"], "cannot open CAN interface no-such-interface"),
    ],
)
def test_an_error_is_one_line_and_exit_1(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("afsmc-sim: error: ")
    assert message in err
    assert err.count("\n") == 1


def test_a_system_without_a_free_pty_is_one_line_and_exit_1(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def no_pty() -> tuple[int, int]:
        raise OSError(errno.ENOENT, "No such file or directory")  # /dev/ptmx missing

    monkeypatch.setattr(os, "openpty", no_pty)
    assert main(["--serial-pty"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("afsmc-sim: error: cannot open a pseudo-terminal: ")
    assert err.count("\n") == 1


def test_a_flash_dir_that_is_a_file_is_bad_usage_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    saved = tmp_path / "left-driver.json"
    saved.write_text("{}", encoding="utf-8")
    with pytest.raises(SystemExit) as exit_info:
        main(["--flash-dir", str(saved)])
    assert exit_info.value.code == 2
    assert f"--flash-dir {saved}: not a directory" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--interface", "serial", "--channel", "/dev/ttyUSB0", "--bitrate", "500000"],
            "--bitrate is a CAN bus's bit rate: the speed of --interface serial is --serial-baud",
        ),
        (
            ["--interface", "virtual", "--serial-baud", "115200"],
            "--serial-baud is the baud rate of --interface serial, not of virtual: a CAN bus's "
            "rate is --bitrate",
        ),
        (["--serial-baud", "115200"], "--serial-baud is the baud rate of --interface serial"),
    ],
)
def test_a_rate_option_of_the_other_kind_of_link_is_bad_usage(
    argv: list[str],
    message: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # the link would run at a rate nobody asked for: the emulator must not start
    monkeypatch.setattr(RobotEmulator, "run", lambda self, stop, spin=False: None)
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "warning"),
    [
        (
            ["--interface", "virtual", "--bitrate", "500000"],
            "--bitrate 500000 does not apply to --interface virtual: an in-process bus has no "
            "bit rate; ignored",
        ),
        (
            ["--interface", "virtual", "--channel", "sim", "--bitrate", "250000"],
            "--bitrate 250000 does not apply to --interface virtual",
        ),
    ],
)
def test_a_bitrate_the_bus_has_no_use_for_is_a_warning_naming_it(
    argv: list[str],
    warning: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr(RobotEmulator, "run", lambda self, stop, spin=False: None)
    assert main(argv) == 0
    first = capsys.readouterr().err.splitlines()[0]
    assert first.startswith(f"afsmc-sim: warning: {warning}")


def test_a_bitrate_on_socketcan_is_a_warning_that_ip_link_sets_it(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["--interface", "socketcan", "--channel", "no-such-can", "--bitrate", "500000"]
    assert main(argv) == 1  # no such interface: the warning came before the bus was opened
    warning, error = capsys.readouterr().err.splitlines()
    assert warning == (
        "afsmc-sim: warning: --bitrate 500000 does not apply to --interface socketcan: the "
        "kernel sets a socketcan interface's bit rate ('ip link set CHANNEL type can bitrate N'; "
        "a vcan has none); ignored"
    )
    assert error.startswith("afsmc-sim: error: cannot open CAN interface socketcan")


def test_rates_given_to_the_pty_link_are_warnings_naming_them() -> None:
    with emulator_process("--lockstep", "--bitrate", "500000", "--serial-baud", "115200") as (
        process,
        client,
    ):
        boot = collect(client, 5.0, until=4)
        code, stderr = stopped_with(process, signal.SIGTERM)
    assert len(boot) == 4 and code == 0
    warnings = [line for line in stderr.splitlines() if "warning" in line]
    assert warnings == [
        "afsmc-sim: warning: --bitrate 500000 does not apply to --serial-pty: a serial link has "
        "no CAN bit rate; ignored",
        "afsmc-sim: warning: --serial-baud 115200 does not apply to --serial-pty: a "
        "pseudo-terminal carries bytes at whatever baud rate its client sets; ignored",
    ]
