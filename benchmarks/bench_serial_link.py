"""What a frame costs on the serial link, part by part: the framing against the pty it crosses.

    .venv/bin/python benchmarks/bench_serial_link.py [--rounds 7]

Prints, per frame (best of `--rounds` rounds of 20000 each, a figure of the machine at rest):
- the framing alone: `encode_serial` of a SYNC and of a TORQUE, and `SerialDecoder.feed` of an
  ENCODER's packet (COBS, CRC-16 and the frame object: the allocations each frame makes);
- one frame across a pty: `SerialTransport.send` on one side, `recv` on the other, framing
  included;
- a SYNC sent after a 1 ms sleep, as the real-time loop sends it, its reader a process that
  polls the pty on another CPU (as `afsmc-sim --spin` does): `SerialTransport.send` against
  its framing alone (`encode_serial`) and a bare `os.write` of the same packet, taken in turn,
  their medians and p99s (`--samples`).
The framing's share of a frame's cost over the pty is what framing without allocations could
save at most; the send after a sleep against the bare write, what the link's Python side adds
to the kernel's work when the CPU comes back cold. Asserts nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import signal
import time
import timeit
from collections.abc import Callable, Mapping

import numpy as np
import serial

from afsmc_hil.transport import SerialTransport
from firmware_protocol import (
    Encoder,
    EncoderStatus,
    Frame,
    SerialDecoder,
    Sync,
    Torque,
    encode_serial,
)
from sim_device.pty_link import open_pty_link

NUMBER = 20_000


def best_us(run: Callable[[], object], rounds: int, number: int = NUMBER) -> float:
    """The best round's time per call, in microseconds."""
    return min(timeit.repeat(run, number=number, repeat=rounds)) / number * 1e6


def _poll_forever(fd: int) -> None:
    """The reader of the pty's other end: read whatever is there, at once, until killed."""
    while True:
        with contextlib.suppress(BlockingIOError):
            os.read(fd, 4096)


def after_sleep_us(
    sends: Mapping[str, Callable[[], object]], samples: int
) -> dict[str, np.ndarray]:
    """Each of `sends` timed right after a 1 ms sleep, `samples` times, taken in turn."""
    times: dict[str, list[int]] = {name: [] for name in sends}
    perf = time.perf_counter_ns
    for _ in range(samples):
        for name, send in sends.items():
            time.sleep(0.001)
            start = perf()
            send()
            times[name].append(perf() - start)
    return {name: np.array(values) / 1e3 for name, values in times.items()}


def cold_sends(host: SerialTransport, device_fd: int, sync: Frame, samples: int) -> None:
    """A SYNC through `SerialTransport.send` against the bare write of its packet, after a
    sleep, the pty's other end read by a polling process on the last CPU."""
    cpus = sorted(os.sched_getaffinity(0))
    reader = os.fork()
    if reader == 0:  # the child: the device's end, on a CPU of its own where there are two
        os.sched_setaffinity(0, {cpus[-1]})
        _poll_forever(device_fd)
    policy = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        if len(cpus) >= 2:
            os.sched_setaffinity(0, set(cpus[:-1]))
        with contextlib.suppress(OSError):  # the loop's default policy, where allowed
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(80))
        fifo = os.sched_getscheduler(0) == os.SCHED_FIFO
        print(f"after a sleep: {'SCHED_FIFO 80' if fifo else 'not SCHED_FIFO (not allowed)'}")
        fd, packet = host.port.fileno(), encode_serial(sync)
        host.send(sync)  # the lead delimiter goes with the first packet only
        sends = {
            "SerialTransport.send": lambda: host.send(sync),
            "encode_serial": lambda: encode_serial(sync),
            "os.write": lambda: os.write(fd, packet),
        }
        for name, us in after_sleep_us(sends, samples).items():
            print(
                f"{name + ' after a 1 ms sleep':34} {np.median(us):7.2f} us median, "
                f"{np.percentile(us, 99):7.2f} us p99"
            )
    finally:
        os.kill(reader, signal.SIGKILL)
        os.waitpid(reader, 0)
        os.sched_setaffinity(0, set(cpus))
        os.sched_setscheduler(0, *policy)


def _encoder() -> Frame:
    return Encoder(1, 3, 1234, 1.5, EncoderStatus.ENABLED).encode()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7, help="rounds of each part (default 7)")
    parser.add_argument(
        "--samples", type=int, default=3000, help="sends after a sleep, of each kind (default 3000)"
    )
    args = parser.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}, "
        f"{os.cpu_count()} CPUs; best of {args.rounds} rounds of {NUMBER}"
    )
    sync, torque = Sync(3).encode(), Torque(3, 0.1, -0.2).encode()
    packet = encode_serial(_encoder())
    decoder = SerialDecoder()
    framing = {
        "encode_serial(SYNC)": lambda: encode_serial(sync),
        "encode_serial(TORQUE)": lambda: encode_serial(torque),
        "SerialDecoder.feed(ENCODER)": lambda: decoder.feed(packet),
    }
    for name, run in framing.items():
        print(f"{name:34} {best_us(run, args.rounds):7.2f} us")
    device, path = open_pty_link()
    host = SerialTransport(serial.Serial(path, timeout=0))
    try:

        def across() -> None:
            host.send(sync)
            device.recv(1.0)

        across_us = best_us(across, args.rounds)
        frame_us = best_us(framing["encode_serial(SYNC)"], args.rounds) + best_us(
            framing["SerialDecoder.feed(ENCODER)"], args.rounds
        )
        print(
            f"{'one SYNC across the pty':34} {across_us:7.2f} us, of which the framing "
            f"(encode + decode) {frame_us:.2f} us, {frame_us / across_us:.0%}"
        )
        cold_sends(host, device.port.fileno(), sync, args.samples)
    finally:
        host.close()
        device.close()


if __name__ == "__main__":
    main()
