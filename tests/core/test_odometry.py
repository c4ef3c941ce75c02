"""Odometry reproduces straight lines and circles exactly from counts, across counter wrap."""

from __future__ import annotations

import math

import pytest

from afsmc_hil.core.odometry import Odometry, count_delta
from afsmc_hil.core.robot import RobotParams
from firmware_protocol.messages import SPEED_MAX_RAD_S
from sim_device.sensors import wrap_int32

ROBOT = RobotParams()
STEP_M = ROBOT.travel_per_count_m
NEAR_WRAP = 2**31 - 1000


def drive(
    odometry: Odometry, start: tuple[int, int], per_step: tuple[int, int], steps: int
) -> None:
    """Feed counts that advance by a whole number of counts per wheel each sample."""
    right, left = start
    odometry.update(wrap_int32(right), wrap_int32(left), 0.005)
    for _ in range(steps):
        right += per_step[0]
        left += per_step[1]
        odometry.update(wrap_int32(right), wrap_int32(left), 0.005)


def test_count_delta_sees_through_wrap_around() -> None:
    assert count_delta(-(2**31) + 5, 2**31 - 5) == 10
    assert count_delta(2**31 - 5, -(2**31) + 5) == -10
    assert count_delta(100, 40) == 60


def test_straight_line_is_exact_across_counter_wrap() -> None:
    odometry = Odometry(ROBOT, 0.1, -0.2, 0.3)
    drive(odometry, (NEAR_WRAP, NEAR_WRAP), (37, 37), 400)
    distance = 400 * 37 * STEP_M
    state = odometry.state
    assert state.x_m == pytest.approx(0.1 + distance * math.cos(0.3), abs=1e-12)
    assert state.y_m == pytest.approx(-0.2 + distance * math.sin(0.3), abs=1e-12)
    assert state.theta_rad == pytest.approx(0.3, abs=1e-15)


@pytest.mark.parametrize("per_step", [(30, 20), (-5, 9), (12, -12)])
def test_circle_is_exact_across_counter_wrap(per_step: tuple[int, int]) -> None:
    # Constant counts per sample drive an arc of constant curvature: the pose must lie on the
    # analytic circle, whatever the number of samples.
    odometry = Odometry(ROBOT)
    steps = 3000
    drive(odometry, (NEAR_WRAP, -NEAR_WRAP), per_step, steps)
    ds_right, ds_left = per_step[0] * STEP_M, per_step[1] * STEP_M
    ds = 0.5 * (ds_right + ds_left)
    dtheta = (ds_right - ds_left) / (2.0 * ROBOT.half_axle_m)
    theta = steps * dtheta
    if ds_right == -ds_left:
        expected = (0.0, 0.0)
    else:
        radius = ds / dtheta
        expected = (radius * math.sin(theta), radius * (1.0 - math.cos(theta)))
    state = odometry.state
    assert state.theta_rad == pytest.approx(theta, abs=1e-12)
    assert (state.x_m, state.y_m) == pytest.approx(expected, abs=1e-12)


def test_tiny_turns_use_the_midpoint_rule_without_loss() -> None:
    # One count of difference over a long run: dtheta per sample is far below 1e-4 rad.
    robot = RobotParams(encoder_cpr=2**20)
    odometry = Odometry(robot)
    drive(odometry, (0, 0), (1001, 1000), 2000)
    step_m = robot.travel_per_count_m
    ds, dtheta = 1000.5 * step_m, step_m / (2.0 * robot.half_axle_m)
    radius, theta = ds / dtheta, 2000 * dtheta
    assert odometry.state.x_m == pytest.approx(radius * math.sin(theta), rel=1e-12)
    assert odometry.state.y_m == pytest.approx(radius * (1.0 - math.cos(theta)), rel=1e-9)


def test_reversed_encoders_count_down_when_driving_forward() -> None:
    odometry = Odometry(RobotParams(encoder_sign_right=-1, encoder_sign_left=-1))
    drive(odometry, (0, 0), (-10, -10), 10)
    assert odometry.state.x_m == pytest.approx(100 * STEP_M, abs=1e-15)


def test_velocity_comes_from_reported_wheel_speeds_when_present() -> None:
    odometry = Odometry(ROBOT)
    odometry.update(0, 0, 0.005, 3.0, 1.0)
    state = odometry.update(10, 10, 0.005, 3.0, 1.0)
    assert state.v_m_s == pytest.approx(ROBOT.wheel_radius_m * 2.0)
    assert state.w_rad_s == pytest.approx(ROBOT.wheel_radius_m * 2.0 / (2 * ROBOT.half_axle_m))


def test_a_saturated_reported_speed_gives_way_to_the_count_deltas() -> None:
    # The ENCODER frame's speed saturates at +-32.767 rad/s: wheels turning at +-40 rad/s
    # report the limits, which would read as a slower spin than the counts show.
    odometry = Odometry(ROBOT)
    odometry.update(0, 0, 0.005, 0.0, 0.0)
    counts = round(40.0 * 0.005 / STEP_M * ROBOT.wheel_radius_m)
    state = odometry.update(counts, -counts, 0.005, SPEED_MAX_RAD_S, -SPEED_MAX_RAD_S)
    assert state.v_m_s == 0.0
    assert state.w_rad_s == pytest.approx(counts * STEP_M / ROBOT.half_axle_m / 0.005)
    assert state.w_rad_s > 1.2 * ROBOT.wheel_radius_m * SPEED_MAX_RAD_S / ROBOT.half_axle_m


def test_velocity_comes_from_count_deltas_without_reported_speeds() -> None:
    odometry = Odometry(ROBOT)
    odometry.update(0, 0, 0.005)
    state = odometry.update(20, 10, 0.004)
    assert state.v_m_s == pytest.approx(15 * STEP_M / 0.004)
    assert state.w_rad_s == pytest.approx(10 * STEP_M / (2 * ROBOT.half_axle_m) / 0.004)


def test_first_sample_only_latches_the_counts() -> None:
    odometry = Odometry(ROBOT, 1.0, 2.0, 3.0)
    state = odometry.update(123456, -98765, 0.005)
    assert tuple(state) == (1.0, 2.0, 3.0, 0.0, 0.0)
