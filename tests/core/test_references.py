"""References are analytic: their velocities and accelerations are the derivatives of the pose."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from afsmc_hil.core.references import (
    REFERENCES,
    CircleReference,
    FigureEightReference,
    LineReference,
    Reference,
    WaypointReference,
)
from afsmc_hil.errors import ConfigError

SQUARE = ((0.0, 0.0), (0.5, 0.0), (0.5, 0.5), (0.0, 0.5))
CASES: dict[str, Reference] = {
    "paper circle": CircleReference(),
    "clockwise circle": CircleReference(
        center_x_m=1.0, radius_m=0.4, angular_speed_rad_s=-0.3, start_angle_rad=2.0
    ),
    "line": LineReference(start_x_m=1.0, heading_rad=2.5, speed_m_s=0.2),
    "figure-eight": FigureEightReference(center_x_m=0.3, half_width_m=0.5, half_height_m=0.2),
    "open waypoints": WaypointReference(waypoints_m=((0, 0), (0.4, 0.1), (0.8, -0.2), (1.2, 0))),
    "closed waypoints": WaypointReference(waypoints_m=SQUARE, speed_m_s=0.15, closed=True),
}
TIMES = [-1.0, 0.37, 2.9, 7.77, 15.3, 40.1]


def wrap(angle: float) -> float:
    return math.remainder(angle, math.tau)


def test_registry_names_every_reference() -> None:
    assert set(REFERENCES) == {"circle", "line", "figure-eight", "waypoints"}
    for name, cls in REFERENCES.items():
        assert cls.name == name


@pytest.mark.parametrize("reference", CASES.values(), ids=CASES.keys())
@pytest.mark.parametrize("t_s", TIMES)
def test_velocities_and_accelerations_are_the_derivatives_of_the_pose(
    reference: Reference, t_s: float
) -> None:
    h = 1e-5
    before, now, after = (reference.sample(t_s + k * h) for k in (-1, 0, 1))
    x_rate = (after.x_m - before.x_m) / (2 * h)
    y_rate = (after.y_m - before.y_m) / (2 * h)
    assert math.hypot(x_rate, y_rate) == pytest.approx(now.v_m_s, rel=1e-6)
    # The reference moves forward along its heading.
    assert x_rate == pytest.approx(now.v_m_s * math.cos(now.theta_rad), abs=1e-6)
    assert y_rate == pytest.approx(now.v_m_s * math.sin(now.theta_rad), abs=1e-6)
    assert wrap(after.theta_rad - before.theta_rad) / (2 * h) == pytest.approx(
        now.w_rad_s, rel=1e-5, abs=1e-8
    )
    assert (after.v_m_s - before.v_m_s) / (2 * h) == pytest.approx(now.dv_m_s2, rel=1e-4, abs=1e-7)
    assert (after.w_rad_s - before.w_rad_s) / (2 * h) == pytest.approx(
        now.dw_rad_s2, rel=1e-4, abs=1e-6
    )


def test_paper_circle_starts_at_its_contract_point() -> None:
    sample = CircleReference().sample(0.0)
    assert sample == pytest.approx((0.15, 0.0, math.pi / 2, 0.075, 0.5, 0.0, 0.0))


def test_waypoint_path_passes_through_its_waypoints() -> None:
    points = ((0.0, 0.0), (0.4, 0.1), (0.8, -0.2), (1.2, 0.0))
    reference = WaypointReference(waypoints_m=points, speed_m_s=0.1)
    elapsed = 0.0
    for k, point in enumerate(points):
        if k:
            elapsed += math.dist(points[k - 1], point) / 0.1
        assert reference.sample(elapsed)[:2] == pytest.approx(point, abs=1e-12)
    assert reference.duration_s == pytest.approx(elapsed)


def test_open_waypoint_path_continues_straight_beyond_its_ends() -> None:
    reference = WaypointReference(waypoints_m=((0.0, 0.0), (0.4, 0.1), (0.8, -0.2)))
    end = reference.sample(reference.duration_s)
    later = reference.sample(reference.duration_s + 3.0)
    assert later.w_rad_s == 0.0 and later.dv_m_s2 == 0.0
    assert later.theta_rad == pytest.approx(end.theta_rad)
    assert later.x_m == pytest.approx(end.x_m + 3.0 * end.v_m_s * math.cos(end.theta_rad))


def test_closed_waypoint_path_repeats() -> None:
    reference = CASES["closed waypoints"]
    assert isinstance(reference, WaypointReference)
    lap = reference.duration_s
    assert reference.sample(1.3 + 2 * lap) == pytest.approx(reference.sample(1.3), abs=1e-9)
    assert reference.sample(0.0)[:2] == pytest.approx(SQUARE[0], abs=1e-12)


def test_waypoints_that_make_the_path_stop_are_rejected() -> None:
    with pytest.raises(ConfigError, match="nearly stops"):
        WaypointReference(waypoints_m=((0, 0), (1, 0), (1.001, 0.0), (0, 0.02)))


def test_a_path_that_nearly_stops_between_its_waypoints_is_rejected() -> None:
    # This spline slows to 0.5 mm/s (and turns at 235 rad/s) near t = 6.70 s, between two of
    # the instants a coarse scan of each segment would look at.
    points = ((0.58, 0.53), (0.38, 0.53), (0.48, 1.0), (0.4, 0.57), (0.6, 0.61), (0.08, 0.57))
    with pytest.raises(ConfigError, match=r"nearly stops at t = 6\.70 s \(speed 0\.00049"):
        WaypointReference(waypoints_m=points)


def test_a_path_that_turns_back_on_itself_is_rejected_not_a_crash() -> None:
    # Out to (1, 1) and straight back: the spline stops dead at the turning point.
    with pytest.raises(ConfigError, match=r"nearly stops at t = 14\.14 s \(speed 0 m/s\)"):
        WaypointReference(waypoints_m=((0, 0), (1, 1), (0, 0)))


@given(points=st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=2, max_size=6))
@example(points=[(0.0, 0.0), (0.0, 1.0), (1.5e-184, 1.0)])  # the spline overflowed
def test_an_accepted_waypoint_path_never_slows_below_a_tenth_of_its_speed(
    points: list[tuple[float, float]],
) -> None:
    try:
        reference = WaypointReference(waypoints_m=tuple(points), speed_m_s=0.1)
    except ConfigError:
        return
    for t in np.linspace(0.0, reference.duration_s, 2001):
        assert reference.sample(float(t)).v_m_s >= 0.1 * 0.1 * (1 - 1e-9)


@pytest.mark.parametrize("closed", [False, True])
def test_an_empty_waypoint_list_is_rejected(closed: bool) -> None:
    with pytest.raises(ConfigError, match="waypoints_m: expected at least"):
        WaypointReference(waypoints_m=(), closed=closed)


def test_coincident_waypoints_are_rejected() -> None:
    with pytest.raises(ConfigError, match="coincide"):
        WaypointReference(waypoints_m=((0, 0), (0, 0), (1, 0)))


def test_a_circle_must_turn() -> None:
    with pytest.raises(ConfigError, match="non-zero"):
        CircleReference(angular_speed_rad_s=0.0)
