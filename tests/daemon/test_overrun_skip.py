"""After a stall the loop skips ahead to a deadline whose E2E counter is new: the first cycle
after it has both drivers' ENCODERs, and both drivers take its TORQUE."""

from __future__ import annotations

import numpy as np
import pytest

from afsmc_hil.daemon.clock import LockstepClock
from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import run_on_emulator
from sim_device.emulator import RobotEmulator
from tests.helpers.daemon_config import config

PERIOD_NS = 5_000_000


class _StallingClock(LockstepClock):
    """Wakes `late_periods` periods late once, in the middle of the run."""

    def __init__(self, late_periods: float) -> None:
        super().__init__()
        self.late_ns = round(late_periods * PERIOD_NS)
        self.stalled = False

    def sleep_until(self, deadline_ns: int) -> None:
        super().sleep_until(deadline_ns)
        if not self.stalled and deadline_ns >= 100 * PERIOD_NS:
            self.stalled = True
            self.advance_ns(self.late_ns)


@pytest.mark.parametrize("late_periods", [15.5, 31.5])
def test_a_stall_of_sixteen_periods_loses_no_encoder_reply_and_no_torque(
    late_periods: float,
) -> None:
    emulators: list[RobotEmulator] = []

    run = run_on_emulator(
        config(loop={"duration_s": 1.0}),
        clock=_StallingClock(late_periods),
        before_run=lambda _daemon, emulator: emulators.append(emulator),
    )
    assert run.result.state is DaemonState.DONE, run.result.message
    assert run.result.timing["encoder_misses"] == 0
    for driver in emulators[0].drivers.values():
        assert driver.torque_e2e.repeated == 0
    steps = np.diff(np.asarray(run.result.trace.t_s))
    # the reference follows the clock: one jump, past the whole stall
    assert steps.max() >= (late_periods + 0.5) * PERIOD_NS / 1e9
    assert run.result.trace.t_s[-1] == pytest.approx(1.0, abs=0.006)
