"""Times and periods beyond any run: a fault time past them never comes, a control period
longer than the emulator takes is a configuration error, neither a traceback."""

from __future__ import annotations

import pytest

from afsmc_hil.config.emulation import Faults
from afsmc_hil.errors import ConfigError
from firmware_protocol import DriverState
from sim_device.emulator import EmulatorConfig
from tests.helpers.emulator_rig import (
    LEFT,
    RIGHT,
    config,
    encoders,
    heartbeats,
    lockstep_host,
    scenario,
)


def test_a_fault_time_past_any_run_never_comes() -> None:
    far_s = 1e300  # in range for the schema (>= 0), and more nanoseconds than a float holds
    knobs = Faults(
        stuck_encoder_node_id=LEFT,
        stuck_encoder_at_s=far_s,
        reset_node_id=RIGHT,
        reset_at_s=far_s,
        heartbeat_stop_node_id=LEFT,
        heartbeat_stop_at_s=far_s,
    )
    with lockstep_host(config(faults=knobs)) as host:
        host.enable()
        received = host.cycles(41, (0.2, 0.2))  # 205 ms: two heartbeat periods
        last = encoders(host.sync())
        drivers = host.emulator.drivers
    assert len(heartbeats(received, LEFT)) == 2
    assert last[LEFT].position_counts > 0 and last[LEFT].speed_rad_s > 0
    assert drivers[RIGHT].counters.boots == 1
    assert drivers[RIGHT].state is DriverState.ENABLED


def test_a_control_period_longer_than_an_hour_is_a_configuration_error() -> None:
    for period_s in (3600.5, 1e300):
        with pytest.raises(ConfigError, match=r"EmulatorConfig\.control_period_s"):
            EmulatorConfig.from_scenario(scenario(), control_period_s=period_s)
    assert EmulatorConfig.from_scenario(scenario(), control_period_s=3600.0).true_pose_every == 1
