"""afsmc2: the paper's surfaces with a super-twisting reaching law in a boundary layer.

Pure computation, no I/O, no clock, no globals (control.md 4.7). The controlled point, the
world-frame surfaces s_i = e_i' + K e_i and the computed torque are those of the AFSMC
(control.md 4.1-4.2, 4.5); the reaching law replaces the discontinuous -D sgn(s) by

    a_i = P_r,i'' - K e_i' - P s_i - k_1 psi(s_i) + nu_i,   nu_i' = -k_2 sat(s_i / phi),

with psi(s) = |s|^(1/2) sgn(s) outside the boundary layer |s| <= phi and s / phi^(1/2) inside
it (the two meet at |s| = phi). The integral nu_i learns the matched disturbance, so the surface
is held without switching: the torque is continuous, and inside the layer the law is linear.
The integral is a state: it advances by one sample period (the run's control period) per step,
stays within +-`integral_limit_m_s2`, and stands still while a wheel is at its torque limit (no
wind-up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from afsmc_hil.config.schema import check_params, param
from afsmc_hil.core.controllers.base import Controller, ControlOutput, TorqueMap
from afsmc_hil.core.controllers.terms import surfaces
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.core.robot import RobotParams, RobotState
from afsmc_hil.errors import ConfigError

# Hot paths build named tuples with tuple.__new__: it skips the Python-level constructor of
# typing.NamedTuple and costs a third as much, which matters at every control step.
_new = tuple.__new__
_sqrt = math.sqrt

if TYPE_CHECKING:
    from afsmc_hil.core.controllers import ControllerConfig


@dataclass(frozen=True)
class Afsmc2Gains:
    """Gains of afsmc2 (control.md 4.7); the defaults are the measured choice."""

    look_ahead_m: float = param(
        0.02, "m", "b: distance of the controlled point P ahead of the axle", gt=0
    )
    surface_gain_per_s: float = param(
        6.0, "1/s", "K: slope of the sliding surfaces s = e' + K e", gt=0
    )
    reaching_gain_per_s: float = param(8.0, "1/s", "P: proportional reaching term -P s", ge=0)
    root_gain_sqrt_m_s3: float = param(
        1.0, "m^0.5/s^1.5", "k_1: gain of the square-root term -k_1 |s|^(1/2) sgn(s)", ge=0
    )
    integral_gain_m_s3: float = param(
        1.0,
        "m/s^3",
        "k_2: rate of the disturbance integral nu' = -k_2 sat(s / phi); keep it above the "
        "bound L of the matched disturbance's rate",
        ge=0,
    )
    boundary_layer_m_s: float = param(
        3e-4, "m/s", "phi: half-width of the layer around s = 0 where the law is linear", gt=0
    )
    integral_limit_m_s2: float = param(
        1.0, "m/s^2", "bound of |nu|: the largest matched disturbance the integral may hold", ge=0
    )
    sample_period_s: float = param(
        0.0,
        "s",
        "the period the integral steps by; 0: the run's control period (1 / the loop's rate, "
        "as the daemon, the demo and the sweeps give it)",
        ge=0,
        le=1.0,
    )

    def __post_init__(self) -> None:
        check_params(self)


class Afsmc2Internals(NamedTuple):
    """What afsmc2 computed in one step, per world axis X and Y: the names of
    `ControlOutput.internals` (`Afsmc2Internals(*out.internals)` puts them on)."""

    e_x_m: float
    e_y_m: float
    de_x_m_s: float
    de_y_m_s: float
    s_x_m_s: float
    s_y_m_s: float
    integral_x_m_s2: float
    integral_y_m_s2: float


class Afsmc2Controller(Controller):
    """Look-ahead point, world-frame surfaces, super-twisting reaching law in a boundary layer."""

    name = "afsmc2"
    internal_names = Afsmc2Internals._fields

    def __init__(self, robot: RobotParams, gains: Afsmc2Gains) -> None:
        self.robot = robot
        self.gains = gains
        self._torque = TorqueMap(robot)
        self._b = gains.look_ahead_m
        self._k = gains.surface_gain_per_s
        self._p = gains.reaching_gain_per_s
        self._k1 = gains.root_gain_sqrt_m_s3
        if not gains.sample_period_s > 0:
            raise ConfigError(
                "controller.afsmc2.sample_period_s: afsmc2 needs its sample period; make it with "
                "make_controller(..., period_s=1 / rate), or set the key"
            )
        self._k2_step = gains.integral_gain_m_s3 * gains.sample_period_s
        self._phi = gains.boundary_layer_m_s
        self._root_phi = math.sqrt(gains.boundary_layer_m_s)
        self._nu_limit = gains.integral_limit_m_s2
        self._nu_x = 0.0
        self._nu_y = 0.0

    @classmethod
    def from_config(cls, robot: RobotParams, config: ControllerConfig) -> Afsmc2Controller:
        return cls(robot, config.afsmc2)

    def reaching(self, s: float) -> tuple[float, float]:
        """(k_1 psi(s), sat(s / phi)): the square-root term and the integral's input."""
        phi = self._phi
        if s > phi:
            return self._k1 * _sqrt(s), 1.0
        if s < -phi:
            return -self._k1 * _sqrt(-s), -1.0
        return self._k1 * s / self._root_phi, s / phi

    def _control(self, state: RobotState, reference: ReferenceSample) -> ControlOutput:
        v, w = state[3], state[4]
        b, k, p = self._b, self._k, self._p
        c, s, h_x, h_y, dd_ref_x, dd_ref_y, e_x, e_y, de_x, de_y, s_x, s_y = surfaces(
            b, k, state, reference
        )

        root_x, layer_x = self.reaching(s_x)
        root_y, layer_y = self.reaching(s_y)
        nu_x, nu_y = self._nu_x, self._nu_y
        a_x = dd_ref_x - k * de_x - p * s_x - root_x + nu_x
        a_y = dd_ref_y - k * de_y - p * s_y - root_y + nu_y

        # (v*', w*') = J^-1 (a - h), J^-1 = [[c, s], [-s/b, c/b]].
        q_x, q_y = a_x - h_x, a_y - h_y
        tau_right, tau_left, saturated = self._torque.torques(
            c * q_x + s * q_y, (c * q_y - s * q_x) / b, v, w
        )
        if not saturated:
            limit, step = self._nu_limit, self._k2_step
            self._nu_x = _clamp(nu_x - step * layer_x, limit)
            self._nu_y = _clamp(nu_y - step * layer_y, limit)
        internals = (e_x, e_y, de_x, de_y, s_x, s_y, nu_x, nu_y)
        return _new(ControlOutput, (tau_right, tau_left, saturated, internals))


def _clamp(x: float, limit: float) -> float:
    """min(limit, max(-limit, x)) written out, the same bits (a tie keeps the bound, as min and
    max keep their first argument: a limit of 0 turns -0.0 into +0.0): builtin min and max cost
    more than the rest of the update."""
    x = x if x > -limit else -limit
    return x if x < limit else limit
