"""A configuration the emulator refuses (a fault on a node that is no driver) is its error, and
the demo's harness has shut its virtual buses down by then, not left them to the garbage
collector (python-can warns of each)."""

from __future__ import annotations

import gc
import logging

import pytest

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.config.emulation import Faults
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.errors import ConfigError


def test_an_emulator_config_error_leaves_no_virtual_bus_open(
    caplog: pytest.LogCaptureFixture,
) -> None:
    config = config_for_scenario("paper-circle", bus={"interface": "virtual"})
    with caplog.at_level(logging.WARNING, logger="can"):
        with pytest.raises(ConfigError, match=r"faults\.stuck_encoder_node_id: node 9"):
            run_on_emulator(config, faults=Faults(stuck_encoder_node_id=9))
        gc.collect()
    assert "not properly shut down" not in caplog.text
