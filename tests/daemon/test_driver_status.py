"""A driver whose ENCODER says it is no longer enabled is a driver fault in that very cycle,
whatever became of the HEARTBEAT or FAULT frame that says so too."""

from __future__ import annotations

from typing import Any

from afsmc_hil.config.emulation import Faults
from afsmc_hil.daemon.loop import DaemonState, FaultCause
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.transport import Transport
from firmware_protocol import (
    TORQUE_ID,
    DriverState,
    Encoder,
    EncoderStatus,
    Fault,
    Frame,
    Heartbeat,
    decode,
)
from tests.helpers.bus_spy import BusSpy, assert_stopped_safely
from tests.helpers.daemon_config import config


class _LossySpy(BusSpy):
    """A BusSpy that loses the driver frames `lose` picks and notes where in the frames sent
    the first ENCODER came that did not report ENABLED."""

    def __init__(self, inner: Any, lose: Any, starve_after_syncs: int | None = None) -> None:
        super().__init__(inner)
        self.lose = lose
        self.starve_after_syncs = starve_after_syncs
        self.first_not_enabled: int | None = None

    def send(self, frame: Frame) -> None:
        if (
            frame.arbitration_id == TORQUE_ID
            and self.starve_after_syncs is not None
            and self.syncs > self.starve_after_syncs
        ):
            self.sent.append(frame)  # lost on the way: the drivers' watchdogs will trip
            return
        super().send(frame)

    def recv(self, timeout_s: float | None) -> Frame | None:
        while True:
            frame = super().recv(timeout_s)
            if frame is None:
                return None
            message = decode(frame)
            if self.lose(message, self.syncs):
                continue
            if (
                isinstance(message, Encoder)
                and EncoderStatus.ENABLED not in message.status
                and self.first_not_enabled is None
                and self.syncs > 10
            ):
                self.first_not_enabled = len(self.sent)
            return frame


def _run(spy: Any, faults: Faults | None = None) -> Any:
    spies: list[_LossySpy] = []

    def spy_on(inner: Transport) -> _LossySpy:
        spies.append(spy(inner))
        return spies[-1]

    return run_on_emulator(config(), faults=faults, wrap_transport=spy_on), spies[0]


def test_a_driver_that_rebooted_mid_run_is_a_fault_before_its_restarted_count_steers() -> None:
    def heartbeats_of_the_reboot(message: Any, syncs: int) -> bool:
        # the reset comes with SYNC 300 (1.5 s at 200 Hz); those before it said ENABLED
        return isinstance(message, Heartbeat) and message.node_id == 2 and 300 <= syncs <= 305

    run, spy = _run(
        lambda inner: _LossySpy(inner, heartbeats_of_the_reboot),
        Faults(reset_node_id=2, reset_at_s=1.5),
    )
    assert run.result.state is DaemonState.FAULT
    assert run.result.cause is FaultCause.DRIVER_FAULT
    assert "right driver (node 2) reports not ENABLED in its ENCODER" in run.result.message
    assert spy.first_not_enabled is not None
    after = [decode(f) for f in spy.sent[spy.first_not_enabled :] if f.arbitration_id == TORQUE_ID]
    assert after, "no TORQUE after the reboot"
    assert all(t.left_nm == 0.0 and t.right_nm == 0.0 for t in after)  # type: ignore[union-attr]
    assert_stopped_safely(spy)
    assert run.result.exit_code == 1


def test_drivers_whose_watchdogs_tripped_are_a_driver_fault_not_a_stale_heartbeat() -> None:
    def fault_reports(message: Any, _syncs: int) -> bool:
        return isinstance(message, Fault) or (
            isinstance(message, Heartbeat) and message.state is DriverState.FAULT
        )

    run, spy = _run(lambda inner: _LossySpy(inner, fault_reports, starve_after_syncs=300))
    assert run.result.cause is FaultCause.DRIVER_FAULT, run.result.message
    assert "reports FAULT in its ENCODER" in run.result.message
    assert_stopped_safely(spy)
    assert run.result.exit_code == 1
