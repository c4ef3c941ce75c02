"""The controller interface; the computed-torque map with its torque limits (control.md 4.5),
`TorqueMap`, is `afsmc_hil.core.controllers.terms`'s, named here too.

Pure computation, no I/O, no clock, no globals. A controller reads the estimated state and a
reference sample and returns both wheel torques plus its internals for the log. `Controller.step`
owns the checks every controller needs: NaN or infinity in the input is a `NonFiniteInputError`
naming the input, and a law whose arithmetic overflows on absurd but finite input is evaluated
again on bounded input, so the torques are always finite and within the limit.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar, NamedTuple

from afsmc_hil.core.controllers.terms import TorqueMap as TorqueMap
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.core.robot import RobotParams, RobotState
from afsmc_hil.errors import NonFiniteInputError

if TYPE_CHECKING:
    from afsmc_hil.core.controllers import ControllerConfig

# Bounds for the second evaluation after an overflow. Any state this far out saturates both
# wheels long before, so bounding changes no torque; it only keeps products finite.
_BOUND_M = 1e6
_BOUND_RATE = 1e6
# Bound once: Controller.step runs it twice per control step.
_isfinite = math.isfinite


class ControlOutput(NamedTuple):
    """Wheel torques of one control step, whether a limit was hit, and the law's internals.

    `internals` is a tuple of floats in the order of the controller's `internal_names`
    (errors, sliding variables, scheduled gains, ...). The built-ins name them with the fields
    of a NamedTuple but return a plain tuple: a named one costs about four times as much to
    build, at every control step.
    """

    tau_right_nm: float
    tau_left_nm: float
    saturated: bool
    internals: tuple[float, ...]


class Controller(ABC):
    """A tracking controller: estimated state and reference in, wheel torques out."""

    name: ClassVar[str]
    """The registry name, as given to `--controller` and in `controller.type`."""
    internal_names: ClassVar[tuple[str, ...]]
    """Field names of `ControlOutput.internals`, with units in the names."""

    @classmethod
    @abstractmethod
    def from_config(cls, robot: RobotParams, config: ControllerConfig) -> Controller:
        """The controller for a robot model, with its gains taken from `config`."""

    def step(self, state: RobotState, reference: ReferenceSample) -> ControlOutput:
        """Wheel torques for the state estimated at t_k and the reference sampled at t_k."""
        # One sum is cheaper than a check per input; a finite sum proves every input finite.
        # The float start puts sum on its loop for floats from the first input on.
        if not _isfinite(sum(state + reference, 0.0)):
            _reject_non_finite(self.name, state, reference)
        out = self._control(state, reference)
        if not _isfinite(out[0] + out[1]):  # the two torques
            out = self._control(*_bounded(state, reference))
        return out

    def internals_dict(self, output: ControlOutput) -> dict[str, float]:
        """The internals of one output by name, for a log record."""
        return dict(zip(self.internal_names, output.internals, strict=True))

    @abstractmethod
    def _control(self, state: RobotState, reference: ReferenceSample) -> ControlOutput:
        """The control law proper, on inputs known to be finite."""


def sign(x: float) -> float:
    """sgn with sgn(0) = 0, as the reaching law of control.md 4.3 requires."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def _reject_non_finite(controller: str, state: RobotState, reference: ReferenceSample) -> None:
    for group, values in (("state", state), ("reference", reference)):
        for name, value in zip(values._fields, values, strict=True):
            if not math.isfinite(value):
                raise NonFiniteInputError(
                    f"controller '{controller}': input {group}.{name} is {value!r}; "
                    "expected a finite number"
                )


def _clip(x: float, bound: float) -> float:
    return -bound if x < -bound else (bound if x > bound else x)


def _bounded(state: RobotState, reference: ReferenceSample) -> tuple[RobotState, ReferenceSample]:
    """Finite inputs shrunk so that no product in a control law overflows."""
    x_r, y_r, theta_r, v_r, w_r, dv_r, dw_r = reference
    x, y, theta, v, w = state
    theta_r = math.remainder(theta_r, math.tau)
    bounded_state = RobotState(
        x_r + _clip(x - x_r, _BOUND_M),
        y_r + _clip(y - y_r, _BOUND_M),
        math.remainder(theta, math.tau),
        _clip(v, _BOUND_RATE),
        _clip(w, _BOUND_RATE),
    )
    bounded_reference = ReferenceSample(
        x_r,
        y_r,
        theta_r,
        _clip(v_r, _BOUND_RATE),
        _clip(w_r, _BOUND_RATE),
        _clip(dv_r, _BOUND_RATE),
        _clip(dw_r, _BOUND_RATE),
    )
    return bounded_state, bounded_reference
