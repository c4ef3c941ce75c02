"""The virtual bus's fast path delivers what python-can's public API delivers, and gives way to
it on a python-can it was not checked against."""

from __future__ import annotations

import uuid
from typing import Any

import can
import pytest
from can.interfaces.virtual import VirtualBus

from afsmc_hil.transport import CanTransport, TransportError
from afsmc_hil.transport.virtual_bus_fast_path import fast_path, in_checked_range
from firmware_protocol import Frame

FRAMES = [Frame(0x001, b"\x07"), Frame(0x041, bytes(range(8))), Frame(0x7F0, b""), Frame(0x2, b"x")]

Seen = tuple[int, bytes, bool, Any, int, bool]
"""What a raw python-can receiver sees of a message: id, data, is_rx, channel, dlc, extended."""


def _seen(message: can.Message | None) -> Seen | None:
    if message is None:
        return None
    return (
        message.arbitration_id,
        bytes(message.data),
        message.is_rx,
        message.channel,
        message.dlc,
        message.is_extended_id,
    )


def _exchange(channel: str, fast: bool, **bus_options: Any) -> dict[str, object]:
    """Frames both ways between an echoing transport, a plain one and a raw python-can bus on
    `channel`, and what each received, in order."""

    def transport(**options: Any) -> CanTransport:
        bus = can.Bus(interface="virtual", channel=channel, **bus_options, **options)
        return CanTransport(bus, fast_path=fast)

    echoing, plain = transport(receive_own_messages=True), transport()
    raw = can.Bus(interface="virtual", channel=channel, **bus_options)
    try:
        assert echoing.on_fast_path is fast and plain.on_fast_path is fast
        for frame in FRAMES:
            echoing.send(frame)
            plain.send(Frame(frame.arbitration_id + 1, frame.data[::-1]))
        raw.send(can.Message(arbitration_id=0x1234567, data=b"\x01", is_extended_id=True))
        raw.send(can.Message(arbitration_id=0x003, data=b"\x03", is_extended_id=False))
        received = {
            "echoing": [echoing.recv(0.0) for _ in range(2 * len(FRAMES) + 2)],
            "plain": [plain.recv(0.0) for _ in range(len(FRAMES) + 2)],
            "raw": [_seen(raw.recv(0.0)) for _ in range(2 * len(FRAMES) + 1)],
        }
        return {**received, "rejected": (echoing.rejected, plain.rejected)}
    finally:
        echoing.close()
        plain.close()
        raw.shutdown()


@pytest.mark.parametrize("queue_options", [{}, {"rx_queue_size": 32}], ids=["unbounded", "bounded"])
def test_the_fast_path_and_the_public_api_deliver_the_same_frames_in_the_same_order(
    queue_options: dict[str, Any],
) -> None:
    channel = f"t-{uuid.uuid4()}"
    fast = _exchange(channel, True, **queue_options)
    public = _exchange(channel, False, **queue_options)
    assert fast == public
    # Each transport gets the other's frames and the raw bus's classic one; the echoing one
    # gets its own as well, in the order sent; the extended frame is counted and skipped.
    mine = [
        f for frame in FRAMES for f in (frame, Frame(frame.arbitration_id + 1, frame.data[::-1]))
    ]
    assert fast["echoing"] == [*mine, Frame(0x003, b"\x03"), None]
    assert fast["plain"] == [*FRAMES, Frame(0x003, b"\x03"), None]
    assert fast["rejected"] == (1, 1)
    raw = fast["raw"]
    assert isinstance(raw, list) and raw[-1] is None
    assert [(r[0], r[1], r[2]) for r in raw[:-1]] == [
        (f.arbitration_id, f.data, True) for f in mine
    ]


def _echo_seen(channel: str, fast: bool) -> list[Seen | None]:
    """A message sent by a bus that receives its own, as that bus and another one see it."""
    echoing = can.Bus(interface="virtual", channel=channel, receive_own_messages=True)
    other = can.Bus(interface="virtual", channel=channel)
    try:
        path = fast_path(echoing)
        if fast:
            assert path is not None
            path.send(0x041, b"\x01\x02")
        else:
            echoing.send(can.Message(arbitration_id=0x041, data=b"\x01\x02", is_extended_id=False))
        return [_seen(echoing.recv(0.0)), _seen(other.recv(0.0)), _seen(echoing.recv(0.0))]
    finally:
        echoing.shutdown()
        other.shutdown()


def test_an_echoed_message_is_marked_sent_and_a_received_one_received_on_both_paths() -> None:
    channel = f"t-{uuid.uuid4()}"
    seen = _echo_seen(channel, True)
    assert seen == _echo_seen(channel, False)
    assert seen == [
        (0x041, b"\x01\x02", False, channel, 2, False),
        (0x041, b"\x01\x02", True, channel, 2, False),
        None,
    ]


def _closed_bus_errors(channel: str, fast: bool) -> tuple[str, str]:
    bus = can.Bus(interface="virtual", channel=channel)
    transport = CanTransport(bus, owns_bus=False, fast_path=fast)
    assert transport.on_fast_path is fast
    bus.shutdown()
    with pytest.raises(TransportError) as sending:
        transport.send(Frame(0x001, b"\x07"))
    with pytest.raises(TransportError) as receiving:
        transport.recv(0.0)
    return str(sending.value), str(receiving.value)


def test_a_bus_shut_down_under_either_path_is_the_same_transport_error() -> None:
    channel = f"t-{uuid.uuid4()}"
    fast = _closed_bus_errors(channel, True)
    assert fast == _closed_bus_errors(channel, False)
    assert all("closed" in message for message in fast)


@pytest.mark.parametrize("version", ["4.7.0", "4.2.1", "5.0.0", "4.10.0", "unknown"])
def test_a_python_can_outside_the_checked_versions_takes_the_public_api(
    version: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(can, "__version__", version)
    channel = f"t-{uuid.uuid4()}"
    a = CanTransport(can.Bus(interface="virtual", channel=channel))
    b = CanTransport(can.Bus(interface="virtual", channel=channel))
    try:
        assert not a.on_fast_path and not b.on_fast_path
        a.send(Frame(0x041, b"\x01"))
        assert b.recv(1.0) == Frame(0x041, b"\x01")
    finally:
        a.close()
        b.close()


def test_the_checked_versions_are_python_can_4_3_to_4_6() -> None:
    assert [in_checked_range(v) for v in ("4.3.0", "4.5.0", "4.6.1", "4.6.99rc1")] == [True] * 4
    assert [in_checked_range(v) for v in ("4.2.2", "4.7.0.dev1", "3.3.4", "", "v4.6")] == [
        False
    ] * 5
    assert in_checked_range(can.__version__), f"python-can {can.__version__} is not checked"


@pytest.mark.parametrize(
    "options",
    [
        {"preserve_timestamps": True},
        {"can_filters": [{"can_id": 0x041, "can_mask": 0x7FF, "extended": False}]},
    ],
    ids=["preserved-time-stamps", "receive-filters"],
)
def test_a_virtual_bus_the_fast_path_does_not_cover_takes_the_public_api(
    options: dict[str, Any],
) -> None:
    transport = CanTransport(can.Bus(interface="virtual", channel=f"t-{uuid.uuid4()}", **options))
    assert not transport.on_fast_path
    transport.close()


def test_a_virtual_bus_whose_attributes_are_not_as_checked_takes_the_public_api() -> None:
    bus = VirtualBus(channel=f"t-{uuid.uuid4()}")
    bus.receive_own_messages = 0  # type: ignore[assignment]  # an int where a bool was checked
    transport = CanTransport(bus)
    assert not transport.on_fast_path
    transport.close()


def test_other_interfaces_take_the_public_api() -> None:
    transport = CanTransport(_Bus())
    assert not transport.on_fast_path
    transport.close()


class _Bus(can.BusABC):
    def __init__(self) -> None:
        super().__init__(channel="stand-in")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False
