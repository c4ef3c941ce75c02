"""The daemon's configuration of a shipped scenario on the `virtual` bus, as the closed-loop
tests run it on the emulator."""

from __future__ import annotations

from typing import Any

from afsmc_hil.config.daemon import DaemonConfig, config_for_scenario


def config(scenario: str = "paper-circle", **tables: Any) -> DaemonConfig:
    """`scenario` on the virtual bus, with the given tables (`loop={...}`, ...) over it."""
    return config_for_scenario(scenario, bus={"interface": "virtual"}, **tables)
