"""python-can's socketcan interface and can-utils' candump on a real vcan0."""

from __future__ import annotations

import time
from collections.abc import Callable

import can
import pytest

from tests.helpers.candump import CandumpCapture

pytestmark = pytest.mark.vcan

# A frame crosses vcan0 in microseconds natively; the VM's emulated CPU is far slower, and the
# limit only bounds a failing test.
RECEIVE_TIMEOUT_S = 10.0


def assert_same_frame(received: can.Message | None, sent: can.Message) -> None:
    assert received is not None, f"no frame within {RECEIVE_TIMEOUT_S} s, sent {sent}"
    assert (
        received.arbitration_id,
        received.is_extended_id,
        received.is_remote_frame,
        received.dlc,
        bytes(received.data),
    ) == (
        sent.arbitration_id,
        sent.is_extended_id,
        sent.is_remote_frame,
        sent.dlc,
        bytes(sent.data),
    )


def test_frames_cross_vcan0_both_ways(open_vcan_bus: Callable[[], can.BusABC]) -> None:
    left, right = open_vcan_bus(), open_vcan_bus()
    to_right = can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False)
    to_left = can.Message(arbitration_id=0x1ABCDE0F, data=bytes(range(8)), is_extended_id=True)

    left.send(to_right)
    assert_same_frame(right.recv(timeout=RECEIVE_TIMEOUT_S), to_right)
    right.send(to_left)
    assert_same_frame(left.recv(timeout=RECEIVE_TIMEOUT_S), to_left)
    # A bus does not hear its own frames unless asked to.
    assert left.recv(timeout=0.0) is None
    assert right.recv(timeout=0.0) is None


def test_candump_logs_the_frames_python_can_sends(
    open_vcan_bus: Callable[[], can.BusABC], candump: CandumpCapture, vcan_channel: str
) -> None:
    sent = [
        can.Message(arbitration_id=0x000, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x7FF, data=b"\xde\xad\xbe\xef", is_extended_id=False),
        can.Message(arbitration_id=0x1FFFFFFF, data=bytes(range(8)), is_extended_id=True),
        can.Message(arbitration_id=0x321, dlc=2, is_remote_frame=True, is_extended_id=False),
    ]
    before_s = time.time()
    bus = open_vcan_bus()
    for message in sent:
        bus.send(message)
    candump.wait_for_frames(len(sent), timeout_s=RECEIVE_TIMEOUT_S)
    frames = candump.stop()
    after_s = time.time()

    assert [
        (f.can_id, f.is_extended_id, f.is_remote_frame, f.dlc, f.data, f.is_fd) for f in frames
    ] == [
        (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data), False)
        for m in sent
    ]
    assert {frame.channel for frame in frames} == {vcan_channel}
    timestamps = [frame.timestamp_s for frame in frames]
    assert timestamps == sorted(timestamps)
    # candump stamps frames with the kernel's receive time, on the clock time.time() reads.
    assert before_s <= timestamps[0] and timestamps[-1] <= after_s
