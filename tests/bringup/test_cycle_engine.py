"""The bring-up tool's cycles run on the daemon's engine: its deadlines and skips after an
overrun (`CycleSchedule`, E2E counter rule included) and its safe stop (`SafeStop`). Here on a
simulated clock against one scripted driver, so that each frame and each deadline is exact."""

from __future__ import annotations

import itertools
import math
from collections import deque

import pytest

from afsmc_hil.daemon.clock import LockstepClock
from firmware_protocol import (
    Command,
    CommandCode,
    Encoder,
    EncoderStatus,
    Frame,
    Message,
    Sync,
    Torque,
    decode,
)
from tools.bringup import cycle
from tools.bringup.errors import BringupError
from tools.bringup.host import Host

NODE = 1
RATE_HZ = 200.0
PERIOD_NS = 5_000_000


class ScriptedDriver:
    """A transport with one driver behind it, in simulated time: each SYNC is answered at once
    with an ENCODER of its counter, ENABLE and DISABLE set its state (DISABLE only if it
    `obeys_disable`), and a receive with nothing to give lets its timeout pass."""

    def __init__(self, clock: LockstepClock, *, obeys_disable: bool = True) -> None:
        self.clock = clock
        self.obeys_disable = obeys_disable
        self.enabled = False
        self.sent: list[Message] = []
        self._replies: deque[Frame] = deque()

    @property
    def rejected(self) -> int:
        return 0

    def send(self, frame: Frame) -> None:
        message = decode(frame)
        self.sent.append(message)
        if isinstance(message, Sync):
            status = EncoderStatus.ENABLED if self.enabled else EncoderStatus(0)
            self._replies.append(Encoder(NODE, message.counter & 0x0F, 0, 0.0, status).encode())
        elif isinstance(message, Command) and message.command is CommandCode.ENABLE:
            self.enabled = True
        elif isinstance(message, Command) and message.command is CommandCode.DISABLE:
            self.enabled = self.enabled and not self.obeys_disable

    def recv(self, timeout_s: float | None) -> Frame | None:
        if self._replies:
            return self._replies.popleft()
        self.clock.advance_ns(max(1, math.ceil((timeout_s or 0.0) * 1e9)))
        return None

    def close(self) -> None:
        pass


def _rig(*, obeys_disable: bool = True) -> tuple[ScriptedDriver, Host, cycle.CycleLoop]:
    clock = LockstepClock()
    driver = ScriptedDriver(clock, obeys_disable=obeys_disable)
    host = Host(driver)
    return driver, host, cycle.CycleLoop(host, [NODE], RATE_HZ, clock)


def _syncs(sent: list[Message]) -> list[int]:
    return [m.counter for m in sent if isinstance(m, Sync)]


def test_the_cycles_run_on_absolute_deadlines_of_the_loops_clock() -> None:
    _, _, loop = _rig()
    samples = [loop.cycle(None) for _ in range(4)]
    assert [s.k for s in samples] == [0, 1, 2, 3]
    assert [s.t_s for s in samples] == [0.0, 0.005, 0.01, 0.015]
    assert all(NODE in s.encoders for s in samples)


def test_a_cycle_begun_after_its_deadline_skips_to_the_next_one_as_the_daemons_do() -> None:
    driver, _, loop = _rig()
    loop.cycle(None)
    driver.clock.advance_ns(PERIOD_NS + PERIOD_NS // 5)  # the caller took 1.2 periods
    assert loop.next_k == 2
    late = loop.cycle(None)
    assert (late.k, late.t_s) == (2, 0.01)  # not cycle 1 sent late
    assert loop.overruns == 1
    assert _syncs(driver.sent) == [0, 2]


def test_a_stall_that_would_repeat_the_e2e_counter_skips_one_deadline_more() -> None:
    driver, _, loop = _rig()
    loop.cycle(None)
    driver.clock.advance_ns(15 * PERIOD_NS + PERIOD_NS // 2)  # into the 16th period
    assert loop.cycle(None).k == 17  # cycle 16 would send counter 0 again
    assert _syncs(driver.sent) == [0, 17]


def _driven(loop: cycle.CycleLoop, host: Host, cycles: int) -> None:
    cycle._enable(host, loop, [NODE], cycle.StopRequest())
    for _ in range(cycles):
        loop.cycle((0.02, 0.0))


def test_a_motion_stops_with_disable_then_a_sync_of_its_own_then_zero_torque() -> None:
    driver, host, loop = _rig()
    _driven(loop, host, 5)
    last_driven = loop.last_k
    assert last_driven is not None
    before = len(driver.sent)
    cycle._stop(host, loop, [NODE])
    stop = driver.sent[before:]
    assert stop[:3] == [
        Command(NODE, CommandCode.DISABLE),
        Sync(last_driven + 1),
        Torque((last_driven + 1) & 0x0F, 0.0, 0.0),
    ]
    assert not driver.enabled
    # Then zero-torque cycles up to counter 15, for the next motion's first TORQUE (counter 0).
    torques = [m for m in stop if isinstance(m, Torque)]
    assert all(t.left_nm == t.right_nm == 0.0 for t in torques)
    assert torques[-1].counter == cycle.LAST_COUNTER
    assert [m for m in stop if isinstance(m, Command)] == [Command(NODE, CommandCode.DISABLE)]


def test_a_stop_before_the_cycles_torque_sends_zero_torque_with_that_cycles_counter() -> None:
    driver, host, loop = _rig()
    _driven(loop, host, 2)

    def fail() -> None:
        raise BringupError("a failure between ENCODER and TORQUE")

    with pytest.raises(BringupError):
        loop.cycle((0.02, 0.0), before_torque=fail)
    k = loop.last_k
    assert k is not None
    before = len(driver.sent)
    cycle._stop(host, loop, [NODE])
    assert driver.sent[before : before + 2] == [
        Command(NODE, CommandCode.DISABLE),
        Torque(k & 0x0F, 0.0, 0.0),  # the SYNC of cycle k is the driver's last: no new one
    ]


def test_an_unconfirmed_disable_is_sent_every_period_until_the_bound_then_named() -> None:
    driver, host, loop = _rig(obeys_disable=False)
    _driven(loop, host, 3)
    with pytest.raises(BringupError) as raised:
        cycle._stop(host, loop, [NODE])
    assert str(raised.value) == (
        "while stopping: node 1 did not confirm DISABLE within 0.5 s (its watchdog zeroes the "
        "torque once TORQUE frames stop); check the drivers"
    )
    disables = [m for m in driver.sent if m == Command(NODE, CommandCode.DISABLE)]
    assert len(disables) == round(cycle.DISABLE_CONFIRM_S * 1e9 / PERIOD_NS)  # one a period
    counters = _syncs(driver.sent)
    assert all((b - a) % 16 != 0 for a, b in itertools.pairwise(counters))
