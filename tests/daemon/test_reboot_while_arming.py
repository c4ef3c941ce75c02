"""A driver that restarts once its parameters were written has lost them (torque limit,
watchdog timeout): the run ends in FAULT rather than enabling it as it came up."""

from __future__ import annotations

from afsmc_hil.config.emulation import Faults
from afsmc_hil.daemon.loop import DaemonState, FaultCause
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.transport import Transport
from firmware_protocol import CommandCode, DriverState
from sim_device.emulator import RobotEmulator
from tests.helpers.bus_spy import CommandLossSpy, assert_stopped_safely
from tests.helpers.daemon_config import config


def test_a_driver_that_restarts_while_arming_is_not_enabled_again_without_its_parameters() -> None:
    spies: list[CommandLossSpy] = []
    emulators: list[RobotEmulator] = []

    def spy_on(inner: Transport) -> CommandLossSpy:
        # the first ENABLE is lost, so the arming lasts until ENABLE goes again at 0.1 s
        spies.append(CommandLossSpy(inner, lose_first_enable=True))
        return spies[-1]

    run = run_on_emulator(
        config(loop={"duration_s": 1.0}),
        faults=Faults(reset_node_id=2, reset_at_s=0.05),
        wrap_transport=spy_on,
        before_run=lambda _daemon, emulator: emulators.append(emulator),
    )
    spy = spies[0]
    assert run.result.state is DaemonState.FAULT
    assert run.result.cause is FaultCause.DRIVER_FAULT
    assert "right driver (node 2) restarted" in run.result.message
    assert not run.result.trace.t_s  # never tracked
    assert spy.commands().count(CommandCode.ENABLE) == 1  # the lost one only
    assert all(t.left_nm == 0.0 and t.right_nm == 0.0 for t in spy.torques())
    assert_stopped_safely(spy)
    assert emulators[0].drivers[2].state is not DriverState.ENABLED
    assert run.result.exit_code == 1
