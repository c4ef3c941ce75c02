"""Bad input is counted and ignored: E2E rejections of TORQUE, unknown and malformed frames,
and random frames by the thousand, without the emulator ever raising."""

from __future__ import annotations

import random

import serial

from afsmc_hil.transport import SerialTransport
from firmware_protocol import (
    COMMAND_ID,
    SYNC_ID,
    TORQUE_ID,
    CommandCode,
    DriverState,
    Frame,
    Heartbeat,
    Torque,
    decode,
)
from firmware_protocol.ids import PARAM_REQUEST_BASE
from sim_device.emulator import RobotEmulator
from sim_device.lockstep import frame_pipe
from sim_device.pty_link import open_pty_link
from tests.helpers.emulator_rig import LEFT, RIGHT, config, encoders, heartbeats, lockstep_host


def test_each_kind_of_torque_rejection_is_counted_and_reported_in_the_heartbeat() -> None:
    with lockstep_host() as host:
        host.enable()  # SYNC 0, TORQUE 0 accepted
        host.sync()  # SYNC 1
        good = Torque(1, 0.1, 0.1).encode()
        host.send(Frame(TORQUE_ID, good.data[:5]))  # length
        host.send(Frame(TORQUE_ID, bytes([good.data[0] ^ 0x01]) + good.data[1:]))  # crc
        host.send(Torque(2, 0.1, 0.1))  # unexpected: cycle 1 expects counter 1
        host.send(good)  # accepted
        host.send(good)  # repeated
        [heartbeat] = heartbeats(host.command(LEFT, CommandCode.DISABLE), LEFT)
        e2e = host.emulator.drivers[LEFT].torque_e2e
        assert host.emulator.drivers[LEFT].commanded_torque_nm == 0.0  # disabled
    assert (e2e.accepted, e2e.length, e2e.crc, e2e.unexpected, e2e.repeated) == (2, 1, 1, 1, 1)
    assert e2e.rejected == 4
    assert heartbeat.torque_rejects == 4


def test_torque_before_any_sync_needs_only_a_fresh_counter() -> None:
    with lockstep_host() as host:
        host.command(0, CommandCode.ENABLE)
        for counter in (4, 5, 5, 9, 10):
            host.send(Torque(counter, 0.1, 0.1))
        host.messages()
        e2e = host.emulator.drivers[RIGHT].torque_e2e
    # 5 again repeats; 9 jumps by 4, more than the 3 a stream may lose, and resynchronises.
    assert (e2e.accepted, e2e.repeated, e2e.out_of_sequence) == (3, 1, 1)


def test_frames_that_are_not_for_the_drivers_are_counted_and_ignored() -> None:
    with lockstep_host() as host:
        host.send(Frame(0x7FF, b"\x01"))  # not a protocol identifier
        host.send(Frame(0x300, b""))
        host.send(Frame(0x0A0 + 9, bytes(8)))  # another node's HEARTBEAT
        host.send(Frame(PARAM_REQUEST_BASE + 9, bytes(8)))  # a request to another node
        host.send(Frame(SYNC_ID, b"\x01\x02"))  # SYNC of the wrong length
        host.send(Frame(COMMAND_ID, bytes([LEFT])))  # COMMAND too short
        host.send(Frame(COMMAND_ID, bytes([LEFT, 99])))  # no such command
        host.send(Frame(PARAM_REQUEST_BASE + LEFT, bytes([9] + [0] * 7)))  # no such operation
        replies = host.messages()
        counters = host.emulator.counters
    assert replies == []
    assert (counters.unknown_id, counters.not_for_drivers) == (2, 2)
    assert (counters.bad_length, counters.bad_value) == (2, 2)
    assert counters.syncs == 0
    assert counters.internal_errors == 0


_LENGTHS = {SYNC_ID: 1, COMMAND_ID: 2, TORQUE_ID: 6}


def _fuzz_frames(rng: random.Random, count: int) -> list[Frame]:
    """Random frames, most on the identifiers the drivers listen to, some garbled copies."""
    listened = [SYNC_ID, COMMAND_ID, TORQUE_ID, PARAM_REQUEST_BASE + LEFT, PARAM_REQUEST_BASE + 2]
    frames = []
    for _ in range(count):
        roll = rng.random()
        if roll < 0.6:
            arbitration_id = rng.choice(listened)
        elif roll < 0.8:
            arbitration_id = rng.randrange(0x0C0)
        else:
            arbitration_id = rng.randrange(0x800)
        length = _LENGTHS.get(arbitration_id, 8) if rng.random() < 0.7 else rng.randrange(9)
        frames.append(Frame(arbitration_id, bytes(rng.randrange(256) for _ in range(length))))
    return frames


def test_random_frames_never_make_the_emulator_raise_and_it_keeps_serving() -> None:
    rng = random.Random(20260101)
    host, device = frame_pipe()
    emulator = RobotEmulator(device, config(), lockstep=True)
    emulator.service()
    for frame in _fuzz_frames(rng, 20000):
        host.send(frame)
        if rng.random() < 0.05:
            emulator.service()
    emulator.service()
    counters = emulator.counters
    assert counters.internal_errors == 0
    assert counters.frames_received == 20000
    assert counters.unknown_id + counters.not_for_drivers + counters.bad_length > 1000
    # Whatever state the fuzz left them in, the drivers still answer a clean start-up.
    while host.recv(0.0) is not None:
        pass
    for command in (CommandCode.REBOOT, CommandCode.CLEAR_FAULTS, CommandCode.DISABLE):
        host.send(Frame(COMMAND_ID, bytes([0, command])))
    host.send(Frame(SYNC_ID, b"\x10"))
    emulator.service()
    replies = []
    while (reply := host.recv(0.0)) is not None:
        replies.append(decode(reply))
    assert {h.node_id for h in heartbeats(replies) if h.state is not DriverState.BOOT} == {1, 2}
    assert set(encoders(replies)) == {1, 2}


def test_garbage_on_the_serial_link_is_counted_and_skipped() -> None:
    device, path = open_pty_link()
    client = SerialTransport(serial.Serial(path, timeout=0))
    try:
        emulator = RobotEmulator(device, config(), lockstep=True)
        emulator.service()
        client.port.write(b"\x00\x13\x37garbage\x00\xff" * 3 + b"\x00")
        client.send(Frame(SYNC_ID, b"\x00"))
        emulator.service(0.5)
        emulator.service(0.05)
        replies = []
        while (frame := client.recv(0.2)) is not None:
            replies.append(decode(frame))
        counters = emulator.counters
    finally:
        client.close()
        device.close()
    assert set(encoders(replies)) == {1, 2}
    assert counters.serial_dropped >= 3
    assert isinstance(replies[0], Heartbeat)  # the boot heartbeats came first
