"""Reference trajectories: pose, velocities and accelerations of the axle point A at time t.

Pure computation, no I/O, no clock, no globals, except that `REFERENCES` also holds the
references other distributions install (`afsmc_hil.plugins`: reading their metadata and
importing them is done there, on first use). Every reference is analytic (control.md 3): the
velocities and accelerations are derivatives worked out by hand, never numerical differences,
because the controllers feed them forward. Each reference is a frozen dataclass whose fields are
its scenario parameters; `REFERENCES` maps the scenario's `reference.type` to the class.

Headings of the circle and the line grow continuously; those of curves computed from a velocity
vector (figure-eight, waypoints) are in (-pi, pi]. Consumers compare headings modulo 2 pi.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

from afsmc_hil.config.schema import check_params, param, required
from afsmc_hil.errors import ConfigError
from afsmc_hil.plugins import REFERENCE_GROUP, PluginRegistry, parameter_class_problem

# Hot paths build named tuples with tuple.__new__: it skips the Python-level constructor of
# typing.NamedTuple and costs a third as much, which matters at every control step.
_new = tuple.__new__
_cos, _sin = math.cos, math.sin


class ReferenceSample(NamedTuple):
    """The reference state at one instant: pose of A, body velocities and their derivatives."""

    x_m: float
    y_m: float
    theta_rad: float
    v_m_s: float
    w_rad_s: float
    dv_m_s2: float
    dw_rad_s2: float


class Reference(ABC):
    """A trajectory of the axle point A, sampled at any time (also before 0 and after the end)."""

    name: ClassVar[str]

    @abstractmethod
    def sample(self, t_s: float) -> ReferenceSample:
        """The reference at time `t_s` after the start of the run."""


@dataclass(frozen=True)
class CircleReference(Reference):
    """A circle at constant speed; the defaults are the paper circle of control.md 3."""

    name: ClassVar[str] = "circle"

    center_x_m: float = param(0.0, "m", "x of the circle's centre")
    center_y_m: float = param(0.0, "m", "y of the circle's centre")
    radius_m: float = param(0.15, "m", "radius of the circle", gt=0)
    angular_speed_rad_s: float = param(
        0.5, "rad/s", "turning rate w_r; positive runs counter-clockwise, must not be 0"
    )
    start_angle_rad: float = param(
        0.0, "rad", "polar angle of the reference point about the centre at t = 0"
    )

    # Worked out once from the fields: the heading's lead over the polar angle, and v_r.
    _quarter_rad: float = field(init=False, repr=False, compare=False)
    _speed_m_s: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_params(self)
        w = self.angular_speed_rad_s
        if w == 0.0:
            raise ConfigError("CircleReference.angular_speed_rad_s: expected a non-zero number")
        # The tangent of a counter-clockwise circle points a quarter turn ahead of the radius.
        object.__setattr__(self, "_quarter_rad", math.pi / 2.0 if w > 0.0 else -math.pi / 2.0)
        object.__setattr__(self, "_speed_m_s", self.radius_m * abs(w))

    def sample(self, t_s: float) -> ReferenceSample:
        w = self.angular_speed_rad_s
        angle = self.start_angle_rad + w * t_s
        r = self.radius_m
        return _new(
            ReferenceSample,
            (
                self.center_x_m + r * _cos(angle),
                self.center_y_m + r * _sin(angle),
                angle + self._quarter_rad,
                self._speed_m_s,
                w,
                0.0,
                0.0,
            ),
        )


@dataclass(frozen=True)
class LineReference(Reference):
    """A straight line at constant speed."""

    name: ClassVar[str] = "line"

    start_x_m: float = param(0.0, "m", "x of the reference point at t = 0")
    start_y_m: float = param(0.0, "m", "y of the reference point at t = 0")
    heading_rad: float = param(0.0, "rad", "direction of travel")
    speed_m_s: float = param(0.1, "m/s", "forward speed v_r", gt=0)

    def __post_init__(self) -> None:
        check_params(self)

    def sample(self, t_s: float) -> ReferenceSample:
        travel = self.speed_m_s * t_s
        return ReferenceSample(
            self.start_x_m + travel * math.cos(self.heading_rad),
            self.start_y_m + travel * math.sin(self.heading_rad),
            self.heading_rad,
            self.speed_m_s,
            0.0,
            0.0,
            0.0,
        )


@dataclass(frozen=True)
class FigureEightReference(Reference):
    """A figure-eight (lemniscate of Gerono): x = a sin(W t), y = b sin(2 W t) about a centre.

    The speed never drops to zero (where cos(W t) = 0, cos(2 W t) = -1), so the heading is
    defined everywhere. At t = 0 the reference crosses the centre heading up and to the right.
    """

    name: ClassVar[str] = "figure-eight"

    center_x_m: float = param(0.0, "m", "x of the crossing point")
    center_y_m: float = param(0.0, "m", "y of the crossing point")
    half_width_m: float = param(0.3, "m", "half the extent a along x", gt=0)
    half_height_m: float = param(0.15, "m", "half the extent b along y", gt=0)
    angular_frequency_rad_s: float = param(
        0.25, "rad/s", "W: one full figure takes 2 pi / W seconds", gt=0
    )

    def __post_init__(self) -> None:
        check_params(self)

    def sample(self, t_s: float) -> ReferenceSample:
        a, b, f = self.half_width_m, self.half_height_m, self.angular_frequency_rad_s
        s1, c1 = math.sin(f * t_s), math.cos(f * t_s)
        s2, c2 = math.sin(2.0 * f * t_s), math.cos(2.0 * f * t_s)
        return curve_sample(
            self.center_x_m + a * s1,
            self.center_y_m + b * s2,
            a * f * c1,
            2.0 * b * f * c2,
            -a * f * f * s1,
            -4.0 * b * f * f * s2,
            -a * f**3 * c1,
            -8.0 * b * f**3 * c2,
        )


_MIN_CHORD_M = 1e-6
"""Consecutive waypoints closer than this (1 um, below any wheel odometry's resolution) are
taken for one point."""


@dataclass(frozen=True)
class WaypointReference(Reference):
    """A C2 cubic spline in time through waypoints, reaching waypoint k at the time it takes
    to cover the straight-line distance to it at `speed_m_s`.

    An open path uses the natural end conditions (zero curvature at both ends), so it continues
    before the first and after the last waypoint as a straight line along the end tangent at the
    end speed, still C2. A closed path is a periodic spline that repeats forever. A spline that
    slows below a tenth of `speed_m_s` is rejected: its heading would be ill-defined there.
    """

    name: ClassVar[str] = "waypoints"

    waypoints_m: tuple[tuple[float, float], ...] = required(
        "m", "the [x, y] points the path passes through, in order (at least 2, 3 if closed)"
    )
    speed_m_s: float = param(0.1, "m/s", "nominal speed: sets the time of each waypoint", gt=0)
    closed: bool = param(False, "", "true: join the last waypoint back to the first, repeat")

    _knots_s: tuple[float, ...] = field(init=False, repr=False, compare=False)
    # Per segment: (a, b, c, d) of x and of y, position = a + b u + c u^2 + d u^3, u = t - t_k.
    _coeffs: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_params(self)
        points = [tuple(map(float, p)) for p in self.waypoints_m]
        if self.closed and points and points[0] != points[-1]:
            points.append(points[0])
        minimum = 4 if self.closed else 2
        if len(points) < minimum:
            raise ConfigError(
                "WaypointReference.waypoints_m: expected at least "
                f"{minimum - 1 if self.closed else minimum} distinct points"
            )
        xy = np.array(points, dtype=float)
        chords_m = np.hypot(*np.diff(xy, axis=0).T)
        if np.any(chords_m < _MIN_CHORD_M):
            # Closer than that, a segment's spline coefficients (which go as 1 / chord^3)
            # overflow: 1.5e-184 m apart gave an infinite cubic.
            raise ConfigError(
                "WaypointReference.waypoints_m: two consecutive points coincide (closer than "
                f"{_MIN_CHORD_M * 1e6:g} um)"
            )
        knots_s = np.concatenate([[0.0], np.cumsum(chords_m / self.speed_m_s)])
        cx = _spline_coefficients(knots_s, xy[:, 0], periodic=self.closed)
        cy = _spline_coefficients(knots_s, xy[:, 1], periodic=self.closed)
        object.__setattr__(self, "_knots_s", tuple(knots_s.tolist()))
        object.__setattr__(
            self, "_coeffs", tuple(tuple(row) for row in np.hstack([cx, cy]).tolist())
        )
        self._check_speed()

    @property
    def duration_s(self) -> float:
        """Time from the first to the last waypoint (one lap when closed)."""
        return self._knots_s[-1]

    def sample(self, t_s: float) -> ReferenceSample:
        knots = self._knots_s
        if self.closed:
            t_s = math.fmod(t_s, knots[-1])
            if t_s < 0.0:
                t_s += knots[-1]
        if t_s < 0.0:
            return self._extend(0, t_s)
        if t_s > knots[-1]:
            return self._extend(len(knots) - 2, t_s)
        k = min(bisect.bisect_right(knots, t_s) - 1, len(knots) - 2)
        ax, bx, cx, dx, ay, by, cy, dy = self._coeffs[k]
        u = t_s - knots[k]
        return curve_sample(
            ax + u * (bx + u * (cx + u * dx)),
            ay + u * (by + u * (cy + u * dy)),
            bx + u * (2.0 * cx + 3.0 * u * dx),
            by + u * (2.0 * cy + 3.0 * u * dy),
            2.0 * cx + 6.0 * u * dx,
            2.0 * cy + 6.0 * u * dy,
            6.0 * dx,
            6.0 * dy,
        )

    def _extend(self, segment: int, t_s: float) -> ReferenceSample:
        """The straight continuation beyond an end of an open path."""
        end = 0.0 if segment == 0 else self._knots_s[-1] - self._knots_s[-2]
        ax, bx, cx, dx, ay, by, cy, dy = self._coeffs[segment]
        x = ax + end * (bx + end * (cx + end * dx))
        y = ay + end * (by + end * (cy + end * dy))
        vx = bx + end * (2.0 * cx + 3.0 * end * dx)
        vy = by + end * (2.0 * cy + 3.0 * end * dy)
        beyond = t_s - (0.0 if segment == 0 else self._knots_s[-1])
        return curve_sample(x + vx * beyond, y + vy * beyond, vx, vy, 0.0, 0.0, 0.0, 0.0)

    def _check_speed(self) -> None:
        knots = self._knots_s
        for k in range(len(knots) - 1):
            u, speed = _slowest(self._coeffs[k], knots[k + 1] - knots[k])
            t = knots[k] + u
            if speed < 0.1 * self.speed_m_s:
                raise ConfigError(
                    "WaypointReference.waypoints_m: the path nearly stops at "
                    f"t = {t:.2f} s (speed {speed:.3g} m/s); space the points more evenly"
                )


def _slowest(coeffs: tuple[float, ...], length: float) -> tuple[float, float]:
    """Where in [0, length] one spline segment is slowest (u from its start), and that speed.

    The squared speed is a quartic in u; its stationary points are the real roots of the cubic
    r' . r'' = 0, so the minimum is at one of them or at an end of the segment. Complex roots
    are tried at their real part as well: rounding may split a double root into a complex pair,
    and one more point of the segment cannot raise the minimum.
    """
    _, bx, cx, dx, _, by, cy, dy = coeffs
    cubic = [
        18.0 * (dx * dx + dy * dy),
        18.0 * (cx * dx + cy * dy),
        6.0 * (bx * dx + by * dy) + 4.0 * (cx * cx + cy * cy),
        2.0 * (bx * cx + by * cy),
    ]
    candidates = [0.0, length]
    if any(cubic):
        candidates += [float(root.real) for root in np.roots(cubic) if 0.0 < root.real < length]

    def speed_sq(u: float) -> float:
        vx = bx + u * (2.0 * cx + 3.0 * u * dx)
        vy = by + u * (2.0 * cy + 3.0 * u * dy)
        return vx * vx + vy * vy

    slowest = min(candidates, key=speed_sq)
    return slowest, math.sqrt(speed_sq(slowest))


def curve_sample(
    x: float,
    y: float,
    dx: float,
    dy: float,
    ddx: float,
    ddy: float,
    dddx: float,
    dddy: float,
) -> ReferenceSample:
    """The reference of a robot following a plane curve given by its time derivatives.

    v = |r'|, theta = atan2(y', x'), w = (x' y'' - y' x'') / v^2, v' = (r' . r'') / v, and
    w' = (x' y''' - y' x''') / v^2 - 2 w v' / v. Needs v > 0.
    """
    speed_sq = dx * dx + dy * dy
    speed = math.sqrt(speed_sq)
    cross = dx * ddy - dy * ddx
    w = cross / speed_sq
    dv = (dx * ddx + dy * ddy) / speed
    dw = (dx * dddy - dy * dddx) / speed_sq - 2.0 * w * dv / speed
    return _new(ReferenceSample, (x, y, math.atan2(dy, dx), speed, w, dv, dw))


def _spline_coefficients(knots_s: np.ndarray, values: np.ndarray, *, periodic: bool) -> np.ndarray:
    """Per-segment (a, b, c, d) of the natural or periodic cubic spline through the values."""
    n = len(knots_s) - 1
    h = np.diff(knots_s)
    slopes = np.diff(values) / h
    m = np.zeros(n + 1)
    if periodic:
        # Unknowns M_0..M_{n-1}, M_n = M_0; equation i couples M_{i-1}, M_i, M_{i+1} cyclically.
        a = np.zeros((n, n))
        rhs = np.zeros(n)
        for i in range(n):
            h_before, h_after = h[i - 1], h[i]
            a[i, (i - 1) % n] += h_before
            a[i, i] += 2.0 * (h_before + h_after)
            a[i, (i + 1) % n] += h_after
            rhs[i] = 6.0 * (slopes[i] - slopes[i - 1])
        m[:n] = np.linalg.solve(a, rhs)
        m[n] = m[0]
    elif n > 1:
        a = np.zeros((n - 1, n - 1))
        rhs = np.zeros(n - 1)
        for i in range(1, n):
            row = i - 1
            if row > 0:
                a[row, row - 1] = h[i - 1]
            a[row, row] = 2.0 * (h[i - 1] + h[i])
            if row < n - 2:
                a[row, row + 1] = h[i]
            rhs[row] = 6.0 * (slopes[i] - slopes[i - 1])
        m[1:n] = np.linalg.solve(a, rhs)
    c0 = values[:-1]
    c1 = slopes - h * (2.0 * m[:-1] + m[1:]) / 6.0
    c2 = m[:-1] / 2.0
    c3 = (m[1:] - m[:-1]) / (6.0 * h)
    return np.column_stack([c0, c1, c2, c3])


def _plugin_problem(cls: type[Any]) -> str | None:
    """A plugin reference is read from its `[reference]` table as the built-ins are."""
    problem = parameter_class_problem(cls)
    return None if problem is None else f"its parameters cannot be read from [reference]: {problem}"


REFERENCES: PluginRegistry[Reference] = PluginRegistry(
    REFERENCE_GROUP,
    {
        cls.name: cls
        for cls in (CircleReference, LineReference, FigureEightReference, WaypointReference)
    },
    Reference,
    what="reference",
    check=_plugin_problem,
)
"""The reference classes by the name a scenario's `reference.type` uses: the built-ins, then
those of installed plugins."""
