"""A third node on a `virtual` channel that only listens, and what it heard: the TORQUE and
COMMAND frames a bring-up command sent, and whether its motion ended safely."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from afsmc_hil.transport import Transport, open_transport
from firmware_protocol import (
    COMMAND_ID,
    TORQUE_ID,
    Command,
    CommandCode,
    DriverState,
    Frame,
    Torque,
)
from sim_device.emulator import RobotEmulator


@contextmanager
def listener(channel: str) -> Iterator[Transport]:
    """A third node on the bus that only listens."""
    transport = open_transport("virtual", channel)
    try:
        yield transport
    finally:
        transport.close()


def heard(transport: Transport) -> list[Frame]:
    frames = []
    while (frame := transport.recv(0.0)) is not None:
        frames.append(frame)
    return frames


def torques(frames: list[Frame]) -> list[Torque]:
    return [Torque.decode(f) for f in frames if f.arbitration_id == TORQUE_ID]


def commands(frames: list[Frame]) -> list[Command]:
    return [Command.decode(f) for f in frames if f.arbitration_id == COMMAND_ID]


def assert_stopped_safely(frames: list[Frame], emulator: RobotEmulator, node_id: int) -> None:
    sent = torques(frames)
    assert any(t.left_nm != 0.0 for t in sent), "the wheel was never driven"
    assert (sent[-1].left_nm, sent[-1].right_nm) == (0.0, 0.0)
    assert Command(node_id, CommandCode.DISABLE) in commands(frames)
    last_disable = max(i for i, f in enumerate(frames) if f.arbitration_id == COMMAND_ID)
    after = torques(frames[last_disable:])
    assert after and all(t.left_nm == t.right_nm == 0.0 for t in after)
    assert emulator.drivers[node_id].state is DriverState.IDLE
