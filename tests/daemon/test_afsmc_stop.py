"""The afsmc safe stop frame by frame, on a simulated clock: what goes out first, what is
repeated each period, and what ends it (a confirmation, the bound, a bus that fails)."""

from __future__ import annotations

from afsmc_hil.daemon.clock import LockstepClock
from afsmc_hil.drives.afsmc_stop import Attempt, SafeStop, StopOutcome
from firmware_protocol import (
    BROADCAST_NODE_ID,
    Command,
    CommandCode,
    Frame,
    Message,
    Sync,
    Torque,
    decode,
)

PERIOD_NS = 5_000_000
DISABLE = Command(BROADCAST_NODE_ID, CommandCode.DISABLE)


class Wire:
    """The frames a stop sent, decoded; refuses every frame from the `refuse_from`-th on."""

    def __init__(self, refuse_from: int | None = None) -> None:
        self.sent: list[Message] = []
        self.refuse_from = refuse_from

    def send(self, frame: Frame) -> None:
        if self.refuse_from is not None and len(self.sent) >= self.refuse_from:
            raise OSError("the bus refused a frame")
        self.sent.append(decode(frame))

    def disable(self) -> None:
        self.send(DISABLE.encode())


def _stop(wire: Wire, clock: LockstepClock, timeout_s: float = 0.02) -> SafeStop:
    return SafeStop(
        clock=clock, period_ns=PERIOD_NS, timeout_s=timeout_s, send=wire.send, disable=wire.disable
    )


def test_a_stop_after_the_cycles_torque_sends_a_sync_of_the_next_counter_first() -> None:
    wire = Wire()
    stop = _stop(wire, LockstepClock())
    assert stop.begin(17, torque_sent=True)
    assert wire.sent == [DISABLE, Sync(18), Torque(18 & 0x0F, 0.0, 0.0)]
    assert stop.counter == 18


def test_a_stop_before_the_cycles_torque_sends_zero_torque_with_that_cycles_counter() -> None:
    wire = Wire()
    stop = _stop(wire, LockstepClock())
    assert stop.begin(17, torque_sent=False)
    assert wire.sent == [DISABLE, Torque(17 & 0x0F, 0.0, 0.0)]


def test_an_unconfirmed_stop_is_repeated_each_period_until_its_bound() -> None:
    wire, clock = Wire(), LockstepClock()
    stop = _stop(wire, clock, timeout_s=0.02)  # four periods
    stop.begin(3, torque_sent=True)
    listened: list[tuple[int, int]] = []

    def listen(attempt: Attempt) -> bool:
        listened.append((attempt.counter, attempt.due_ns))
        return True

    assert stop.confirm(lambda: False, listen) is StopOutcome.UNCONFIRMED
    assert listened == [(4, PERIOD_NS), (5, 2 * PERIOD_NS), (6, 3 * PERIOD_NS), (7, 4 * PERIOD_NS)]
    again = [DISABLE, Sync(5), Torque(5, 0.0, 0.0), DISABLE, Sync(6), Torque(6, 0.0, 0.0)]
    assert wire.sent[3:9] == again
    assert len(wire.sent) == 3 + 3 * 3  # the first, then one after each of three periods
    assert stop.counter == 7
    assert clock.now_ns() == 3 * PERIOD_NS  # slept to each due time before sending again


def test_a_confirmed_stop_ends_without_sending_again() -> None:
    wire = Wire()
    stop = _stop(wire, LockstepClock())
    stop.begin(3, torque_sent=True)
    assert stop.confirm(lambda: True, lambda attempt: True) is StopOutcome.CONFIRMED
    assert len(wire.sent) == 3


def test_a_peer_that_answers_nothing_ends_the_stop_unconfirmed_at_once() -> None:
    wire = Wire()
    stop = _stop(wire, LockstepClock(), timeout_s=1.0)
    stop.begin(3, torque_sent=True)
    assert stop.confirm(lambda: False, lambda attempt: False) is StopOutcome.UNCONFIRMED
    assert len(wire.sent) == 3


def test_a_bus_that_refuses_a_frame_ends_the_stop_and_keeps_the_error() -> None:
    wire = Wire(refuse_from=1)
    stop = _stop(wire, LockstepClock())
    assert not stop.begin(3, torque_sent=True)  # each frame tried: DISABLE went, two refused
    assert wire.sent == [DISABLE]
    assert str(stop.failure) == "the bus refused a frame"
    wire.refuse_from = 4
    stop = _stop(wire, LockstepClock())
    stop.begin(3, torque_sent=True)
    outcome = stop.confirm(lambda: False, lambda attempt: True)
    assert outcome is StopOutcome.BUS_FAILED


def test_a_receive_that_fails_ends_the_stop_and_keeps_the_error() -> None:
    stop = _stop(Wire(), LockstepClock())
    stop.begin(3, torque_sent=True)

    def listen(attempt: Attempt) -> bool:
        raise OSError("the bus went away")

    assert stop.confirm(lambda: False, listen) is StopOutcome.BUS_FAILED
    assert str(stop.failure) == "the bus went away"
