"""The differential-drive robot as the controller sees it: parameters, inertias, wheel kinematics.

Pure computation, no I/O, no clock, no globals. Symbols and defaults are those of control.md
section 1: two wheels of radius R on an axle of length 2L, the chassis centre of mass a distance
d ahead of the axle midpoint A. The emulated robot has its own parameter class
(`afsmc_hil.config.emulation.PlantParams`), so a scenario can give the controller a model that
differs from the robot it drives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from afsmc_hil.config.schema import check_params, param


@dataclass(frozen=True)
class RobotParams:
    """Geometry, masses, inertias, torque limit and encoders of the robot (control.md 1)."""

    wheel_radius_m: float = param(0.033, "m", "wheel radius R", gt=0)
    half_axle_m: float = param(0.08, "m", "half the axle length L (wheel to A)", gt=0)
    com_offset_m: float = param(
        0.02, "m", "distance d from A forward to the chassis centre of mass", ge=0
    )
    chassis_mass_kg: float = param(1.0, "kg", "chassis mass m_c, without wheels and motors", gt=0)
    wheel_mass_kg: float = param(0.05, "kg", "mass m_w of one wheel with its motor rotor", ge=0)
    chassis_inertia_kg_m2: float = param(
        0.01, "kg m^2", "chassis inertia I_c about the vertical axis through C", gt=0
    )
    wheel_inertia_kg_m2: float = param(
        2.7e-5, "kg m^2", "inertia I_w of one wheel about its axle", ge=0
    )
    wheel_diameter_inertia_kg_m2: float = param(
        1.4e-5, "kg m^2", "inertia I_m of one wheel about a diameter", ge=0
    )
    torque_limit_nm: float = param(0.5, "N m", "torque limit tau_max of one wheel", gt=0)
    encoder_cpr: int = param(4096, "counts", "encoder counts per wheel revolution", gt=0)
    encoder_sign_right: int = param(
        1, "", "+1 if the right encoder counts up when the wheel drives forward", choices=(1, -1)
    )
    encoder_sign_left: int = param(
        1, "", "+1 if the left encoder counts up when the wheel drives forward", choices=(1, -1)
    )

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def mass_kg(self) -> float:
        """Total mass m = m_c + 2 m_w."""
        return self.chassis_mass_kg + 2.0 * self.wheel_mass_kg

    @property
    def inertia_kg_m2(self) -> float:
        """Inertia about the vertical axis through A: I = I_c + m_c d^2 + 2 m_w L^2 + 2 I_m."""
        return (
            self.chassis_inertia_kg_m2
            + self.chassis_mass_kg * self.com_offset_m**2
            + 2.0 * self.wheel_mass_kg * self.half_axle_m**2
            + 2.0 * self.wheel_diameter_inertia_kg_m2
        )

    @property
    def translational_inertia_kg(self) -> float:
        """M_v = m + 2 I_w / R^2: the mass seen by the forward speed, wheel spin included."""
        return self.mass_kg + 2.0 * self.wheel_inertia_kg_m2 / self.wheel_radius_m**2

    @property
    def rotational_inertia_kg_m2(self) -> float:
        """M_w = I + 2 L^2 I_w / R^2: the inertia seen by the turning rate, wheel spin included."""
        return (
            self.inertia_kg_m2
            + 2.0 * self.half_axle_m**2 * self.wheel_inertia_kg_m2 / self.wheel_radius_m**2
        )

    @property
    def travel_per_count_m(self) -> float:
        """Wheel rim travel of one encoder count."""
        return 2.0 * math.pi * self.wheel_radius_m / self.encoder_cpr

    def wheel_speeds_rad_s(self, v_m_s: float, w_rad_s: float) -> tuple[float, float]:
        """(right, left) wheel angular speeds for a body velocity (v, w)."""
        r, half_axle = self.wheel_radius_m, self.half_axle_m
        return (v_m_s + half_axle * w_rad_s) / r, (v_m_s - half_axle * w_rad_s) / r

    def body_velocity(self, right_rad_s: float, left_rad_s: float) -> tuple[float, float]:
        """(v, w) of the body for (right, left) wheel angular speeds."""
        r = self.wheel_radius_m
        return (
            r * (right_rad_s + left_rad_s) / 2.0,
            r * (right_rad_s - left_rad_s) / (2.0 * self.half_axle_m),
        )


class RobotState(NamedTuple):
    """Pose of the axle midpoint A in the world frame and the body velocities."""

    x_m: float
    y_m: float
    theta_rad: float
    v_m_s: float
    w_rad_s: float
