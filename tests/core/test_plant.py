"""The emulated robot obeys the dynamics of control.md section 2 and reports like the drivers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from afsmc_hil.config.emulation import (
    Disturbance,
    DisturbanceProfile,
    NoiseParams,
    PlantParams,
    Sine,
)
from firmware_protocol import SPEED_MAX_RAD_S
from sim_device.plant import Plant
from sim_device.sensors import (
    WHEEL_SPEED_RAW_LIMIT,
    WHEEL_SPEED_RESOLUTION_RAD_S,
    EncoderReading,
    encoder_counts,
    quantise_wheel_speed,
    wheel_speed_raw,
    wrap_int32,
)

PARAMS = PlantParams()


def test_kinetic_energy_is_conserved_without_torque_and_disturbance() -> None:
    plant = Plant(PARAMS, v_m_s=0.3, w_rad_s=4.0)
    energy_j = plant.kinetic_energy_j()
    for _ in range(2000):
        plant.step(0.005, 0.0, 0.0)
    # The offset centre of mass trades energy between v and w; their sum must stay put.
    assert plant.state.v_m_s != pytest.approx(0.3, rel=1e-3)
    assert plant.kinetic_energy_j() == pytest.approx(energy_j, rel=1e-9)


def test_pure_translation_torque_gives_the_analytic_acceleration() -> None:
    plant = Plant(PARAMS)
    dv, dw = plant.accelerations(0.1, 0.1)
    expected = 0.2 / (PARAMS.wheel_radius_m * PARAMS.translational_inertia_kg)
    assert dv == pytest.approx(expected, rel=1e-12)
    assert dw == 0.0
    plant.step(0.5, 0.1, 0.1)
    # Constant acceleration from rest: RK4 is exact.
    assert plant.state.v_m_s == pytest.approx(expected * 0.5, rel=1e-12)
    assert plant.state.w_rad_s == 0.0
    assert plant.state.x_m == pytest.approx(0.5 * expected * 0.25, rel=1e-12)


def test_pure_rotation_torque_gives_the_analytic_acceleration() -> None:
    plant = Plant(PARAMS)
    dv, dw = plant.accelerations(0.05, -0.05)
    expected = PARAMS.half_axle_m / PARAMS.wheel_radius_m * 0.1 / PARAMS.rotational_inertia_kg_m2
    assert dv == 0.0
    assert dw == pytest.approx(expected, rel=1e-12)
    plant.step(0.001, 0.05, -0.05)
    assert plant.state.w_rad_s / 0.001 == pytest.approx(expected, rel=1e-9)


def test_spinning_pushes_the_offset_centre_of_mass_forward() -> None:
    # M_v v' = m_c d w^2: the centripetal term of an offset centre of mass (departure 1).
    plant = Plant(PARAMS, w_rad_s=2.0)
    dv, dw = plant.accelerations(0.0, 0.0)
    m_c_d = PARAMS.chassis_mass_kg * PARAMS.com_offset_m
    assert dv == pytest.approx(m_c_d * 4.0 / PARAMS.translational_inertia_kg, rel=1e-12)
    assert dw == 0.0


def test_the_internal_step_does_not_depend_on_the_control_period() -> None:
    coarse = Plant(PARAMS, x_m=0.1, v_m_s=0.05, w_rad_s=0.3)
    fine = Plant(PARAMS, x_m=0.1, v_m_s=0.05, w_rad_s=0.3)
    coarse.step(0.005, 0.2, -0.1)
    for _ in range(5):
        fine.step(0.001, 0.2, -0.1)
    assert coarse.state == pytest.approx(fine.state, rel=1e-12, abs=1e-15)
    assert coarse.time_s == pytest.approx(0.005)


def test_drivers_clamp_the_torque_to_their_limit() -> None:
    plant = Plant(PARAMS)
    assert plant.accelerations(5.0, 5.0) == plant.accelerations(0.5, 0.5)


def test_disturbance_opposes_the_drive() -> None:
    disturbance = Disturbance(force_n=DisturbanceProfile(constant=0.2))
    plant = Plant(PARAMS, disturbance=disturbance)
    dv, _ = plant.accelerations(0.0, 0.0)
    assert dv == pytest.approx(-0.2 / PARAMS.translational_inertia_kg)


def test_disturbance_profile_is_a_constant_plus_sinusoids() -> None:
    profile = DisturbanceProfile(
        constant=0.05, sines=(Sine(amplitude=0.15, frequency_rad_s=3.0, phase_rad=0.5),)
    )
    assert profile.value(0.7) == pytest.approx(0.05 + 0.15 * math.sin(2.1 + 0.5))
    assert DisturbanceProfile().is_zero


def test_encoder_counts_step_at_the_edges_half_a_count_from_the_start() -> None:
    count_rad = math.tau / 4096
    assert encoder_counts(0.49 * count_rad, 4096, 1) == 0
    assert encoder_counts(0.51 * count_rad, 4096, 1) == 1
    assert encoder_counts(-0.51 * count_rad, 4096, 1) == -1
    assert encoder_counts(math.tau / 4, 4096, 1) == 1024


def test_a_reversed_encoder_counts_the_same_edges_the_other_way() -> None:
    for angle in (0.3, -0.3, 1.0001, 17.25):
        assert encoder_counts(angle, 4096, -1) == -encoder_counts(angle, 4096, 1)


def test_encoder_counter_wraps_as_a_signed_32_bit_integer() -> None:
    assert wrap_int32(2**31) == -(2**31)
    assert wrap_int32(-(2**31) - 1) == 2**31 - 1
    assert encoder_counts(math.tau, 4096, 1, start_counts=2**31 - 100) == -(2**31) + 3996


def test_reported_wheel_speed_is_rounded_to_the_protocol_resolution() -> None:
    assert wheel_speed_raw(1.2344) == 1234
    assert quantise_wheel_speed(1.2346) == pytest.approx(1.235, abs=1e-12)
    assert quantise_wheel_speed(-0.00049) == 0.0


def test_reported_wheel_speed_saturates_at_the_int16_range() -> None:
    assert wheel_speed_raw(100.0) == WHEEL_SPEED_RAW_LIMIT
    assert wheel_speed_raw(-100.0) == -WHEEL_SPEED_RAW_LIMIT
    assert quantise_wheel_speed(40.0) == pytest.approx(32.767)


def test_plant_counts_follow_the_wheel_angles_and_signs() -> None:
    params = PlantParams(encoder_sign_left=-1, encoder_start_counts=2**31 - 10)
    plant = Plant(params, v_m_s=0.2)
    plant.step(0.5, 0.0, 0.0)
    reading = plant.read_encoders()
    angle_right, angle_left = plant.wheel_angles_rad
    assert angle_right == pytest.approx(0.1 / params.wheel_radius_m, rel=1e-12)
    assert angle_left == angle_right
    counts = round(angle_right * 4096 / math.tau)
    assert reading.counts_right == wrap_int32(2**31 - 10 + counts)
    assert reading.counts_left == wrap_int32(2**31 - 10 - counts)
    assert reading.speed_right_rad_s == pytest.approx(quantise_wheel_speed(0.2 / 0.033))
    assert reading.speed_left_rad_s == pytest.approx(-quantise_wheel_speed(0.2 / 0.033))


@given(
    travel_m=st.floats(-1e4, 1e4),
    turned_rad=st.floats(-1e3, 1e3),
    v_m_s=st.floats(-2.0, 2.0),
    w_rad_s=st.floats(-20.0, 20.0),
    sign_right=st.sampled_from([1, -1]),
    start=st.integers(-(2**31), 2**31 - 1),
)
def test_plant_readings_are_the_sensor_model_of_its_wheels(
    travel_m: float, turned_rad: float, v_m_s: float, w_rad_s: float, sign_right: int, start: int
) -> None:
    params = PlantParams(encoder_sign_right=sign_right, encoder_start_counts=start)
    plant = Plant(params, theta_rad=0.3, v_m_s=v_m_s, w_rad_s=w_rad_s)
    plant._travel = travel_m  # place the wheels anywhere without simulating the way there
    plant._theta += turned_rad
    reading = plant.read_encoders()
    (angle_right, angle_left), (speed_right, speed_left) = (
        plant.wheel_angles_rad,
        plant.wheel_speeds_rad_s,
    )
    assert reading == (
        encoder_counts(angle_right, 4096, sign_right, start),
        encoder_counts(angle_left, 4096, 1, start),
        quantise_wheel_speed(sign_right * speed_right),
        quantise_wheel_speed(speed_left),
    )


def test_noise_is_reproducible_from_the_seed() -> None:
    noise = NoiseParams(encoder_counts=2.0, wheel_speed_rad_s=0.01)

    def readings(seed: int) -> list[EncoderReading]:
        plant = Plant(PARAMS, v_m_s=0.1, noise=noise, rng=np.random.default_rng(seed))
        out = []
        for _ in range(20):
            plant.step(0.005, 0.0, 0.0)
            out.append(plant.read_encoders())
        return out

    assert readings(7) == readings(7)
    assert readings(7) != readings(8)


def test_noise_without_a_generator_is_refused() -> None:
    with pytest.raises(ValueError, match="Generator"):
        Plant(PARAMS, noise=NoiseParams(encoder_counts=1.0))


def test_plant_refuses_non_finite_torque() -> None:
    with pytest.raises(ValueError, match="finite"):
        Plant(PARAMS).step(0.005, math.nan, 0.0)


_DISTURBED = Disturbance(
    force_n=DisturbanceProfile(
        constant=0.05, sines=(Sine(amplitude=0.1, frequency_rad_s=7.0, phase_rad=0.3),)
    ),
    torque_nm=DisturbanceProfile(sines=(Sine(amplitude=0.01, frequency_rad_s=2.0),)),
)


@given(
    torques=st.lists(st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8)), max_size=12),
    dt_s=st.sampled_from([0.001, 0.0004, 0.0025]),
    disturbed=st.booleans(),
)
def test_stepping_each_torque_in_one_call_is_stepping_them_one_by_one(
    torques: list[tuple[float, float]], dt_s: float, disturbed: bool
) -> None:
    disturbance = _DISTURBED if disturbed else Disturbance()
    one_by_one = Plant(PARAMS, v_m_s=0.1, w_rad_s=0.5, disturbance=disturbance)
    at_once = Plant(PARAMS, v_m_s=0.1, w_rad_s=0.5, disturbance=disturbance)
    for right, left in torques:
        one_by_one.step(dt_s, right, left)
    at_once.step_each(dt_s, [right for right, _ in torques], [left for _, left in torques])
    assert at_once.state == one_by_one.state  # bit for bit
    assert at_once.time_s == one_by_one.time_s
    assert at_once.wheel_angles_rad == one_by_one.wheel_angles_rad


def test_stepping_each_torque_refuses_a_non_finite_one_before_moving() -> None:
    plant = Plant(PARAMS, v_m_s=0.1)
    before = plant.state
    with pytest.raises(ValueError, match="finite"):
        plant.step_each(0.001, [0.1, 0.1, math.inf], [0.1, 0.1, 0.1])
    assert plant.state == before
    assert plant.time_s == 0.0


def test_wheel_speed_signal_matches_the_wire_protocol() -> None:
    assert pytest.approx(SPEED_MAX_RAD_S) == WHEEL_SPEED_RAW_LIMIT * WHEEL_SPEED_RESOLUTION_RAD_S
