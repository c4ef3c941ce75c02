"""A proportional tracking controller: every term of the law is a gain times an error.

Pure computation, no I/O, no clock, no globals. On the robot-frame errors
x_e = c dx + s dy, y_e = -s dx + c dy and theta_e = wrap(theta_r - theta) it commands

    v_c = v_r cos(theta_e) + K_x x_e,   w_c = w_r + K_y v_r y_e + K_t sin(theta_e),

and reaches them with body accelerations v' = v_r' + K_v (v_c - v), w' = w_r' + K_v (w_c - w),
which the robot model turns into wheel torques. Simpler than the built-in Kanayama baseline (no
derivative of the commanded velocities): an example of a plugin, not a better controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from afsmc_hil.config.schema import check_params, param
from afsmc_hil.core.controllers.base import Controller, ControlOutput, TorqueMap
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.core.robot import RobotParams, RobotState

if TYPE_CHECKING:
    from afsmc_hil.core.controllers import ControllerConfig


@dataclass(frozen=True)
class ProportionalGains:
    """The gains a scenario gives in `[controller.proportional]`."""

    k_x_per_s: float = param(5.0, "1/s", "K_x: forward speed per metre of along-track error", ge=0)
    k_y_per_m2: float = param(
        100.0, "1/m^2", "K_y: turning per metre of cross-track error, times v_r", ge=0
    )
    k_theta_per_s: float = param(5.0, "1/s", "K_t: turning per unit sin(heading error)", ge=0)
    k_velocity_per_s: float = param(
        20.0, "1/s", "K_v: how fast the commanded velocities are reached", gt=0
    )

    def __post_init__(self) -> None:
        check_params(self)


class ProportionalInternals(NamedTuple):
    """Robot-frame errors and the commanded velocities of one step."""

    x_e_m: float
    y_e_m: float
    theta_e_rad: float
    v_c_m_s: float
    w_c_rad_s: float


class ProportionalController(Controller):
    """Proportional tracking of the axle point A, through the robot model's torque map."""

    name = "proportional"
    internal_names = ProportionalInternals._fields
    gains_class = ProportionalGains

    def __init__(self, robot: RobotParams, gains: ProportionalGains) -> None:
        self.gains = gains
        self._torque = TorqueMap(robot)

    @classmethod
    def from_config(cls, robot: RobotParams, config: ControllerConfig) -> ProportionalController:
        return cls(robot, config.gains_for(cls.name, ProportionalGains))

    def _control(self, state: RobotState, reference: ReferenceSample) -> ControlOutput:
        g = self.gains
        c, s = math.cos(state.theta_rad), math.sin(state.theta_rad)
        dx, dy = reference.x_m - state.x_m, reference.y_m - state.y_m
        x_e = c * dx + s * dy
        y_e = -s * dx + c * dy
        theta_e = math.remainder(reference.theta_rad - state.theta_rad, math.tau)
        v_r, w_r = reference.v_m_s, reference.w_rad_s

        v_c = v_r * math.cos(theta_e) + g.k_x_per_s * x_e
        w_c = w_r + g.k_y_per_m2 * v_r * y_e + g.k_theta_per_s * math.sin(theta_e)
        dv = reference.dv_m_s2 + g.k_velocity_per_s * (v_c - state.v_m_s)
        dw = reference.dw_rad_s2 + g.k_velocity_per_s * (w_c - state.w_rad_s)
        right, left, saturated = self._torque.torques(dv, dw, state.v_m_s, state.w_rad_s)
        internals = ProportionalInternals(x_e, y_e, theta_e, v_c, w_c)
        return ControlOutput(right, left, saturated, internals)
