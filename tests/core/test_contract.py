"""The control core is docs/control.md formula by formula, checked against independent forms."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from afsmc_hil.core.controllers import (
    AfsmcController,
    KanayamaController,
    KanayamaGains,
    SlidingModeGains,
    SmcController,
)
from afsmc_hil.core.controllers.base import TorqueMap
from afsmc_hil.core.fuzzy import memberships
from afsmc_hil.core.odometry import Odometry
from afsmc_hil.core.references import (
    CircleReference,
    FigureEightReference,
    LineReference,
    Reference,
    ReferenceSample,
    WaypointReference,
)
from afsmc_hil.core.robot import RobotParams, RobotState
from firmware_protocol.messages import SPEED_MAX_RAD_S

ROBOT = RobotParams()
UNLIMITED = RobotParams(torque_limit_nm=1e9)

unit = st.floats(-1.0, 1.0)
states = st.builds(RobotState, unit, unit, st.floats(-7.0, 7.0), unit, unit)
samples = st.builds(ReferenceSample, unit, unit, st.floats(-7.0, 7.0), unit, unit, unit, unit)


def body_accelerations(
    robot: RobotParams, tau_right: float, tau_left: float, v: float, w: float
) -> tuple[float, float]:
    """(v', w') of control.md 2 without disturbance, solved for the accelerations."""
    coupling = robot.chassis_mass_kg * robot.com_offset_m
    r, half_axle = robot.wheel_radius_m, robot.half_axle_m
    dv = ((tau_right + tau_left) / r + coupling * w * w) / robot.translational_inertia_kg
    dw = ((half_axle / r) * (tau_right - tau_left) - coupling * w * v) / (
        robot.rotational_inertia_kg_m2
    )
    return dv, dw


def point_acceleration(
    b: float, theta: float, v: float, w: float, dv: float, dw: float
) -> tuple[float, float]:
    """P'' of control.md 4.1, from the second derivative of A + b (cos theta, sin theta)."""
    # d/dt of P' = (v c - b w s, v s + b w c), term by term.
    c, s = math.cos(theta), math.sin(theta)
    return (
        dv * c - v * s * w - b * dw * s - b * w * c * w,
        dv * s + v * c * w + b * dw * c - b * w * s * w,
    )


def rule_table_gain(error: float, rate: float) -> float:
    """u_f of control.md 4.4 from its table, with the memberships written from their triangles."""

    def triangle(x: float, left: float, peak: float, right: float) -> float:
        x = min(1.0, max(-1.0, x))
        if x == peak:
            return 1.0
        if left < x < peak:
            return (x - left) / (peak - left)
        if peak < x < right:
            return (right - x) / (right - peak)
        return 0.0

    sets = ((-1.0, -1.0, 0.0), (-1.0, 0.0, 1.0), (0.0, 1.0, 1.0))
    table = ((1.0, 1.0, 0.0), (1.0, 0.0, 1.0), (0.0, 1.0, 1.0))
    weights = [
        (triangle(error, *sets[i]) * triangle(rate, *sets[j]), table[i][j])
        for i in range(3)
        for j in range(3)
    ]
    return sum(w * z for w, z in weights) / sum(w for w, _ in weights)


# 1. Robot


@given(
    r=st.floats(0.01, 0.2),
    half_axle=st.floats(0.02, 0.5),
    d=st.floats(0.0, 0.2),
    m_c=st.floats(0.1, 20.0),
    m_w=st.floats(0.0, 2.0),
    i_c=st.floats(1e-4, 1.0),
    i_w=st.floats(0.0, 1e-2),
    i_m=st.floats(0.0, 1e-2),
    v=unit,
    w=st.floats(-10.0, 10.0),
)
def test_derived_inertias_hold_the_kinetic_energy_of_chassis_and_wheels(
    r: float,
    half_axle: float,
    d: float,
    m_c: float,
    m_w: float,
    i_c: float,
    i_w: float,
    i_m: float,
    v: float,
    w: float,
) -> None:
    robot = RobotParams(
        wheel_radius_m=r,
        half_axle_m=half_axle,
        com_offset_m=d,
        chassis_mass_kg=m_c,
        wheel_mass_kg=m_w,
        chassis_inertia_kg_m2=i_c,
        wheel_inertia_kg_m2=i_w,
        wheel_diameter_inertia_kg_m2=i_m,
    )
    # Energy of each body on its own: C moves at (v, d w) in the body frame, each wheel's centre
    # at v +- L w, and each wheel spins at (v +- L w) / R and turns with the chassis at w.
    chassis = 0.5 * m_c * (v * v + d * d * w * w) + 0.5 * i_c * w * w
    wheels = sum(
        0.5 * m_w * (v + side * half_axle * w) ** 2
        + 0.5 * i_w * ((v + side * half_axle * w) / r) ** 2
        + 0.5 * i_m * w * w
        for side in (1.0, -1.0)
    )
    model = (
        0.5 * robot.translational_inertia_kg * v * v + 0.5 * robot.rotational_inertia_kg_m2 * w * w
    )
    assert model == pytest.approx(chassis + wheels, rel=1e-12, abs=1e-15)
    assert robot.mass_kg == m_c + 2 * m_w
    assert robot.inertia_kg_m2 == pytest.approx(
        i_c + m_c * d * d + 2 * m_w * half_axle**2 + 2 * i_m
    )


def test_the_right_wheel_faster_turns_the_robot_left() -> None:
    right, left = ROBOT.wheel_speeds_rad_s(0.1, 0.5)
    assert right > left > 0.0
    assert right == pytest.approx((0.1 + 0.08 * 0.5) / 0.033)
    assert ROBOT.body_velocity(right, left) == pytest.approx((0.1, 0.5))


# 4.1-4.4 Sliding-mode laws


@pytest.mark.parametrize("controller", [AfsmcController, SmcController])
@given(state=states, reference=samples)
# Draws that once made the oracle and the controller disagree on the sign of a surface that is
# zero to working precision (a subnormal and a tiny theta_r).
@example(
    state=RobotState(0.0, 1.0, 0.0, 0.0, 0.0),
    reference=ReferenceSample(0.0, 1.0, 2.2722057733983736e-80, 0.0, 0.0, 0.0, 0.0),
)
@example(
    state=RobotState(0.0, 0.5, 0.0, 0.0, 0.0),
    reference=ReferenceSample(0.0, 0.5, 2.225e-311, 0.0, 0.0, 0.0, 0.0),
)
def test_sliding_law_is_the_reaching_law_of_the_contract(
    controller: type[AfsmcController | SmcController], state: RobotState, reference: ReferenceSample
) -> None:
    gains = SlidingModeGains(
        look_ahead_m=0.03,
        surface_gain_per_s=5.0,
        reaching_gain_per_s=7.0,
        error_switching_gain_per_s2=3.0,
        min_switching_gain_m_s2=0.1,
        fuzzy_gain_m_s2=0.6,
        error_scale_m=0.2,
        error_rate_scale_m_s=0.3,
    )
    b, k = gains.look_ahead_m, gains.surface_gain_per_s
    x, y, theta, v, w = state
    x_r, y_r, theta_r, v_r, w_r, dv_r, dw_r = reference
    # e = P - P_r and e' = P' - P_r' as the contract defines them: each point first, then the
    # difference. Written as one sum, the rounding of a ~1e-80 difference may differ and with it
    # the sign of a surface that is zero to working precision.
    point = (x + b * math.cos(theta), y + b * math.sin(theta))
    ref_point = (x_r + b * math.cos(theta_r), y_r + b * math.sin(theta_r))
    velocity = (
        v * math.cos(theta) - b * w * math.sin(theta),
        v * math.sin(theta) + b * w * math.cos(theta),
    )
    ref_velocity = (
        v_r * math.cos(theta_r) - b * w_r * math.sin(theta_r),
        v_r * math.sin(theta_r) + b * w_r * math.cos(theta_r),
    )
    e = (point[0] - ref_point[0], point[1] - ref_point[1])
    de = (velocity[0] - ref_velocity[0], velocity[1] - ref_velocity[1])
    surface = [de[i] + k * e[i] for i in range(2)]
    ref_acceleration = point_acceleration(b, theta_r, v_r, w_r, dv_r, dw_r)
    desired = []
    for i in range(2):
        if controller is AfsmcController:
            scheduled = rule_table_gain(e[i] / gains.error_scale_m, de[i] / 0.3)
        else:
            scheduled = 1.0
        gain = gains.min_switching_gain_m_s2 + gains.fuzzy_gain_m_s2 * scheduled
        sgn = (surface[i] > 0) - (surface[i] < 0)
        desired.append(
            ref_acceleration[i]
            - k * de[i]
            - gains.reaching_gain_per_s * surface[i]
            - (gain + gains.error_switching_gain_per_s2 * abs(e[i])) * sgn
        )

    out = controller(UNLIMITED, gains).step(state, reference)
    dv, dw = body_accelerations(UNLIMITED, out.tau_right_nm, out.tau_left_nm, v, w)
    achieved = point_acceleration(b, theta, v, w, dv, dw)
    assert out.internals[:6] == pytest.approx((*e, *de, *surface), rel=1e-9, abs=1e-12)
    assert achieved == pytest.approx(desired, rel=1e-8, abs=1e-9)


@pytest.mark.parametrize("controller", [AfsmcController, SmcController])
@pytest.mark.parametrize("t_s", [0.0, 3.3, 11.0])
def test_on_the_reference_the_switching_term_is_zero(
    controller: type[AfsmcController | SmcController], t_s: float
) -> None:
    # sgn(0) = 0: on the surface the law asks for the reference's own accelerations.
    reference = FigureEightReference().sample(t_s)
    state = RobotState(*reference[:5])
    out = controller(UNLIMITED, SlidingModeGains()).step(state, reference)
    assert out.internals[4:6] == (0.0, 0.0)
    assert body_accelerations(
        UNLIMITED, out.tau_right_nm, out.tau_left_nm, state.v_m_s, state.w_rad_s
    ) == pytest.approx((reference.dv_m_s2, reference.dw_rad_s2), rel=1e-9, abs=1e-12)


@given(x=st.floats(-3.0, 3.0))
def test_memberships_are_the_contracts_triangles(x: float) -> None:
    n, z, p = memberships(x)
    clamped = min(1.0, max(-1.0, x))
    assert (n, z, p) == pytest.approx((max(0.0, -clamped), 1.0 - abs(clamped), max(0.0, clamped)))


@given(e=st.floats(-2.0, 2.0), de=st.floats(-2.0, 2.0))
def test_afsmc_gain_is_d_min_plus_k_f_times_the_rule_table(e: float, de: float) -> None:
    gains = SlidingModeGains()
    afsmc = AfsmcController(ROBOT, gains)
    d_x, d_y, u_x, u_y = afsmc.switching_gains(e * 0.05, de * 0.02, -e * 0.05, de * 0.02)
    assert u_x == pytest.approx(rule_table_gain(e, de), abs=1e-12)
    assert u_y == pytest.approx(rule_table_gain(-e, de), abs=1e-12)
    assert d_x == pytest.approx(0.04 + 0.5 * u_x)
    assert d_y == pytest.approx(0.04 + 0.5 * u_y)


# 4.5 Computed torque and its limit


@given(
    dv=st.floats(-50.0, 50.0),
    dw=st.floats(-500.0, 500.0),
    v=st.floats(-2.0, 2.0),
    w=st.floats(-20.0, 20.0),
)
def test_torques_stay_within_the_limit_and_keep_the_turning_part(
    dv: float, dw: float, v: float, w: float
) -> None:
    limit = ROBOT.torque_limit_nm
    wanted_right, wanted_left, _ = TorqueMap(UNLIMITED).torques(dv, dw, v, w)
    forward, turn = (wanted_right + wanted_left) / 2, (wanted_right - wanted_left) / 2
    right, left, saturated = TorqueMap(ROBOT).torques(dv, dw, v, w)
    assert abs(right) <= limit and abs(left) <= limit
    assert saturated == (abs(forward) + abs(turn) > limit)
    if not saturated:
        assert (right, left) == pytest.approx((wanted_right, wanted_left), rel=1e-12, abs=1e-15)
    elif abs(turn) <= limit:
        assert (right - left) / 2 == pytest.approx(turn, rel=1e-9, abs=1e-12)
        assert (right + left) / 2 == pytest.approx(
            math.copysign(limit - abs(turn), forward), rel=1e-9, abs=1e-12
        )
    else:
        assert (right, left) == (math.copysign(limit, turn), -math.copysign(limit, turn))


def test_a_reference_ahead_pushes_both_wheels_forward_and_one_to_the_left_turns_left() -> None:
    at_rest = RobotState(0.0, 0.0, 0.0, 0.0, 0.0)
    for controller in (
        AfsmcController(ROBOT, SlidingModeGains()),
        SmcController(ROBOT, SlidingModeGains()),
        KanayamaController(ROBOT, KanayamaGains()),
    ):
        ahead = controller.step(at_rest, LineReference(start_x_m=0.05).sample(0.0))
        assert ahead.tau_right_nm > 0.0 and ahead.tau_left_nm > 0.0
        left = controller.step(at_rest, LineReference(start_x_m=0.05, start_y_m=0.05).sample(0.0))
        assert left.tau_right_nm > left.tau_left_nm


# 4.6 Kanayama


def test_kanayama_starting_gains_are_the_contracts() -> None:
    gains = KanayamaGains()
    assert (gains.k_x_per_s, gains.k_y_per_m2, gains.k_theta_per_m, gains.k_velocity_per_s) == (
        10.0,
        200.0,
        30.0,
        30.0,
    )


def arc(state: RobotState, dt: float) -> RobotState:
    """The robot's state after dt at constant (v, w): the exact unicycle arc."""
    x, y, theta, v, w = state
    half = w * dt / 2
    chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
    mid = theta + half
    return RobotState(x + chord * math.cos(mid), y + chord * math.sin(mid), theta + w * dt, v, w)


@given(
    t_s=st.floats(0.0, 30.0),
    offset=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-3.0, 3.0)),
    v=st.floats(-0.3, 0.3),
    w=st.floats(-2.0, 2.0),
)
def test_kanayama_is_the_law_of_the_contract_with_its_exact_velocity_loop(
    t_s: float, offset: tuple[float, float, float], v: float, w: float
) -> None:
    reference = FigureEightReference()
    here = reference.sample(t_s)
    state = RobotState(here.x_m + offset[0], here.y_m + offset[1], here.theta_rad + offset[2], v, w)
    controller = KanayamaController(UNLIMITED, KanayamaGains())
    out = controller.step(state, here)

    c, s = math.cos(state.theta_rad), math.sin(state.theta_rad)
    dx, dy = here.x_m - state.x_m, here.y_m - state.y_m
    x_e, y_e = c * dx + s * dy, -s * dx + c * dy
    theta_e = math.remainder(here.theta_rad - state.theta_rad, math.tau)
    v_c = here.v_m_s * math.cos(theta_e) + 10.0 * x_e
    w_c = here.w_rad_s + here.v_m_s * (200.0 * y_e + 30.0 * math.sin(theta_e))
    assert out.internals == pytest.approx((x_e, y_e, theta_e, v_c, w_c), rel=1e-9, abs=1e-12)

    # z_c' along the motion, by central differences of the law's own commands.
    h = 1e-6
    after = controller.step(arc(state, h), reference.sample(t_s + h)).internals
    before = controller.step(arc(state, -h), reference.sample(t_s - h)).internals
    dv_c, dw_c = (after[3] - before[3]) / (2 * h), (after[4] - before[4]) / (2 * h)
    dv, dw = body_accelerations(UNLIMITED, out.tau_right_nm, out.tau_left_nm, v, w)
    assert dv == pytest.approx(dv_c + 30.0 * (v_c - v), rel=1e-5, abs=1e-5)
    assert dw == pytest.approx(dw_c + 30.0 * (w_c - w), rel=1e-5, abs=1e-4)


# 5. Odometry

STEP_M = ROBOT.travel_per_count_m


@given(
    right=st.integers(-5000, 5000),
    left=st.integers(-5000, 5000),
    start=st.integers(-(2**31), 2**31 - 1),
    theta=st.floats(-10.0, 10.0),
)
def test_odometry_integrates_the_exact_arc_across_counter_wrap(
    right: int, left: int, start: int, theta: float
) -> None:
    def int32(n: int) -> int:
        return (n + 2**31) % 2**32 - 2**31

    odometry = Odometry(ROBOT, 0.0, 0.0, theta)
    odometry.update(int32(start), int32(-start), 0.005)
    state = odometry.update(int32(start + right), int32(-start + left), 0.005)
    ds = (right + left) * STEP_M / 2
    dtheta = (right - left) * STEP_M / (2 * ROBOT.half_axle_m)
    if dtheta == 0.0:
        x, y = ds * math.cos(theta), ds * math.sin(theta)
    else:
        radius = ds / dtheta
        x = radius * (math.sin(theta + dtheta) - math.sin(theta))
        y = -radius * (math.cos(theta + dtheta) - math.cos(theta))
    assert (state.x_m, state.y_m) == pytest.approx((x, y), rel=1e-9, abs=1e-12)
    assert state.theta_rad == pytest.approx(theta + dtheta, rel=1e-12, abs=1e-15)
    assert (state.v_m_s, state.w_rad_s) == pytest.approx((ds / 0.005, dtheta / 0.005))


@given(
    right=st.floats(-40.0, 40.0),
    left=st.floats(-40.0, 40.0),
    reversed_left=st.booleans(),
)
def test_reported_speeds_are_used_unless_one_is_at_the_signal_limit(
    right: float, left: float, reversed_left: bool
) -> None:
    robot = RobotParams(encoder_sign_left=-1 if reversed_left else 1)
    sign_left = -1 if reversed_left else 1
    # What the drivers report: the raw reading, limited to the signal's range.
    raw_right = max(-32.768, min(SPEED_MAX_RAD_S, right))
    raw_left = max(-32.768, min(SPEED_MAX_RAD_S, sign_left * left))
    counts_right = round(right * 0.005 * 4096 / math.tau)
    counts_left = sign_left * round(left * 0.005 * 4096 / math.tau)
    odometry = Odometry(robot)
    odometry.update(0, 0, 0.005)
    state = odometry.update(counts_right, counts_left, 0.005, raw_right, raw_left)
    if max(abs(raw_right), abs(raw_left)) >= SPEED_MAX_RAD_S:
        expected = robot.body_velocity(
            counts_right * math.tau / 4096 / 0.005,
            sign_left * counts_left * math.tau / 4096 / 0.005,
        )
    else:
        expected = robot.body_velocity(raw_right, sign_left * raw_left)
    assert (state.v_m_s, state.w_rad_s) == pytest.approx(expected, rel=1e-12, abs=1e-15)


# 3. References: the analytic velocities and accelerations over the whole path

PATHS: dict[str, tuple[Reference, float]] = {
    "paper circle": (CircleReference(), 4 * math.pi),
    "clockwise circle": (CircleReference(radius_m=0.3, angular_speed_rad_s=-0.7), 9.0),
    "line": (LineReference(heading_rad=-2.0), 10.0),
    "figure-eight": (FigureEightReference(), 2 * math.pi / 0.25),
    "open waypoints": (
        WaypointReference(waypoints_m=((0, 0), (0.4, 0.1), (0.8, -0.2), (1.2, 0), (1.0, 0.5))),
        0.0,
    ),
    "closed waypoints": (
        WaypointReference(
            waypoints_m=((0, 0), (0.5, 0), (0.6, 0.4), (0.1, 0.5)), speed_m_s=0.2, closed=True
        ),
        0.0,
    ),
}


def duration(reference: Reference, period_s: float) -> float:
    return reference.duration_s if isinstance(reference, WaypointReference) else period_s


@pytest.mark.parametrize(("reference", "period_s"), PATHS.values(), ids=PATHS.keys())
def test_analytic_derivatives_match_finite_differences_over_the_whole_path(
    reference: Reference, period_s: float
) -> None:
    h = 1e-5
    end = duration(reference, period_s)
    joints = list(reference._knots_s) if isinstance(reference, WaypointReference) else []
    for k in range(-40, 841):
        t = end * k / 800
        now = reference.sample(t)
        before, after = reference.sample(t - h), reference.sample(t + h)
        c, s = math.cos(now.theta_rad), math.sin(now.theta_rad)
        assert (after.x_m - before.x_m) / (2 * h) == pytest.approx(now.v_m_s * c, abs=1e-7)
        assert (after.y_m - before.y_m) / (2 * h) == pytest.approx(now.v_m_s * s, abs=1e-7)
        # w' of a C2 spline jumps at the joints: a central difference there averages both sides.
        smooth = all(abs(math.fmod(t, end) - j) > 2 * h for j in joints) and t not in (0.0, end)
        turned = math.remainder(after.theta_rad - before.theta_rad, math.tau)
        assert turned / (2 * h) == pytest.approx(now.w_rad_s, abs=1e-6 if smooth else 1e-4)
        assert (after.v_m_s - before.v_m_s) / (2 * h) == pytest.approx(now.dv_m_s2, abs=1e-6)
        if smooth:
            assert (after.w_rad_s - before.w_rad_s) / (2 * h) == pytest.approx(
                now.dw_rad_s2, abs=1e-5
            )


@pytest.mark.parametrize(
    "reference", [PATHS["open waypoints"][0], PATHS["closed waypoints"][0]], ids=["open", "closed"]
)
def test_waypoint_path_is_continuous_in_pose_velocity_and_acceleration_at_its_joints(
    reference: WaypointReference,
) -> None:
    for joint in reference._knots_s:
        before, after = reference.sample(joint - 1e-9), reference.sample(joint + 1e-9)
        assert math.remainder(after.theta_rad - before.theta_rad, math.tau) == pytest.approx(
            0.0, abs=1e-6
        )
        assert (after.x_m, after.y_m, after.v_m_s, after.w_rad_s, after.dv_m_s2) == pytest.approx(
            (before.x_m, before.y_m, before.v_m_s, before.w_rad_s, before.dv_m_s2), abs=1e-6
        )


def test_figure_eight_crosses_its_centre_twice_per_lap_on_both_diagonals() -> None:
    reference = FigureEightReference(center_x_m=0.2, center_y_m=-0.1)
    first, second = reference.sample(0.0), reference.sample(math.pi / 0.25)
    a, b, f = 0.3, 0.15, 0.25
    assert (first.x_m, first.y_m) == pytest.approx((0.2, -0.1))
    assert (second.x_m, second.y_m) == pytest.approx((0.2, -0.1))
    assert first.theta_rad == pytest.approx(math.atan2(2 * b, a))
    assert second.theta_rad == pytest.approx(math.atan2(2 * b, -a))
    assert first.v_m_s == pytest.approx(f * math.hypot(a, 2 * b))
    # The crossing is an inflection: no turning there, but the turning rate changes.
    assert first.w_rad_s == pytest.approx(0.0, abs=1e-15)
    assert first.dw_rad_s2 != 0.0
