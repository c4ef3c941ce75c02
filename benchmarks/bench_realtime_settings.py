"""What each real-time setting buys: the daemon's runs with config/example.toml's settings, and
with one of them changed at a time, taken in turn.

    python benchmarks/bench_realtime_settings.py [--seconds 5] [--rounds 4]
        [--cases virtual:1000,pty:1000,pty:200]

Each round runs every variant once on every case (set-up and rate: `virtual`, the emulator in
a thread of the daemon's process; `pty`, `afsmc-sim --serial-pty` in its own process), the log
on, the variants in turn, so that a machine whose speed changes by the minute slows them
alike; cyclictest measures the machine's wake-up latency once a round per rate. The variants:
the shipped settings (SCHED_FIFO 80, memory locked, GC frozen and collected between cycles, no
spin, `afsmc-sim --spin` over the pty), and each of: no SCHED_FIFO, memory not locked, Python's
own GC, `loop.realtime.spin = 0.8`, the pty's emulator without `--spin`. Printed per variant and
case: runs whole (DONE) of those run, the medians of the compute p99 and of the wake-up p99 over
cyclictest's p99, and the compute p99 as a multiple of the hot cycle's median (timed first, as
`bench_daemon.py` does). Uses `bench_daemon.py`'s runs; about 90 s a round with the defaults.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

import bench_daemon as daemon


@dataclass(frozen=True)
class Variant:
    name: str
    fifo: int = int(daemon.SHIPPED["fifo_priority"])
    lock_memory: bool = bool(daemon.SHIPPED["lock_memory"])
    gc: str = str(daemon.SHIPPED["gc"])
    spin: float = 0.0
    sim_spin: bool = True


VARIANTS = (
    Variant("shipped"),
    Variant("no SCHED_FIFO", fifo=0),
    Variant("memory not locked", lock_memory=False),
    Variant("gc normal", gc="normal"),
    Variant("spin 0.8", spin=0.8),
    Variant("emulator sleeps", sim_spin=False),
)


@dataclass
class Tally:
    whole: int = 0
    runs: int = 0
    compute_us: list[float] = field(default_factory=list)
    wake_ratio: list[float] = field(default_factory=list)


def run_once(variant: Variant, setup: str, rate_hz: float, seconds: float) -> dict[str, Any]:
    """One run with `variant`'s settings, the log on."""
    daemon.SPIN, daemon.SIM_SPIN = variant.spin, variant.sim_spin
    daemon.LOCK_MEMORY, daemon.GC_MODE = variant.lock_memory, variant.gc
    runner = daemon.run_virtual if setup == "virtual" else daemon.run_pty
    return runner(rate_hz, seconds, True, variant.fifo, False)


def parse_cases(text: str) -> list[tuple[str, float]]:
    cases = []
    for item in text.split(","):
        setup, _, rate = item.partition(":")
        if setup not in ("virtual", "pty") or not rate:
            raise SystemExit(f"--cases: expected SETUP:RATE (virtual or pty), got {item!r}")
        cases.append((setup, float(rate)))
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each run")
    parser.add_argument("--rounds", type=int, default=4, help="runs of each variant and case")
    parser.add_argument(
        "--cases", default="virtual:1000,pty:1000,pty:200", help="SETUP:RATE, comma-separated"
    )
    args = parser.parse_args()
    cases = parse_cases(args.cases)
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) >= 2:
        daemon.DAEMON_CPUS.update(cpus[:-1])
        daemon.EMULATOR_CPUS.add(cpus[-1])
    _, _, hot_us = daemon.cycle_after_pause_us(daemon._busy_wait)
    print(
        f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}; "
        f"{args.rounds} rounds of {args.seconds:g} s runs, log on; hot cycle {hot_us:.1f} us"
    )
    tallies = {(v.name, case): Tally() for v in VARIANTS for case in cases}
    for round_index in range(args.rounds):
        run_round(round_index, cases, args.seconds, tallies)
    print_table(tallies, hot_us)


def run_round(
    round_index: int,
    cases: list[tuple[str, float]],
    seconds: float,
    tallies: dict[tuple[str, tuple[str, float]], Tally],
) -> None:
    """cyclictest at each rate, then every variant once on every case."""
    reference = {
        rate: daemon.cyclictest(int(1e6 / rate), seconds, daemon.SHIPPED["fifo_priority"])
        for rate in sorted({rate for _, rate in cases})
    }
    print(
        f"round {round_index + 1}: cyclictest p99 "
        + ", ".join(f"{r['p99_us']:.0f} us at {rate:g} Hz" for rate, r in reference.items()),
        flush=True,
    )
    for variant in VARIANTS:
        for setup, rate in cases:
            if setup != "pty" and not variant.sim_spin:
                continue  # the in-process emulator never spins
            t = run_once(variant, setup, rate, seconds)
            tally = tallies[(variant.name, (setup, rate))]
            tally.runs += 1
            tally.whole += t["state"] == "DONE"
            tally.compute_us.append(float(t["compute_p99_us"]))
            cyc = reference[rate]["p99_us"]
            tally.wake_ratio.append(t["jitter_p99_us"] / cyc if cyc else float("inf"))
            time.sleep(0.5)


def print_table(tallies: dict[tuple[str, tuple[str, float]], Tally], hot_us: float) -> None:
    print("variant             case          whole  compute_p99_us  of_hot  wake_p99/cyclictest")
    for (name, (setup, rate)), tally in tallies.items():
        if not tally.runs:
            continue
        compute = statistics.median(tally.compute_us)
        print(
            f"{name:19} {setup:>7} {rate:5.0f}  {tally.whole:2d}/{tally.runs:<2d} "
            f"{compute:15.0f} {compute / hot_us:7.1f} {statistics.median(tally.wake_ratio):20.2f}"
        )


if __name__ == "__main__":
    main()
