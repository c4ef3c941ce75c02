"""Frames through python-can's virtual bus with `virtual_bus_fast_path` on and off.

    .venv/bin/python benchmarks/bench_virtual_bus.py [--repeat N]

Three figures, each with the fast path and with the public API (`bus.send`, `bus.recv`) in the
same run, the two taken in turn and the best of `--repeat` kept:
- frames per second through a pair of transports on one channel (send one, receive it);
- lockstep periods per second of a host and the emulator on the bus (bench_emulator's cycle:
  SYNC, two ENCODERs and TRUE_POSE, TORQUE), at 200 Hz and 1 kHz;
- the wall time of a whole daemon run on the emulator, paper-circle's 20 s in lockstep with
  no log (the demo's run; the public path as on a python-can outside the checked range).
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import time
import timeit
import uuid
from collections.abc import Callable, Iterator

import can
from bench_emulator import serve_cycles

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.transport import CanTransport, virtual_bus_fast_path
from firmware_protocol import Frame

HOPS = 20000


def transport_pair(fast: bool) -> tuple[CanTransport, CanTransport]:
    channel = f"bench-{uuid.uuid4()}"
    a, b = (
        CanTransport(can.Bus(interface="virtual", channel=channel), fast_path=fast)
        for _ in range(2)
    )
    assert a.on_fast_path is fast and b.on_fast_path is fast
    return a, b


def frames_per_s(fast: bool) -> float:
    """Frames per second, each sent by one transport and received by the other."""
    sender, receiver = transport_pair(fast)
    frame = Frame(0x041, bytes(8))
    send, recv = sender.send, receiver.recv
    try:

        def hops() -> None:
            for _ in range(HOPS):
                send(frame)
                recv(0.0)

        return HOPS / min(timeit.repeat(hops, number=1, repeat=3))
    finally:
        sender.close()
        receiver.close()


@contextlib.contextmanager
def public_api_only() -> Iterator[None]:
    """Every transport built inside takes the public path, as with an unchecked python-can."""
    found = virtual_bus_fast_path.fast_path
    virtual_bus_fast_path.fast_path = lambda bus: None
    try:
        yield
    finally:
        virtual_bus_fast_path.fast_path = found


def daemon_run_s() -> float:
    """Wall seconds of one lockstep daemon run of paper-circle (20 s, 4000 cycles), no log."""
    config = config_for_scenario("paper-circle", bus={"interface": "virtual"})
    start_s = time.perf_counter()
    run = run_on_emulator(config)
    elapsed_s = time.perf_counter() - start_s
    if run.result.exit_code != 0:
        raise RuntimeError(f"the run failed: {run.result.message}")
    return elapsed_s


def best_of(
    repeat: int, measure: Callable[[bool], float], better: Callable[[list[float]], float]
) -> dict[bool, float]:
    """The best figure of `measure(fast)` over `repeat` turns of on and off in alternation."""
    figures: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(repeat):
        for fast in (True, False):
            figures[fast].append(measure(fast))
    return {fast: better(values) for fast, values in figures.items()}


def _gain(fast: float, public: float) -> str:
    return f"fast path {fast:8.0f}, public API {public:8.0f}: x{fast / public:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="turns of each figure (default 5)")
    args = parser.parse_args()
    print(
        f"{platform.python_implementation()} {platform.python_version()}, python-can "
        f"{can.__version__}, best of {args.repeat}"
    )
    hops = best_of(args.repeat, frames_per_s, max)
    print(f"frames/s through a transport pair:   {_gain(hops[True], hops[False])}")
    for rate_hz in (200.0, 1000.0):

        def periods_per_s(fast: bool, rate_hz: float = rate_hz) -> float:
            elapsed_s, _in_service_s = serve_cycles(lambda: transport_pair(fast), rate_hz, 5000)
            return 5000 / elapsed_s

        periods = best_of(args.repeat, periods_per_s, max)
        print(
            f"lockstep periods/s at {rate_hz:4g} Hz:       {_gain(periods[True], periods[False])}"
        )

    def run_s(fast: bool) -> float:
        if fast:
            return daemon_run_s()
        with public_api_only():
            return daemon_run_s()

    runs = best_of(args.repeat, run_s, min)
    print(
        f"daemon run of paper-circle (4000 cycles): fast path {runs[True]:.3f} s, public API "
        f"{runs[False]:.3f} s: {4000 / runs[True]:.0f} against {4000 / runs[False]:.0f} "
        f"cycles/s, x{runs[False] / runs[True]:.2f}"
    )


if __name__ == "__main__":
    main()
