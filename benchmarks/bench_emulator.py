"""Lockstep throughput of the emulator with its plant: control periods served per wall second.

    .venv/bin/python benchmarks/bench_emulator.py [--cycles N] [--repeat N]

A host in one thread drives a lockstep `RobotEmulator` through a `PumpedTransport`, as the
daemon does in lockstep: each cycle sends SYNC, reads both ENCODER frames and TRUE_POSE, and
sends a TORQUE frame whose torques change every cycle (so the current loop never settles).
Measured on python-can's `virtual` interface and on the in-process `frame_pipe`, at the
paper-circle rate (200 Hz: five 1 ms physics substeps per period) and at 1 kHz (one substep).

The goal (>= 20000 periods/s on the virtual bus) is about the emulator: the periods it can
serve is one over the wall time it spends per period in `service()`, which includes its own
side of the bus (receiving SYNC and TORQUE, sending ENCODERs and TRUE_POSE). The host's side
(its sends and receives, the benchmark's loop) is the daemon's cost in a real run and is
printed next to it as the pair's throughput ("with the host"). The breakdown says where a
period's time goes: the bus (python-can's virtual interface: a message for each frame and each
receiver), the plant, and the rest of the emulator and host. Each figure is the best of
`--repeat` runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import platform
import time
import timeit
import uuid
from collections.abc import Callable

from afsmc_hil.config.scenario import load_scenario
from afsmc_hil.transport import Transport, open_transport
from firmware_protocol import Command, CommandCode, Frame, Sync, Torque
from sim_device.emulator import EmulatorConfig, RobotEmulator
from sim_device.lockstep import PumpedTransport, frame_pipe
from sim_device.plant import Plant

SCENARIO = "paper-circle"
GOAL_PERIODS_PER_S = 20000


def serve_cycles(
    make_link: Callable[[], tuple[Transport, Transport]], rate_hz: float, cycles: int
) -> tuple[float, float]:
    """Wall seconds to serve `cycles` lockstep periods at `rate_hz` over a fresh link, and the
    part of them spent in the emulator's `service()`."""
    scenario = dataclasses.replace(load_scenario(SCENARIO), control_rate_hz=rate_hz)
    host_end, device_end = make_link()
    try:
        emulator = RobotEmulator(device_end, EmulatorConfig.from_scenario(scenario), lockstep=True)
        in_service_s = 0.0

        def pump() -> None:
            nonlocal in_service_s
            started_s = time.perf_counter()
            emulator.service()
            in_service_s += time.perf_counter() - started_s

        link = PumpedTransport(host_end, pump)
        while link.recv(0.0) is not None:  # the boot heartbeats
            pass
        link.send(Command(0, CommandCode.ENABLE).encode())
        while link.recv(0.0) is not None:
            pass
        torques = [0.2 * math.sin(0.01 * k) for k in range(256)]
        every = emulator.config.true_pose_every
        recv, send = link.recv, link.send
        start_s = time.perf_counter()
        for k in range(cycles):
            send(Sync(k & 0xFF).encode())
            replies = 0
            expected = 3 if k % every == 0 else 2  # two ENCODERs, TRUE_POSE at <= 200 Hz
            while replies < expected:  # (heartbeats come on top)
                frame = recv(0.0)
                if frame is None:
                    raise RuntimeError(f"cycle {k}: the emulator did not answer")
                if frame.arbitration_id < 0x0A0 or frame.arbitration_id == 0x7F0:
                    replies += 1
            tau_nm = torques[k & 0xFF]
            send(Torque(k & 0x0F, tau_nm, -tau_nm).encode())
        elapsed_s = time.perf_counter() - start_s
        e2e = emulator.drivers[1].torque_e2e
        if e2e.accepted != cycles - 1 or emulator.counters.internal_errors:  # last one pending
            raise RuntimeError(f"the run went wrong: {e2e}, {emulator.counters}")
        return elapsed_s, in_service_s
    finally:
        host_end.close()
        device_end.close()


def virtual_link() -> tuple[Transport, Transport]:
    channel = f"bench-{uuid.uuid4()}"
    return open_transport("virtual", channel), open_transport("virtual", channel)


def pipe_link() -> tuple[Transport, Transport]:
    return frame_pipe()


def virtual_frame_us(repeat: int) -> float:
    """One frame sent and received over python-can's virtual interface, in microseconds."""
    sender, receiver = virtual_link()
    frame = Frame(0x041, bytes(8))
    try:

        def hop() -> None:
            sender.send(frame)
            receiver.recv(0.0)

        return min(timeit.repeat(hop, number=5000, repeat=repeat)) / 5000 * 1e6
    finally:
        sender.close()
        receiver.close()


def empty_recv_us(repeat: int) -> float:
    """An empty, non-waiting receive on python-can's virtual interface, in microseconds."""
    sender, receiver = virtual_link()
    try:
        return min(timeit.repeat(lambda: receiver.recv(0.0), number=5000, repeat=repeat)) * 200
    finally:
        sender.close()
        receiver.close()


def plant_step_us(repeat: int) -> float:
    """One 1 ms physics substep (Plant.step with a varying torque), in microseconds."""
    plant = Plant(load_scenario(SCENARIO).plant)
    step = plant.step

    def substeps() -> None:
        for i in range(1000):
            step(0.001, 0.1 + 1e-5 * i, 0.1)

    return min(timeit.repeat(substeps, number=1, repeat=repeat)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=20000, help="periods per run")
    parser.add_argument("--repeat", type=int, default=5, help="runs per figure (default 5)")
    args = parser.parse_args()
    print(
        f"{platform.python_implementation()} {platform.python_version()}, {SCENARIO}, "
        f"{args.cycles} periods per run, best of {args.repeat}"
    )
    yardstick_s = min(timeit.repeat("sum(range(1000))", number=1000, repeat=7)) / 1000
    print(f"yardstick: sum(range(1000)) takes {yardstick_s * 1e6:.1f} us")
    per_period_us: dict[tuple[str, float], tuple[float, float]] = {}
    for link_name, make_link in (("virtual bus", virtual_link), ("frame pipe", pipe_link)):
        for rate_hz in (200.0, 1000.0):
            runs = [serve_cycles(make_link, rate_hz, args.cycles) for _ in range(args.repeat)]
            best_s = min(elapsed_s for elapsed_s, _ in runs)
            best_service_s = min(in_service_s for _, in_service_s in runs)
            per_period_us[(link_name, rate_hz)] = (
                best_s / args.cycles * 1e6,
                best_service_s / args.cycles * 1e6,
            )
            capacity = args.cycles / best_service_s
            verdict = "meets" if capacity >= GOAL_PERIODS_PER_S else "misses"
            print(
                f"{link_name:>11}, {rate_hz:6g} Hz: emulator {capacity:6.0f} periods/s "
                f"({best_service_s / args.cycles * 1e6:5.1f} us each, its bus I/O included; "
                f"{verdict} the {GOAL_PERIODS_PER_S} goal); with the host "
                f"{args.cycles / best_s:6.0f} periods/s"
            )
    frame_us = virtual_frame_us(args.repeat)
    empty_us = empty_recv_us(args.repeat)
    step_us = plant_step_us(args.repeat)
    bus_total_us, _ = per_period_us[("virtual bus", 200.0)]
    pipe_total_us, pipe_service_us = per_period_us[("frame pipe", 200.0)]
    print("\nwhere one 200 Hz period goes:")
    print(
        f"  python-can virtual bus: {bus_total_us - pipe_total_us:.1f} us (virtual bus less "
        f"frame pipe); alone, 5 frames x {frame_us:.1f} us + 2 empty receives x "
        f"{empty_us:.1f} us = {5 * frame_us + 2 * empty_us:.1f} us"
    )
    print(
        f"  emulator service(): {pipe_service_us:.1f} us, of which the plant is 5 substeps x "
        f"{step_us:.2f} us = {5 * step_us:.1f} us"
    )
    print(f"  host side of the benchmark: {pipe_total_us - pipe_service_us:.1f} us")


if __name__ == "__main__":
    main()
