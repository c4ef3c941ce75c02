"""The emulated robot: rigid-body dynamics of control.md section 2, integrated with RK4.

Pure computation, no I/O, no clock, no globals. `Plant.step(dt_s, tau_right_nm, tau_left_nm)`
holds both torques over `dt_s` and integrates

    x' = v cos(theta),  y' = v sin(theta),  theta' = w,
    M_v v' - m_c d w^2 + F_d = (tau_R + tau_L) / R,
    M_w w' + m_c d w v + T_d = (L / R) (tau_R - tau_L),

with classic RK4 at a fixed internal step (`internal_step_s`, at most 1 ms) whatever the control
rate: `dt_s` is split into equal steps no longer than that. The drivers limit the torque they
apply to their own `torque_limit_nm`. The wheel angles follow from the travelled distance and
the heading, phi_R = (s + L theta) / R and phi_L = (s - L theta) / R, which is exact because both
are linear in the integrated (v, w). The plant has its own parameters, so the controller's model
may differ from the robot it drives. The arithmetic is written out on plain floats (the position
as one complex number x + i y) because it runs 1000 times per simulated second.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from afsmc_hil.config.emulation import Disturbance, DisturbanceProfile, NoiseParams, PlantParams
from sim_device.sensors import (
    WHEEL_SPEED_RAW_LIMIT,
    WHEEL_SPEED_RESOLUTION_RAD_S,
    EncoderReading,
)

_INT32_MIN = -(1 << 31)
_INT32_MAX = (1 << 31) - 1
_HALF = 1 << 31
_INF = math.inf
_SPEED_RAW_LIMIT = float(WHEEL_SPEED_RAW_LIMIT)
_ROUNDING = 1.5 * 2.0**52
_TWO = complex(2.0, 0.0)
_MASK = (1 << 32) - 1
_TAU = math.tau
_floor = math.floor
# tuple.__new__ skips the Python-level NamedTuple constructor, a third of the cost.
_new_tuple = tuple.__new__

_Terms = tuple[float, tuple[tuple[float, float, float], ...]]
_Substeps = tuple[float, int, float, float, float, complex]


class PlantState(NamedTuple):
    """True pose of the axle midpoint A and body velocities."""

    x_m: float
    y_m: float
    theta_rad: float
    v_m_s: float
    w_rad_s: float


class Plant:
    """The robot's physics, its two drivers' torque limits and their encoder readings."""

    def __init__(
        self,
        params: PlantParams,
        *,
        x_m: float = 0.0,
        y_m: float = 0.0,
        theta_rad: float = 0.0,
        v_m_s: float = 0.0,
        w_rad_s: float = 0.0,
        disturbance: Disturbance | None = None,
        noise: NoiseParams | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.params = params
        self.disturbance = disturbance if disturbance is not None else Disturbance()
        self.noise = noise if noise is not None else NoiseParams()
        noisy = self.noise.encoder_counts > 0 or self.noise.wheel_speed_rad_s > 0
        if rng is None and noisy:
            raise ValueError("Plant: noise needs a seeded numpy Generator (rng=...)")
        # Few attributes on purpose: CPython 3.11 keeps up to 29 of them inline in the object,
        # and reads each one faster than from a dictionary, which it falls back to beyond that.
        # The generator that draws the noise; None without noise.
        self._noise_rng = rng if noisy else None
        m_v = params.translational_inertia_kg
        m_w = params.rotational_inertia_kg_m2
        coupling = params.chassis_mass_kg * params.com_offset_m
        self._drive_per_nm = 1.0 / (params.wheel_radius_m * m_v)
        self._turn_per_nm = params.half_axle_m / (params.wheel_radius_m * m_w)
        self._kappa = coupling / m_v
        self._mu = coupling / m_w
        self._inv_m_v = 1.0 / m_v
        self._inv_m_w = 1.0 / m_w
        self._xy = complex(x_m, y_m)
        self._theta = theta_rad
        self._theta_start = theta_rad
        self._travel = 0.0
        self._v = v_m_s
        self._w = w_rad_s
        self._t = 0.0
        # (force, torque) as plain floats.
        self._disturbance_terms = (
            _as_terms(self.disturbance.force_n),
            _as_terms(self.disturbance.torque_nm),
        )
        self._disturbed = not self.disturbance.is_zero
        self._half_axle_m = params.half_axle_m
        self._r = params.wheel_radius_m
        self._torque_limit_nm = params.torque_limit_nm
        self._sign_right = params.encoder_sign_right
        self._sign_left = params.encoder_sign_left
        # A float times an int takes Python's slow path.
        self._cpr = float(params.encoder_cpr)
        self._start = params.encoder_start_counts
        # Dividing by -R negates exactly, so a reversed encoder costs no multiplication.
        self._r_right = params.encoder_sign_right * params.wheel_radius_m
        self._r_left = params.encoder_sign_left * params.wheel_radius_m
        # The RK4 step of the last control period: (period, steps, h, h / 2, h / 6, h / 6 + 0j).
        self._substeps: _Substeps = (0.0, 1, 0.0, 0.0, 0.0, 0j)

    @property
    def time_s(self) -> float:
        """Simulated time since the start."""
        return self._t

    @property
    def state(self) -> PlantState:
        """The true pose and velocities."""
        xy = self._xy
        return PlantState(xy.real, xy.imag, self._theta, self._v, self._w)

    @property
    def pose(self) -> tuple[float, float, float]:
        """The true (x, y, theta), without building a PlantState."""
        xy = self._xy
        return xy.real, xy.imag, self._theta

    @property
    def wheel_angles_rad(self) -> tuple[float, float]:
        """(right, left) wheel angles since the start, positive forward."""
        turned_m = self._half_axle_m * (self._theta - self._theta_start)
        return (self._travel + turned_m) / self._r, (self._travel - turned_m) / self._r

    @property
    def wheel_speeds_rad_s(self) -> tuple[float, float]:
        """(right, left) true wheel angular speeds, positive forward."""
        p = self.params
        turn = p.half_axle_m * self._w
        return (self._v + turn) / p.wheel_radius_m, (self._v - turn) / p.wheel_radius_m

    def kinetic_energy_j(self) -> float:
        """M_v v^2 / 2 + M_w w^2 / 2: constant without torque and disturbance."""
        m_v, m_w = self.params.translational_inertia_kg, self.params.rotational_inertia_kg_m2
        return 0.5 * (m_v * self._v * self._v + m_w * self._w * self._w)

    def accelerations(self, tau_right_nm: float, tau_left_nm: float) -> tuple[float, float]:
        """(v', w') now, for torques held at these values (after the drivers' limits)."""
        tau_right_nm, tau_left_nm = self._limited(tau_right_nm, tau_left_nm)
        force, torque = self._disturbance_terms
        f_d = _evaluate(force, self._t) * self._inv_m_v
        t_d = _evaluate(torque, self._t) * self._inv_m_w
        v, w = self._v, self._w
        return (
            self._drive_per_nm * (tau_right_nm + tau_left_nm) + self._kappa * w * w - f_d,
            self._turn_per_nm * (tau_right_nm - tau_left_nm) - self._mu * w * v - t_d,
        )

    def read_encoders(self) -> EncoderReading:
        """What both drivers report now: counts and wheel speeds at the protocol's resolution."""
        return _new_tuple(EncoderReading, self.read_encoders_and_pose()[:4])

    def read_encoders_and_pose(self) -> tuple[int, int, float, float, float, float, float]:
        """`read_encoders()` and `pose` as one plain tuple, for a loop that needs both each step.

        (counts_right, counts_left, speed_right_rad_s, speed_left_rad_s, x_m, y_m, theta_rad).
        This is `sensors.encoder_counts` and `sensors.quantise_wheel_speed` of the wheel angles
        and speeds, written out because it runs at every control step.
        """
        half_axle, r, cpr = self._half_axle_m, self._r, self._cpr
        travel, theta, v = self._travel, self._theta, self._v
        turned_m = half_axle * (theta - self._theta_start)
        turn_m_s = half_axle * self._w
        start = self._start
        counts_right = start + self._sign_right * _floor((travel + turned_m) / r * cpr / _TAU + 0.5)
        counts_left = start + self._sign_left * _floor((travel - turned_m) / r * cpr / _TAU + 0.5)
        speed_right = (v + turn_m_s) / self._r_right
        speed_left = (v - turn_m_s) / self._r_left
        if self._noise_rng is not None:
            counts_right, counts_left, speed_right, speed_left = self._add_noise(
                counts_right, counts_left, speed_right, speed_left
            )
        # Arithmetic on counts beyond 2**30 takes Python's slow path: wrap only when needed.
        if not (
            _INT32_MIN <= counts_right <= _INT32_MAX and _INT32_MIN <= counts_left <= _INT32_MAX
        ):
            counts_right = ((counts_right + _HALF) & _MASK) - _HALF
            counts_left = ((counts_left + _HALF) & _MASK) - _HALF
        step, limit = WHEEL_SPEED_RESOLUTION_RAD_S, _SPEED_RAW_LIMIT
        raw_right = speed_right / step
        raw_left = speed_left / step
        if -limit <= raw_right <= limit and -limit <= raw_left <= limit:
            # Adding and taking away 1.5 * 2**52 rounds to the nearest integer, half to even, as
            # round() does (for any |x| < 2**51), at a third of its cost.
            raw_right = raw_right + _ROUNDING - _ROUNDING
            raw_left = raw_left + _ROUNDING - _ROUNDING
        else:
            raw_right, raw_left = _saturated_raw(raw_right), _saturated_raw(raw_left)
        xy = self._xy
        return counts_right, counts_left, raw_right * step, raw_left * step, xy.real, xy.imag, theta

    def step(self, dt_s: float, tau_right_nm: float, tau_left_nm: float) -> None:
        """Hold the torques for `dt_s` seconds and integrate the motion."""
        self._hold_each(dt_s, ((tau_right_nm, tau_left_nm),))

    def step_each(
        self, dt_s: float, taus_right_nm: Iterable[float], taus_left_nm: Iterable[float]
    ) -> None:
        """`step(dt_s, right, left)` for each pair of torques in turn, in one call.

        The same numbers bit for bit as the calls one by one, at a fraction of their cost: the
        emulator integrates a control period as substeps of its drivers' lagged torques. A
        torque that is not finite raises before the plant moves.
        """
        self._hold_each(dt_s, zip(taus_right_nm, taus_left_nm, strict=True))

    def _hold_each(self, dt_s: float, torques: Iterable[tuple[float, float]]) -> None:
        """Hold each (right, left) pair of torques for `dt_s` seconds in turn."""
        if not dt_s > 0.0:
            raise ValueError(f"Plant.step: dt_s must be > 0, got {dt_s!r}")
        period_s, steps, h, half_h, sixth_h, sixth_h_c = self._substeps
        if dt_s != period_s:
            steps = max(1, math.ceil(dt_s / self.params.internal_step_s - 1e-9))
            h = dt_s / steps
            half_h = 0.5 * h
            sixth_h = h / 6.0
            sixth_h_c = complex(sixth_h, 0.0)
            self._substeps = (dt_s, steps, h, half_h, sixth_h, sixth_h_c)
        limit = self._torque_limit_nm
        drive_per_nm, turn_per_nm = self._drive_per_nm, self._turn_per_nm
        disturbed = self._disturbed
        kappa, mu = self._kappa, self._mu
        # The position as x + i y: rect(v, theta) is v cos(theta) + i v sin(theta) in one call,
        # rounded exactly as the two products are, and complex sums add each part alone. The
        # factors are complex with a zero imaginary part, as Python would convert them, because
        # complex times complex skips the failed try of float times complex.
        rect, two = cmath.rect, _TWO
        xy, theta, travel, v, w = self._xy, self._theta, self._travel, self._v, self._w
        t_start = self._t
        for tau_right_nm, tau_left_nm in torques:
            # One chained comparison per torque on the usual way; false for NaN and infinities.
            if not (-limit <= tau_right_nm <= limit and -limit <= tau_left_nm <= limit):
                tau_right_nm, tau_left_nm = self._limited_finite(tau_right_nm, tau_left_nm)
            # Torque and disturbance enter v' and w' as the free terms of each stage: the torque
            # is held, the disturbance is sampled at the start, middle and end of each step.
            drive = drive_per_nm * (tau_right_nm + tau_left_nm)
            turn = turn_per_nm * (tau_right_nm - tau_left_nm)
            drive_start = drive_mid = drive_end = drive
            turn_start = turn_mid = turn_end = turn
            if disturbed:
                drive_end, turn_end = self._free_terms(drive, turn, t_start)
            for i in range(steps):
                if disturbed:
                    drive_start, turn_start = drive_end, turn_end
                    drive_mid, turn_mid = self._free_terms(drive, turn, t_start + (i + 0.5) * h)
                    drive_end, turn_end = self._free_terms(drive, turn, t_start + (i + 1) * h)
                # Stage 1 at the start; stages 2 and 3 at the middle; stage 4 at the end.
                a1 = drive_start + kappa * w * w
                b1 = turn_start - mu * w * v
                v2 = v + half_h * a1
                w2 = w + half_h * b1
                th2 = theta + half_h * w
                a2 = drive_mid + kappa * w2 * w2
                b2 = turn_mid - mu * w2 * v2
                v3 = v + half_h * a2
                w3 = w + half_h * b2
                th3 = theta + half_h * w2
                a3 = drive_mid + kappa * w3 * w3
                b3 = turn_mid - mu * w3 * v3
                v4 = v + h * a3
                w4 = w + h * b3
                th4 = theta + h * w3
                a4 = drive_end + kappa * w4 * w4
                b4 = turn_end - mu * w4 * v4
                xy += sixth_h_c * (
                    rect(v, theta) + two * (rect(v2, th2) + rect(v3, th3)) + rect(v4, th4)
                )
                theta += sixth_h * (w + 2.0 * (w2 + w3) + w4)
                travel += sixth_h * (v + 2.0 * (v2 + v3) + v4)
                v += sixth_h * (a1 + 2.0 * (a2 + a3) + a4)
                w += sixth_h * (b1 + 2.0 * (b2 + b3) + b4)
            t_start += dt_s
        self._xy, self._theta, self._travel, self._v, self._w = xy, theta, travel, v, w
        self._t = t_start

    def _free_terms(self, drive: float, turn: float, t_s: float) -> tuple[float, float]:
        """The torque terms of (v', w') less the disturbance at time `t_s`."""
        force, torque = self._disturbance_terms
        return (
            drive - _evaluate(force, t_s) * self._inv_m_v,
            turn - _evaluate(torque, t_s) * self._inv_m_w,
        )

    def _add_noise(
        self, counts_right: int, counts_left: int, speed_right: float, speed_left: float
    ) -> tuple[int, int, float, float]:
        rng = self._noise_rng
        assert rng is not None
        if self.noise.encoder_counts > 0:
            noise_right, noise_left = rng.normal(0.0, self.noise.encoder_counts, 2).tolist()
            counts_right += round(noise_right)
            counts_left += round(noise_left)
        if self.noise.wheel_speed_rad_s > 0:
            noise_right, noise_left = rng.normal(0.0, self.noise.wheel_speed_rad_s, 2).tolist()
            speed_right += noise_right
            speed_left += noise_left
        return counts_right, counts_left, speed_right, speed_left

    def _limited(self, tau_right_nm: float, tau_left_nm: float) -> tuple[float, float]:
        limit = self._torque_limit_nm
        return (
            -limit if tau_right_nm < -limit else (limit if tau_right_nm > limit else tau_right_nm),
            -limit if tau_left_nm < -limit else (limit if tau_left_nm > limit else tau_left_nm),
        )

    def _limited_finite(self, tau_right_nm: float, tau_left_nm: float) -> tuple[float, float]:
        # Chained comparisons are false for NaN as well as for infinities.
        if not (-_INF < tau_right_nm < _INF and -_INF < tau_left_nm < _INF):
            raise ValueError(
                f"Plant.step: torques must be finite, got {tau_right_nm!r}, {tau_left_nm!r}"
            )
        return self._limited(tau_right_nm, tau_left_nm)


def _as_terms(profile: DisturbanceProfile) -> _Terms:
    """A profile as plain floats: (constant, ((amplitude, frequency, phase), ...))."""
    return profile.constant, tuple(
        (s.amplitude, s.frequency_rad_s, s.phase_rad) for s in profile.sines
    )


def _saturated_raw(raw: float) -> float:
    """A wheel speed in protocol steps, rounded, then saturated to the int16 range."""
    # Beyond the limit rounding cannot bring it back in: no need to round.
    if _SPEED_RAW_LIMIT < raw < _INF:
        return _SPEED_RAW_LIMIT
    if -_INF < raw < -_SPEED_RAW_LIMIT:
        return -_SPEED_RAW_LIMIT
    return float(max(-WHEEL_SPEED_RAW_LIMIT, min(WHEEL_SPEED_RAW_LIMIT, round(raw))))


def _evaluate(terms: _Terms, t_s: float) -> float:
    total, sines = terms
    for amplitude, frequency, phase in sines:
        total += amplitude * math.sin(frequency * t_s + phase)
    return total
