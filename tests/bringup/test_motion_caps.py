"""Every motion (spin, check-direction, identify) is refused before anything is sent unless it
has --yes, a torque within --max-torque and a duration within --max-seconds (and, for those that
measure the wheel, of two control periods or more); a torque beyond a driver's own limit is
refused before the driver is enabled, naming that limit."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_protocol import DriverState
from sim_device.emulator import RobotEmulator
from tests.helpers.bringup_bench import Bench

pytestmark = pytest.mark.wallclock

Rig = tuple[Bench, RobotEmulator]


def test_check_direction_refuses_a_motion_above_max_seconds(bench: Rig) -> None:
    rig, emulator = bench
    result = rig.run("check-direction", "--seconds", "6", "--yes")
    assert result.code == 2
    assert "--seconds 6" in result.err and "--max-seconds 5" in result.err
    assert emulator.counters.frames_received == 0


@pytest.mark.parametrize(
    "argv",
    [
        ("spin", "1", "--torque", "0.01", "--seconds", "0.004"),
        ("check-direction", "--seconds", "0.004"),
    ],
)
def test_a_motion_too_short_to_measure_is_refused_before_sending(
    bench: Rig, argv: tuple[str, ...]
) -> None:
    rig, emulator = bench
    result = rig.run(*argv, "--yes")
    assert result.code == 2
    assert result.err.strip() == (
        "afsmc-bringup: error: --seconds 0.004 is less than 2 control periods at --rate-hz 200 "
        "(0.01 s): too short to measure the wheel"
    )
    assert emulator.counters.frames_received == 0


def test_identify_refuses_steps_that_make_the_motion_longer_than_max_seconds(bench: Rig) -> None:
    rig, emulator = bench
    result = rig.run("identify", "--step-seconds", "10", "--yes")
    assert result.code == 2
    assert result.err.strip() == (
        "afsmc-bringup: error: --step-seconds 10 (a motion of 80.4 s) is above --max-seconds 5"
    )
    assert emulator.counters.frames_received == 0


def test_max_seconds_can_be_raised_for_every_motion(bench: Rig) -> None:
    rig, emulator = bench
    result = rig.run("identify", "--step-seconds", "1", "--max-seconds", "8")
    assert result.code == 2 and "--yes" in result.err  # past the time cap, stopped at --yes
    assert emulator.counters.frames_received == 0


def test_check_direction_refuses_a_torque_above_max_torque_before_sending(bench: Rig) -> None:
    rig, emulator = bench
    result = rig.run("check-direction", "--torque", "0.8", "--yes")
    assert result.code == 2
    assert result.err.strip() == (
        "afsmc-bringup: error: --torque 0.8 N m is beyond --max-torque 0.5"
    )
    assert emulator.counters.frames_received == 0


def test_a_torque_beyond_the_drivers_limit_names_it_and_enables_nothing(bench: Rig) -> None:
    rig, emulator = bench
    assert rig.run("params", "set", "1", "torque_limit_nm", "0.5").code == 0
    result = rig.run("check-direction", "--torque", "0.8", "--max-torque", "1", "--yes")
    assert result.code == 1
    assert result.err.strip() == (
        "afsmc-bringup: error: torque 0.8 N m is beyond node 1's torque_limit_nm 0.5 N m"
    )
    assert emulator.drivers[1].state is DriverState.IDLE
    assert emulator.drivers[1].counters.commands == 0  # no ENABLE


def test_identify_with_a_missing_config_is_a_usage_error_before_anything_moves(
    bench: Rig, tmp_path: Path
) -> None:
    rig, emulator = bench
    result = rig.run("identify", "--yes", "--config", str(tmp_path / "missing.toml"))
    assert result.code == 2
    assert "missing.toml: cannot read the configuration" in result.err
    assert emulator.counters.frames_received == 0


def test_identify_checks_its_output_path_before_anything_moves(bench: Rig, tmp_path: Path) -> None:
    rig, emulator = bench
    result = rig.run("identify", "--yes", "--out", str(tmp_path / "no-such-dir" / "robot.toml"))
    assert result.code == 2
    assert "no-such-dir" in result.err and "no directory" in result.err
    directory = rig.run("identify", "--yes", "--out", str(tmp_path))
    assert directory.code == 2 and "is a directory" in directory.err
    assert emulator.counters.frames_received == 0
