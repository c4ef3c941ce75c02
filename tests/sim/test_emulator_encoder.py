"""ENCODER and TRUE_POSE frames carry what the plant says, through the drivers' parameters."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from afsmc_hil.config.emulation import Disturbance, DisturbanceProfile, NoiseParams
from afsmc_hil.config.scenario import InitialPose
from afsmc_hil.errors import ConfigError
from firmware_protocol import CommandCode, EncoderStatus, position_delta_counts
from firmware_protocol.messages import HEADING_SCALE_RAD, POSE_SCALE_M
from sim_device.plant import Plant
from tests.helpers.emulator_rig import (
    LEFT,
    RIGHT,
    config,
    encoders,
    lockstep_host,
    scenario,
    true_poses,
)

# Rolling backwards and turning under a constant disturbance, without any torque.
DRIFT = Disturbance(
    force_n=DisturbanceProfile(constant=0.2), torque_nm=DisturbanceProfile(constant=0.004)
)


@pytest.mark.parametrize(
    "noise",
    [NoiseParams(), NoiseParams(encoder_counts=3.0, wheel_speed_rad_s=0.05)],
    ids=["ideal", "noisy"],
)
def test_encoder_frames_carry_the_plants_counts_and_speeds(noise: NoiseParams) -> None:
    emulator_config = config(scenario(disturbance=DRIFT, noise=noise, seed=7))
    start = emulator_config.initial_pose
    reference = Plant(
        emulator_config.plant,
        x_m=start.x_m,
        y_m=start.y_m,
        theta_rad=start.theta_rad,
        disturbance=DRIFT,
        noise=noise,
        rng=np.random.default_rng(7),
    )
    with lockstep_host(emulator_config) as host:
        for k in range(120):
            replies = host.sync()
            reading = reference.read_encoders()
            left, right = encoders(replies)[LEFT], encoders(replies)[RIGHT]
            assert (left.counter, right.counter) == (k & 0xF, k & 0xF)
            assert (left.position_counts, right.position_counts) == (
                reading.counts_left,
                reading.counts_right,
            )
            assert left.speed_rad_s == pytest.approx(reading.speed_left_rad_s, abs=1e-9)
            assert right.speed_rad_s == pytest.approx(reading.speed_right_rad_s, abs=1e-9)
            assert left.status == EncoderStatus(0)  # IDLE: neither enabled nor in fault
            [pose] = true_poses(replies)
            x_m, y_m, theta_rad = reference.pose
            assert pose.sync_counter & 0xF == k & 0xF
            assert pose.x_m == pytest.approx(x_m, abs=POSE_SCALE_M)
            assert pose.y_m == pytest.approx(y_m, abs=POSE_SCALE_M)
            assert pose.theta_rad == pytest.approx(theta_rad, abs=HEADING_SCALE_RAD)
            assert host.emulator.true_pose == reference.pose
            for _ in range(5):  # one 5 ms period in the emulator's 1 ms substeps
                reference.step(0.001, 0.0, 0.0)
    assert reading.counts_left < -50  # it did roll backwards


@pytest.mark.parametrize(("rate_hz", "every"), [(200.0, 1), (300.0, 2), (1000.0, 5)])
def test_true_pose_is_sent_at_most_at_200_hz(rate_hz: float, every: int) -> None:
    with lockstep_host(config(scenario(control_rate_hz=rate_hz))) as host:
        sent = [k for k in range(20) if true_poses(host.sync())]
    assert sent == list(range(0, 20, every))


def test_true_pose_heading_is_wrapped_to_plus_minus_pi() -> None:
    with lockstep_host(config(initial_pose=InitialPose(theta_rad=3 * math.pi + 0.25))) as host:
        [pose] = true_poses(host.sync())
    assert pose.theta_rad == pytest.approx(-math.pi + 0.25, abs=HEADING_SCALE_RAD)


def test_encoder_direction_negates_position_and_speed() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "encoder_direction", -1)
        host.enable()
        host.cycles(30, (0.1, 0.1))
        replies = encoders(host.sync())
    assert replies[RIGHT].position_counts > 100
    assert replies[LEFT].position_counts == -replies[RIGHT].position_counts
    assert replies[LEFT].speed_rad_s == -replies[RIGHT].speed_rad_s


def test_a_reversed_encoder_shows_as_a_wrong_sign_until_encoder_direction_fixes_it() -> None:
    reversed_plant = dataclasses.replace(scenario().plant, encoder_sign_left=-1)
    with lockstep_host(config(plant=reversed_plant)) as host:
        host.enable()
        host.cycles(20, (0.1, 0.1))
        wrong = encoders(host.sync())
        assert wrong[LEFT].speed_rad_s < 0 < wrong[RIGHT].speed_rad_s
        host.command(0, CommandCode.DISABLE)  # parameters are written outside ENABLED
        host.write_ok(LEFT, "encoder_direction", -1)
        host.enable()
        host.cycles(5, (0.1, 0.1))
        fixed = encoders(host.sync())
    assert fixed[LEFT].speed_rad_s == pytest.approx(fixed[RIGHT].speed_rad_s)
    assert fixed[LEFT].speed_rad_s > 0


def test_counts_per_rev_scales_the_reported_speed_not_the_count() -> None:
    with lockstep_host() as host:
        host.write_ok(LEFT, "counts_per_rev", 2048)  # the encoder really gives 4096
        host.enable()
        host.cycles(20, (0.1, 0.1))
        replies = encoders(host.sync())
    assert replies[LEFT].position_counts == replies[RIGHT].position_counts
    assert replies[LEFT].speed_rad_s == pytest.approx(2 * replies[RIGHT].speed_rad_s, abs=2e-3)


def test_position_counts_wrap_around_int32() -> None:
    start = 2**31 - 50
    plant = dataclasses.replace(scenario().plant, encoder_start_counts=start)
    with lockstep_host(config(plant=plant)) as host:
        first = encoders(host.sync())[LEFT].position_counts
        host.enable()
        host.cycles(30, (0.1, 0.1))
        last = encoders(host.sync())[LEFT].position_counts
    assert first == start
    assert last < 0  # wrapped past 2^31 - 1
    assert position_delta_counts(last, first) > 50


def test_the_plants_encoder_must_give_a_count_per_rev_the_drivers_parameter_holds() -> None:
    finest = dataclasses.replace(scenario().plant, encoder_cpr=2**24)
    with lockstep_host(config(plant=finest)) as host:
        assert host.read(LEFT, "counts_per_rev").value == 2**24
    too_fine = dataclasses.replace(scenario().plant, encoder_cpr=2**24 + 1)
    with pytest.raises(ConfigError, match=r"plant\.encoder_cpr: 16777217 counts is outside"):
        config(plant=too_fine)
