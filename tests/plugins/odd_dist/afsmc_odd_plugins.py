"""Plugin objects for the tests of the plugin machinery, most of them wrong on purpose."""

from __future__ import annotations

from afsmc_hil.core.controllers import ControllerConfig
from afsmc_hil.core.controllers.base import Controller, ControlOutput
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.core.robot import RobotParams, RobotState
from afsmc_hil.drives.afsmc import AfsmcDrives


class NotAController:
    """Has the name, not the base class."""

    name = "not-a-controller"


class UntypedGains:
    """Not a parameter dataclass: a scenario's table cannot be read into it."""

    k_per_s = 1.0


class UntypedGainsController(Controller):
    """A controller whose gains_class is not a parameter dataclass."""

    name = "untyped-gains"
    internal_names = ()
    gains_class = UntypedGains

    @classmethod
    def from_config(cls, robot: RobotParams, config: ControllerConfig) -> UntypedGainsController:
        return cls()

    def _control(self, state: RobotState, reference: ReferenceSample) -> ControlOutput:
        return ControlOutput(0.0, 0.0, False, ())


class StillController(Controller):
    """A controller that takes no gains: zero torque, whatever the error."""

    name = "still"
    internal_names = ()

    @classmethod
    def from_config(cls, robot: RobotParams, config: ControllerConfig) -> StillController:
        return cls()

    def _control(self, state: RobotState, reference: ReferenceSample) -> ControlOutput:
        return ControlOutput(0.0, 0.0, False, ())


class ShadowingController(Controller):
    """A controller whose internals are named like fields the run log has already."""

    name = "shadowing"
    internal_names = ("x_m",)

    @classmethod
    def from_config(cls, robot: RobotParams, config: ControllerConfig) -> ShadowingController:
        return cls()

    def _control(self, state: RobotState, reference: ReferenceSample) -> ControlOutput:
        return ControlOutput(0.0, 0.0, False, (0.0,))


class LoopbackDrives:
    """A class of a protocol, not of a base class, as drive protocols are."""

    protocol = "loopback"
    counter_modulus = 0

    def connect(self) -> None:
        """Nothing to find on a loopback."""


class HalfDrives:
    """Says it is a drive protocol but has none of its methods."""

    protocol = "half"
    counter_modulus = 0


class RelabelledDrives(AfsmcDrives):
    """A drive protocol of a plugin that speaks this project's protocol under another name:
    what a robot whose drives need a different start-up would subclass."""

    protocol = "relabelled"
