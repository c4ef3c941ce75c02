"""The plain sliding-mode baseline: a fixed switching gain D = D_min + K_f (control.md 4.3-4.4).

Pure computation, no I/O, no clock, no globals. The fixed gain is the AFSMC's worst case, so the
two controllers differ only by the fuzzy scheduling of the gain.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from afsmc_hil.core.controllers.sliding_mode import SlidingModeController, SlidingModeGains
from afsmc_hil.core.robot import RobotParams

if TYPE_CHECKING:
    from afsmc_hil.core.controllers import ControllerConfig


class SmcController(SlidingModeController):
    """Sliding-mode control of the look-ahead point with the matched fixed switching gain."""

    name = "smc"

    def __init__(self, robot: RobotParams, gains: SlidingModeGains) -> None:
        super().__init__(robot, gains)
        self._fixed_gain = gains.min_switching_gain_m_s2 + gains.fuzzy_gain_m_s2

    @classmethod
    def from_config(cls, robot: RobotParams, config: ControllerConfig) -> SmcController:
        return cls(robot, config.sliding)

    def switching_gains(
        self, e_x: float, de_x: float, e_y: float, de_y: float
    ) -> tuple[float, float, float, float]:
        return self._fixed_gain, self._fixed_gain, 1.0, 1.0
