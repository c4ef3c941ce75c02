"""TORQUE frames drive the wheels through the drivers' limits, lag and direction parameters."""

from __future__ import annotations

import math

import pytest

from firmware_protocol import CommandCode, EncoderStatus
from firmware_protocol.params import float32
from sim_device.plant import Plant
from tests.helpers.emulator_rig import LEFT, RIGHT, config, encoders, lockstep_host, scenario

KHZ = scenario(control_rate_hz=1000.0)
"""At 1 kHz one control period is one 1 ms physics substep."""


def test_torque_is_clipped_to_the_torque_limit_parameter_and_flagged() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "torque_limit_nm", 0.1)
        host.enable()
        host.sync((0.3, 0.3))
        limited = encoders(host.sync((-0.05, -0.05)))
        within = encoders(host.sync((-0.3, 0.0)))
        negative = encoders(host.sync())
        drivers = host.emulator.drivers
    assert limited[LEFT].status & EncoderStatus.TORQUE_LIMITED
    assert not limited[RIGHT].status & EncoderStatus.TORQUE_LIMITED
    assert not within[LEFT].status & EncoderStatus.TORQUE_LIMITED
    assert negative[LEFT].status & EncoderStatus.TORQUE_LIMITED
    assert drivers[LEFT].commanded_torque_nm == pytest.approx(-0.1)
    assert drivers[RIGHT].commanded_torque_nm == 0.0


def test_torque_is_clipped_to_what_the_motor_gives_whatever_the_parameter() -> None:
    with lockstep_host() as host:  # torque_limit_nm 5 N.m; the plant's motors give 0.5 N.m
        host.enable()
        host.sync((2.0, -2.0))
        replies = encoders(host.sync())
        drivers = host.emulator.drivers
    assert drivers[LEFT].commanded_torque_nm == pytest.approx(0.5)
    assert drivers[RIGHT].commanded_torque_nm == pytest.approx(-0.5)
    assert replies[LEFT].status & EncoderStatus.TORQUE_LIMITED


def test_the_current_loop_follows_a_step_with_its_time_constant() -> None:
    with lockstep_host(config(KHZ)) as host:
        host.enable()
        host.sync((0.2, 0.2))
        applied = []
        for _ in range(3):
            host.sync((0.2, 0.2))
            applied.append(host.emulator.drivers[LEFT].applied_torque_nm)
        assert applied == pytest.approx([0.2 * (1 - math.exp(-n)) for n in (1, 2, 3)], rel=1e-6)
        host.command(0, CommandCode.DISABLE)
        host.write_ok(LEFT, "current_loop_time_constant_s", 0.01)
        host.enable()
        host.sync((0.2, 0.2))
        host.sync((0.2, 0.2))
        slow = host.emulator.drivers[LEFT].applied_torque_nm
        fast = host.emulator.drivers[RIGHT].applied_torque_nm
    assert slow == pytest.approx(0.2 * (1 - math.exp(-0.1)), rel=1e-6)
    assert fast == pytest.approx(0.2 * (1 - math.exp(-1)), rel=1e-6)


def test_the_plant_gets_the_mean_of_the_lagged_torque_over_each_substep() -> None:
    emulator_config = config(KHZ)
    start = emulator_config.initial_pose
    reference = Plant(emulator_config.plant, x_m=start.x_m, y_m=start.y_m)
    with lockstep_host(emulator_config) as host:
        host.enable()
        host.sync((0.3, 0.1))
        left_nm = right_nm = 0.0
        tau_s = float32(0.001)  # the default, as a FLOAT32 parameter holds it
        decay = math.exp(-0.001 / tau_s)
        for _ in range(50):
            host.sync((0.3, 0.1))
            # Each torque rises as 1 - exp(-t / tau); the plant gets its mean over the step.
            left_mean_nm = 0.3 + (left_nm - 0.3) * (1 - decay) * tau_s / 0.001
            right_mean_nm = 0.1 + (right_nm - 0.1) * (1 - decay) * tau_s / 0.001
            left_nm = 0.3 + (left_nm - 0.3) * decay
            right_nm = 0.1 + (right_nm - 0.1) * decay
            reference.step(0.001, right_mean_nm, left_mean_nm)
        assert host.emulator.true_pose == pytest.approx(reference.pose, rel=1e-12, abs=1e-12)


def test_torque_is_not_applied_outside_enabled() -> None:
    with lockstep_host() as host:
        host.cycles(5, (0.3, 0.3))
        replies = encoders(host.sync())
        driver = host.emulator.drivers[LEFT]
    assert driver.applied_torque_nm == 0.0
    assert driver.counters.torque_ignored == 5
    assert driver.torque_e2e.accepted == 5
    assert replies[LEFT].position_counts == 0


def test_wheel_side_selects_which_signal_of_the_torque_frame_a_driver_applies() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "wheel_side", 1)
        host.enable()
        host.sync((0.0, 0.2))
        host.sync((0.0, 0.2))
        drivers = host.emulator.drivers
    assert drivers[LEFT].commanded_torque_nm == pytest.approx(0.2)
    assert drivers[RIGHT].commanded_torque_nm == pytest.approx(0.2)


def test_motor_direction_reverses_the_wheel_so_a_wrong_sign_shows_on_the_encoder() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "motor_direction", -1)
        host.enable()
        host.cycles(20, (0.1, 0.1))
        replies = encoders(host.sync())
    assert replies[LEFT].speed_rad_s < 0 < replies[RIGHT].speed_rad_s


def test_a_motor_mounted_the_other_way_needs_motor_direction_minus_one() -> None:
    base = config(motor_sign_right=-1)
    with lockstep_host(base) as host:
        host.enable()
        host.cycles(10, (0.1, 0.1))
        assert encoders(host.sync())[RIGHT].speed_rad_s < 0
    with lockstep_host(base) as host:
        host.write_ok(RIGHT, "motor_direction", -1)
        host.enable()
        host.cycles(10, (0.1, 0.1))
        replies = encoders(host.sync())
    assert replies[RIGHT].speed_rad_s == pytest.approx(replies[LEFT].speed_rad_s)
    assert replies[RIGHT].speed_rad_s > 0
