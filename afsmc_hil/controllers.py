"""The controllers by name: the registry, their configuration and a factory.

Pure computation, no I/O, no clock, no globals. Every controller implements the interface of
`afsmc_hil.controller`; `CONTROLLERS` maps the names used by `--controller` and by a scenario's
`controller.type` to the classes, and `make_controller` builds one from a robot model and a
`ControllerConfig`. Adding a controller is one module plus one line here (and a gains table in
`ControllerConfig` if it needs new gains).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from afsmc_hil.afsmc import AfsmcController
from afsmc_hil.controller import Controller, ControlOutput, TorqueMap
from afsmc_hil.errors import ConfigError
from afsmc_hil.kanayama import KanayamaController, KanayamaGains, KanayamaInternals
from afsmc_hil.params import check_params, param, section
from afsmc_hil.robot import RobotParams
from afsmc_hil.sliding_mode import (
    SlidingModeController,
    SlidingModeGains,
    SlidingModeInternals,
)
from afsmc_hil.smc import SmcController

CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls for cls in (AfsmcController, SmcController, KanayamaController)
}
"""The controller classes by name."""


@dataclass(frozen=True)
class ControllerConfig:
    """Which controller runs, and the gains of every controller (a scenario's `[controller]`)."""

    type: str = param("afsmc", "", "the controller to run", choices=tuple(CONTROLLERS))
    sliding: SlidingModeGains = field(
        default_factory=SlidingModeGains,
        metadata=section("gains of the sliding-mode law shared by afsmc and smc"),
    )
    kanayama: KanayamaGains = field(
        default_factory=KanayamaGains, metadata=section("gains of the kanayama baseline")
    )

    def __post_init__(self) -> None:
        check_params(self)


def make_controller(
    robot: RobotParams, config: ControllerConfig, name: str | None = None
) -> Controller:
    """The controller `name` (default: `config.type`) for the robot model `robot`."""
    chosen = config.type if name is None else name
    try:
        cls = CONTROLLERS[chosen]
    except KeyError:
        raise ConfigError(
            f"unknown controller {chosen!r}; expected one of: {', '.join(CONTROLLERS)}"
        ) from None
    return cls.from_config(robot, config)


__all__ = [
    "CONTROLLERS",
    "AfsmcController",
    "ControlOutput",
    "Controller",
    "ControllerConfig",
    "KanayamaController",
    "KanayamaGains",
    "KanayamaInternals",
    "SlidingModeController",
    "SlidingModeGains",
    "SlidingModeInternals",
    "SmcController",
    "TorqueMap",
    "make_controller",
]
