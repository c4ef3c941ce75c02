"""A shorter way through python-can's `virtual` bus, by its private attributes.

Why it exists: on the virtual bus (the demo, the sweeps, the tests: the daemon and the emulator
in one process) python-can's own `send` deep-copies every message once per receiver and its
`recv` runs `BusABC.recv`'s generic filter and logging steps; together they cost more than
everything else a frame goes through. This path does what `VirtualBus.send` and `recv` do for a
bus with no receive filters and no preserved time stamps: one message per receiver, in that
receiver's queue, stamped with `time.time()`, `is_rx` set for the others and the sender's own
queue skipped unless it receives its own messages; the next message of the bus's own queue.

The gain, measured by `benchmarks/bench_virtual_bus.py` (both paths in one run, best of 5;
CPython 3.11.7, python-can 4.6.1, a shared 2-vCPU virtual machine): 493 000 frames/s against
123 000 through a pair of transports (x4.0); lockstep periods of a host and the emulator,
25 900/s against 12 000/s at 200 Hz (x2.2) and 38 800/s against 16 100/s at 1 kHz (x2.4); a
whole daemon run of paper-circle (4000 cycles, lockstep, no log), 0.31 s against 0.51 s (x1.7).

Everything here reads python-can's private attributes (`VirtualBus._open`, `.queue`,
`.channel`, `.channel_id`, `.receive_own_messages`, `.preserve_timestamps`) and those of the
`queue.Queue` behind them (`mutex`, `queue`, `not_empty`, `unfinished_tasks`), and builds
`can.Message` objects without `Message.__init__`. It was read against `can/interfaces/virtual.py`
and `can/message.py` of python-can 4.3.0, 4.4.2, 4.5.0, 4.6.0 and 4.6.1, the same in what this
path relies on. `fast_path` gives it only for a python-can in `CHECKED_VERSIONS` whose bus has
these attributes with the types expected; otherwise, None: the caller uses the public
`bus.send(message)` and `bus.recv(timeout)`. A closed bus raises here what it raises there
(`can.CanOperationError`, same message).
"""

from __future__ import annotations

import queue
import re
import threading
import time
from collections import deque
from typing import Any

import can
from can.interfaces.virtual import VirtualBus

CHECKED_VERSIONS = ((4, 3), (4, 7))
"""The python-can versions this path was checked against: from 4.3 up to, not including, 4.7."""

_CLOSED = "Cannot operate on a closed bus"
"""What `VirtualBus` raises (a `can.CanOperationError`) when used after its shutdown."""

_LOCK_TYPE = type(threading.Lock())
_new_message = object.__new__


def in_checked_range(version: str) -> bool:
    """Whether the python-can `version` ("4.6.1", "4.7.0.dev2") is one this path was checked
    against; False for one that does not start with two numbers."""
    match = re.match(r"(\d+)\.(\d+)", version)
    if match is None:
        return False
    low, high = CHECKED_VERSIONS
    return low <= (int(match[1]), int(match[2])) < high


def fast_path(bus: can.BusABC) -> VirtualBusFastPath | None:
    """The fast path through `bus`, or None where it does not apply (not a virtual bus, another
    python-can version, attributes not as checked, receive filters, preserved time stamps)."""
    if not isinstance(bus, VirtualBus) or not in_checked_range(can.__version__):
        return None
    inbox = getattr(bus, "queue", None)
    usable = (
        type(inbox) is queue.Queue
        and isinstance(getattr(inbox, "queue", None), deque)
        and isinstance(getattr(inbox, "mutex", None), _LOCK_TYPE)
        and isinstance(getattr(inbox, "not_empty", None), threading.Condition)
        and isinstance(getattr(inbox, "unfinished_tasks", None), int)
        and isinstance(getattr(bus, "channel", None), list)
        and isinstance(getattr(bus, "_open", None), bool)
        and isinstance(getattr(bus, "receive_own_messages", None), bool)
        and getattr(bus, "preserve_timestamps", True) is False
        and hasattr(bus, "channel_id")
        and not bus.filters
    )
    return VirtualBusFastPath(bus) if usable else None


class FrameMessage(can.Message):
    """The `can.Message` of a protocol frame: a classic data frame with an 11-bit identifier,
    built without `Message.__init__`'s conversions, with the frame's immutable `bytes` as data.

    Immutable data makes a copy of the message a shallow one: a receiver on the public path may
    copy it, and a full deep copy costs more than everything else a frame goes through on this
    bus. The kind of frame is fixed; what a bus sets on a copy (time stamp, channel, direction)
    is copied.
    """

    __slots__ = ()

    @classmethod
    def of(
        cls,
        arbitration_id: int,
        data: bytes,
        timestamp: float = 0.0,
        channel: Any = None,
        is_rx: bool = False,
    ) -> FrameMessage:
        message = _new_message(cls)
        message.timestamp = timestamp
        message.arbitration_id = arbitration_id
        message.data = data  # type: ignore[assignment]  # bytes, not bytearray: see above
        message.dlc = len(data)
        message.channel = channel
        message.is_rx = is_rx
        message.is_extended_id = message.is_remote_frame = message.is_error_frame = False
        message.is_fd = message.bitrate_switch = message.error_state_indicator = False
        return message

    def __deepcopy__(self, memo: dict[int, Any] | None) -> FrameMessage:
        return self.__copy__()

    def __copy__(self) -> FrameMessage:
        # bytes() of bytes is the same object: no copy, unless the data was made mutable.
        return FrameMessage.of(
            self.arbitration_id, bytes(self.data), self.timestamp, self.channel, self.is_rx
        )


class VirtualBusFastPath:
    """`send` and `recv` of one `VirtualBus`, by its private attributes (see the module)."""

    def __init__(self, bus: VirtualBus) -> None:
        self.bus = bus

    def send(self, arbitration_id: int, data: bytes) -> None:
        """`VirtualBus.send` of a classic data frame, without its deep copy per receiver."""
        bus = self.bus
        if not bus._open:
            raise can.CanOperationError(_CLOSED)
        timestamp = time.time()
        own, channel, echo = bus.queue, bus.channel_id, bus.receive_own_messages
        for receiver in tuple(bus.channel):  # a bus opened or shut meanwhile changes the list
            if receiver is own and not echo:
                continue
            message = FrameMessage.of(arbitration_id, data, timestamp, channel, receiver is not own)
            if receiver.maxsize <= 0:
                _put_unbounded(receiver, message)
            else:
                receiver.put(message)  # as VirtualBus.send: waits while a bounded queue is full

    def recv(self, timeout_s: float | None) -> can.Message | None:
        """`VirtualBus.recv` without `BusABC.recv`'s filter and logging steps (there are no
        filters): the next message of the bus's queue, or None after `timeout_s`."""
        bus = self.bus
        if not bus._open:
            raise can.CanOperationError(_CLOSED)
        inbox = bus.queue
        if inbox.maxsize <= 0:
            waiting = inbox.queue
            if waiting:
                with inbox.mutex:
                    if waiting:
                        message: can.Message = waiting.popleft()
                        return message
            if timeout_s == 0:
                return None  # no lock taken, no exception raised and caught, when it is empty
        try:
            if timeout_s == 0:
                return inbox.get_nowait()
            return inbox.get(timeout=timeout_s)
        except queue.Empty:
            return None


# python-can's virtual bus keeps each receiver's messages in a queue.Queue, unbounded unless
# made with rx_queue_size. For an unbounded one this does what its put does (the same lock,
# deque and wake-up of a waiting get) in a third of the time: put goes through Condition objects
# written in Python, and wakes the senders a full queue holds up, which an unbounded one never
# has.


def _put_unbounded(inbox: queue.Queue[can.Message], message: can.Message) -> None:
    with inbox.mutex:
        inbox.queue.append(message)
        inbox.unfinished_tasks += 1
        inbox.not_empty.notify()
