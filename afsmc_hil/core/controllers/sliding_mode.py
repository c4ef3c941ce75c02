"""The sliding-mode law on the look-ahead point, shared by the AFSMC and the SMC.

Pure computation, no I/O, no clock, no globals (control.md 4.1-4.3). The controlled point is
P = A + b (cos theta, sin theta), whose acceleration is exactly J(theta) (v', w') + h with
det J = b, so any desired acceleration of P maps back to body accelerations (departure 4 of
control.md). Per world axis i in {X, Y}: e = P - P_r, s = e' + K e, and the desired
acceleration is

    a_i = P_r,i'' - K e_i' - P s_i - (D_i + E |e_i|) sgn(s_i).

Subclasses choose the switching gain D_i: fixed for the SMC, fuzzy-scheduled for the AFSMC.
Both axes share one set of gains: X and Y are arbitrary world directions, and unequal gains
would make the tracking depend on how the path happens to be oriented.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

from afsmc_hil.config.schema import check_params, param
from afsmc_hil.core.controllers.base import Controller, ControlOutput, TorqueMap
from afsmc_hil.core.controllers.terms import surfaces
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.core.robot import RobotParams, RobotState

# Hot paths build named tuples with tuple.__new__: it skips the Python-level constructor of
# typing.NamedTuple and costs a third as much, which matters at every control step.
_new = tuple.__new__


@dataclass(frozen=True)
class SlidingModeGains:
    """Gains of the AFSMC and of the SMC; the SMC's fixed gain is D_min + K_f (control.md 4.4)."""

    look_ahead_m: float = param(
        0.02, "m", "b: distance of the controlled point P ahead of the axle", gt=0
    )
    surface_gain_per_s: float = param(
        6.0, "1/s", "K: slope of the sliding surfaces s = e' + K e", gt=0
    )
    reaching_gain_per_s: float = param(8.0, "1/s", "P: proportional reaching term -P s", ge=0)
    error_switching_gain_per_s2: float = param(
        0.0, "1/s^2", "E: switching gain that grows with the error, -E |e| sgn(s)", ge=0
    )
    min_switching_gain_m_s2: float = param(
        0.04,
        "m/s^2",
        "D_min: floor of the switching gain; keep it above the matched disturbance bound",
        ge=0,
    )
    fuzzy_gain_m_s2: float = param(
        0.5, "m/s^2", "K_f: the part of the switching gain that the fuzzy system schedules", ge=0
    )
    error_scale_m: float = param(
        0.05, "m", "G_e: the error at which the fuzzy input reaches its clamp", gt=0
    )
    error_rate_scale_m_s: float = param(
        0.02, "m/s", "G_de: the error rate at which the fuzzy input reaches its clamp", gt=0
    )

    def __post_init__(self) -> None:
        check_params(self)


class SlidingModeInternals(NamedTuple):
    """What the sliding-mode law computed in one step, per world axis X and Y: the names of
    `ControlOutput.internals` (`SlidingModeInternals(*out.internals)` puts them on)."""

    e_x_m: float
    e_y_m: float
    de_x_m_s: float
    de_y_m_s: float
    s_x_m_s: float
    s_y_m_s: float
    switching_gain_x_m_s2: float
    switching_gain_y_m_s2: float
    fuzzy_x: float
    fuzzy_y: float


class SlidingModeController(Controller):
    """World-frame sliding surfaces on the look-ahead point, computed torque, torque limits."""

    internal_names = SlidingModeInternals._fields

    def __init__(self, robot: RobotParams, gains: SlidingModeGains) -> None:
        self.robot = robot
        self.gains = gains
        self._torque = TorqueMap(robot)
        self._b = gains.look_ahead_m
        self._k = gains.surface_gain_per_s
        self._p = gains.reaching_gain_per_s
        self._e = gains.error_switching_gain_per_s2

    @abstractmethod
    def switching_gains(
        self, e_x: float, de_x: float, e_y: float, de_y: float
    ) -> tuple[float, float, float, float]:
        """(D_X, D_Y, u_f,X, u_f,Y) for both axes' errors and error rates.

        u_f is the fuzzy system's output, 1 when the gain is not scheduled. Both axes in one
        call: this runs once per control step.
        """

    def _control(self, state: RobotState, reference: ReferenceSample) -> ControlOutput:
        v, w = state[3], state[4]
        b, k, p, gain_e = self._b, self._k, self._p, self._e

        c, s, h_x, h_y, dd_ref_x, dd_ref_y, e_x, e_y, de_x, de_y, s_x, s_y = surfaces(
            b, k, state, reference
        )

        gain_x, gain_y, fuzzy_x, fuzzy_y = self.switching_gains(e_x, de_x, e_y, de_y)
        # sgn(s) written out as `controller.sign` is (sgn(0) = 0): two calls fewer per step.
        sgn_x = 1.0 if s_x > 0.0 else (-1.0 if s_x < 0.0 else 0.0)
        sgn_y = 1.0 if s_y > 0.0 else (-1.0 if s_y < 0.0 else 0.0)
        a_x = dd_ref_x - k * de_x - p * s_x - (gain_x + gain_e * abs(e_x)) * sgn_x
        a_y = dd_ref_y - k * de_y - p * s_y - (gain_y + gain_e * abs(e_y)) * sgn_y

        # (v*', w*') = J^-1 (a - h), J^-1 = [[c, s], [-s/b, c/b]].
        q_x, q_y = a_x - h_x, a_y - h_y
        dv = c * q_x + s * q_y
        dw = (c * q_y - s * q_x) / b
        tau_right, tau_left, saturated = self._torque.torques(dv, dw, v, w)
        internals = (e_x, e_y, de_x, de_y, s_x, s_y, gain_x, gain_y, fuzzy_x, fuzzy_y)
        return _new(ControlOutput, (tau_right, tau_left, saturated, internals))
