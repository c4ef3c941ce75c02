"""A host for the emulator tests: the emulator on a fresh python-can `virtual` channel, and the
frames a daemon would send and read on the other end, one lockstep cycle at a time."""

from __future__ import annotations

import dataclasses
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

from afsmc_hil.config.emulation import Faults
from afsmc_hil.config.scenario import Scenario, load_scenario
from afsmc_hil.transport import CanTransport, Transport, open_transport
from firmware_protocol import (
    Command,
    CommandCode,
    Encoder,
    Fault,
    Frame,
    Heartbeat,
    Message,
    ParamResponse,
    ParamStatus,
    ProtocolError,
    Sync,
    Torque,
    TruePose,
    decode,
    read_request,
    write_request,
)
from sim_device.emulator import EmulatorConfig, RobotEmulator
from tests.helpers.waiting import WAIT_S

LEFT, RIGHT = 1, 2
"""The default node ids of the left and right drivers."""

M = TypeVar("M")


def scenario(**changes: Any) -> Scenario:
    """The paper-circle scenario with some fields replaced."""
    return dataclasses.replace(load_scenario("paper-circle"), **changes)


def config(base: Scenario | None = None, **changes: Any) -> EmulatorConfig:
    """An emulator configuration of `base` (paper-circle) with some fields replaced."""
    made = EmulatorConfig.from_scenario(base if base is not None else scenario())
    return dataclasses.replace(made, **changes)


def faults(**knobs: Any) -> Faults:
    return Faults(**knobs)


class Host:
    """The host end of the bus: sends what a daemon sends, reads what the drivers reply."""

    def __init__(self, transport: CanTransport, emulator: RobotEmulator) -> None:
        self.transport = transport
        self.emulator = emulator
        self.sync_index = 0
        self.last: list[Message] = []
        """Every message of the last exchange."""

    def send(self, message: Message | Frame) -> None:
        self.transport.send(message if isinstance(message, Frame) else message.encode())

    def frames(self) -> list[Frame]:
        """Let the emulator handle what was sent, then every frame it sent back."""
        self.emulator.service()
        received = []
        while (frame := self.transport.recv(0.0)) is not None:
            received.append(frame)
        return received

    def messages(self, *, strict: bool = True) -> list[Message]:
        """The messages of `frames()`, kept in `last` too; `strict=False` skips undecodable ones."""
        self.last = []
        for frame in self.frames():
            try:
                self.last.append(decode(frame))
            except ProtocolError:
                if strict:
                    raise
        return self.last

    def sync(self, torque: tuple[float, float] | None = None) -> list[Message]:
        """One lockstep cycle: SYNC k, the replies, then (left, right) TORQUE k if given."""
        k = self.sync_index
        self.sync_index += 1
        self.send(Sync(k & 0xFF))
        replies = self.messages()
        if torque is not None:
            self.send(Torque(k & 0x0F, torque[0], torque[1]))
        return replies

    def cycles(self, count: int, torque: tuple[float, float] | None = None) -> list[Message]:
        """`count` cycles; every message received, in order."""
        received: list[Message] = []
        for _ in range(count):
            received += self.sync(torque)
        return received

    def command(self, node_id: int, command: CommandCode) -> list[Message]:
        self.send(Command(node_id, command))
        return self.messages()

    def enable(self) -> None:
        """Both drivers ENABLED, then one cycle with zero torque so that the watchdog is fed."""
        self.command(0, CommandCode.ENABLE)
        self.sync((0.0, 0.0))

    def read(self, node_id: int, name: str) -> ParamResponse:
        """The answer to a READ; the other messages that came with it are in `last`."""
        self.send(read_request(node_id, name))
        return one(ParamResponse, self.messages())

    def write(self, node_id: int, name: str, value: object) -> ParamResponse:
        """The answer to a WRITE; the other messages that came with it are in `last`."""
        self.send(write_request(node_id, name, value))
        return one(ParamResponse, self.messages())

    def write_ok(self, node_id: int, name: str, value: object) -> None:
        response = self.write(node_id, name, value)
        assert response.status is ParamStatus.OK, response


def only(kind: type[M], messages: list[Message], node_id: int | None = None) -> list[M]:
    """The messages of one type (and one node, for per-driver messages)."""
    return [
        m
        for m in messages
        if isinstance(m, kind) and (node_id is None or getattr(m, "node_id", None) == node_id)
    ]


def one(kind: type[M], messages: list[Message], node_id: int | None = None) -> M:
    found = only(kind, messages, node_id)
    assert len(found) == 1, f"expected one {kind.__name__}, got {messages}"
    return found[0]


def encoders(messages: list[Message]) -> dict[int, Encoder]:
    """ENCODER frames of one cycle by node id."""
    return {m.node_id: m for m in only(Encoder, messages)}


def heartbeats(messages: list[Message], node_id: int | None = None) -> list[Heartbeat]:
    return only(Heartbeat, messages, node_id)


def faults_of(messages: list[Message], node_id: int | None = None) -> list[Fault]:
    return only(Fault, messages, node_id)


def true_poses(messages: list[Message]) -> list[TruePose]:
    return only(TruePose, messages)


@contextmanager
def lockstep_host(emulator_config: EmulatorConfig | None = None) -> Iterator[Host]:
    """A host and a lockstep emulator on a fresh virtual channel, powered on and drained."""
    channel = f"sim-{uuid.uuid4()}"
    host_end = open_transport("virtual", channel)
    device_end = open_transport("virtual", channel)
    assert isinstance(host_end, CanTransport)
    try:
        emulator = RobotEmulator(device_end, emulator_config or config(), lockstep=True)
        host = Host(host_end, emulator)
        host.messages(strict=False)  # the boot heartbeats, kept in host.last
        yield host
    finally:
        host_end.close()
        device_end.close()


def received_now(transport: Transport) -> list[Message]:
    """The frames waiting on `transport` now, decoded."""
    received = []
    while (frame := transport.recv(0.0)) is not None:
        received.append(decode(frame))
    return received


def received_for(transport: Transport, duration_s: float) -> list[Message]:
    """Every frame received for `duration_s` of wall time, decoded."""
    received = []
    end_s = time.monotonic() + duration_s
    while (left_s := end_s - time.monotonic()) > 0:
        frame = transport.recv(left_s)
        if frame is not None:
            received.append(decode(frame))
    return received


def received_until(
    transport: Transport, done: Callable[[list[Message]], bool], timeout_s: float = WAIT_S
) -> list[Message]:
    """Every frame received until `done(received)` holds or `timeout_s` of wall time passed,
    decoded."""
    received: list[Message] = []
    end_s = time.monotonic() + timeout_s
    while not done(received) and (left_s := end_s - time.monotonic()) > 0:
        frame = transport.recv(left_s)
        if frame is not None:
            received.append(decode(frame))
    return received
