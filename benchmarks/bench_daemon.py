"""Real-time loop timing of the daemon at 200 Hz and 1 kHz, next to cyclictest on this machine.

    python benchmarks/bench_daemon.py [--seconds 10] [--fifo 80] [--spin 0] [--rates 200,1000]
        [--repeat 1] [--live] [--no-lock-memory] [--gc normal] [--no-sim-spin]
        [--keep-faulted DIR]

For each rate it runs the daemon on the wall clock against the emulator, in two set-ups:
- `virtual`: python-can's in-process virtual bus, the emulator in a thread of the same process
  (what `afsmc-hil demo --realtime` does: the two take turns under one interpreter lock, on
  one CPU, and the log writer runs on the others);
- `pty`: `afsmc-sim --serial-pty` in its own process, the daemon over the protocol's serial
  framing (the same separation as a robot's drivers, without a CAN bus on this kernel);
each with the run log on and off, with config/example.toml's real-time settings (SCHED_FIFO
priority, memory locked, GC frozen). cyclictest (Debian's rt-tests) measures the machine's own
wake-up latency at the same interval and scheduling policy. With two CPUs or more (`--pin`, the
default) the pty's emulator runs on the last CPU and the daemon, its log writer and cyclictest
on the others: a robot's drivers are hardware of their own, and an emulator that shares a CPU
with the log writer, or with the loop, answers late (over the pty the two processes do not take
turns as the threads of one process do). Printed: wake-up lateness p99 and
max of the daemon and of cyclictest, their ratio, the daemon's compute p99, and how much the log
changes the p99s of wake-up and compute (log on against off, same set-up and rate). Each row
also gives the compute p99 as a share of the period (`of_T`) and as a multiple of the hot
cycle's median (`of_hot`, the last figure of the first line, taken in the same run), the
sends' part of the compute time (`send_p99`, the summary's `send_p99_us`), and the p99 of the
loop's own work after a 1 ms sleep without any bus, timed right before the run (`cold_p99`:
what these minutes do to any cycle that follows a sleep) with the compute p99 as a multiple of
it (`of_cold`), and the share of the machine's CPU time the hypervisor gave to other machines
during the run (`steal`, from /proc/stat: a virtual machine's stalls); and each set-up and rate
how many of its runs went whole (DONE). Over the pty
the emulator runs with `afsmc-sim --spin` (`--no-sim-spin`: without), polling its link as
firmware answers at once, and `reads` gives the daemon's reads of the link per cycle (its
reader's wake-ups, from the summary's `serial_reads`). A run that does not end DONE prints
its fault's message on the line below its row; with `--keep-faulted DIR` its log and config
are kept under DIR, for `afsmc-analyze frames` to show what ended it.

With `--live` the runs compare the live view on against off instead, the log on in both: on,
the log's writer serves the Foxglove WebSocket live view and `live_subscriber.py`, in its own
process (on the last CPU with two or more, as a viewer on another machine), subscribes to
every channel; the change printed is then live on against off.

At 1 kHz run it with `--spin 0.8` as well (`loop.realtime.spin`): a loop CPU that hardly idles
keeps its caches, where an idle CPU of a virtual machine loses them.

First it times the loop's own work for one cycle (SYNC and TORQUE encoded, odometry, AFSMC step,
on a recorded run's inputs) right after a 1 ms sleep, after a 1 ms busy-wait, and right after
another cycle: where a CPU that sleeps loses its caches (a virtual machine whose idle CPU goes
back to the host), the first figure is what each real-time cycle pays.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from bench_control import recorded_inputs

from afsmc_hil.compiled import core_build
from afsmc_hil.config.daemon import DaemonConfig, config_for_scenario, parse_config
from afsmc_hil.config.scenario import load_scenario
from afsmc_hil.core.controllers import make_controller
from afsmc_hil.core.odometry import Odometry
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.daemon.clock import MonotonicClock
from afsmc_hil.emulation.harness import EmulatorRun, run_on_emulator
from afsmc_hil.runlog.files import open_run_log
from firmware_protocol import Sync, Torque
from sim_device.sensors import EncoderReading

BIN = Path(sys.executable).parent
SHIPPED = tomllib.loads(
    (Path(__file__).resolve().parents[1] / "config" / "example.toml").read_text(encoding="utf-8")
)["loop"]["realtime"]
"""config/example.toml's real-time table: the runs use its priority, memory lock and GC mode."""


def cyclictest(interval_us: int, seconds: float, fifo: int) -> dict[str, float]:
    """p99 and max wake-up latency in us from cyclictest's histogram."""
    exe = shutil.which("cyclictest")
    if exe is None:
        raise SystemExit("cyclictest not found: apt-get install rt-tests")
    loops = int(seconds * 1e6 / interval_us)
    cmd = [exe, "-q", "-m", "-t1", f"-i{interval_us}", f"-l{loops}", "-h20000"]
    if DAEMON_CPUS:
        cmd.append(f"-a{','.join(str(cpu) for cpu in sorted(DAEMON_CPUS))}")
    if fifo:
        cmd.append(f"-p{fifo}")
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    hist: list[tuple[int, int]] = []
    maximum = 0.0
    for line in out.splitlines():
        if line.startswith("# Max Latencies"):
            maximum = float(line.split(":")[1].split()[0])
        elif line and not line.startswith("#"):
            fields = line.split()
            hist.append((int(fields[0]), int(fields[1])))
    total = sum(c for _, c in hist)
    seen = 0
    p99 = 0.0
    for bucket, count in hist:
        seen += count
        if seen >= 0.99 * total:
            p99 = float(bucket)
            break
    return {"p99_us": p99, "max_us": maximum}


def _busy_wait(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


@functools.cache
def _paper_circle_inputs() -> list[tuple[EncoderReading, ReferenceSample]]:
    return recorded_inputs(load_scenario("paper-circle"))


def cycle_after_pause_us(
    pause: Callable[[float], None], samples: int = 1000
) -> tuple[float, float, float]:
    """One cycle's computation right after `pause(0.001)`, its median and p99, and its median
    right after the previous cycle's, in microseconds."""
    scenario = load_scenario("paper-circle")
    inputs = _paper_circle_inputs()
    controller = make_controller(
        scenario.robot, scenario.controller, period_s=1.0 / scenario.control_rate_hz
    )
    start = scenario.initial_pose
    odometry = Odometry(scenario.robot, start.x_m, start.y_m, start.theta_rad)
    period_s = 1.0 / scenario.control_rate_hz
    perf = time.perf_counter_ns

    def cycle(k: int) -> None:
        (counts_right, counts_left, speed_right, speed_left), reference = inputs[k % len(inputs)]
        Sync(k & 0xFF).encode()
        estimate = odometry.update(counts_right, counts_left, period_s, speed_right, speed_left)
        out = controller.step(estimate, reference)
        Torque(k & 0x0F, out.tau_left_nm, out.tau_right_nm).encode()

    after_pause: list[int] = []
    after_cycle: list[int] = []
    for k in range(0, 2 * samples, 2):
        pause(0.001)
        t0 = perf()
        cycle(k)
        t1 = perf()
        cycle(k + 1)
        t2 = perf()
        after_pause.append(t1 - t0)
        after_cycle.append(t2 - t1)
    return (
        float(np.median(after_pause)) / 1e3,
        float(np.percentile(after_pause, 99)) / 1e3,
        float(np.median(after_cycle)) / 1e3,
    )


def cpu_times() -> list[int]:
    """The machine's CPU time so far, in clock ticks, by kind: the `cpu` line of /proc/stat
    (user, nice, system, idle, iowait, irq, softirq, steal; guest time is already in user)."""
    with open("/proc/stat") as stat:
        fields = stat.readline().split()
    return [int(value) for value in fields[1:9]]


def stolen_share(before: list[int], after: list[int]) -> float:
    """Of the CPU time between two `cpu_times`, the share the hypervisor gave to others (steal):
    time the virtual CPUs wanted to run and did not."""
    spent = [a - b for a, b in zip(after, before, strict=True)]
    return spent[7] / sum(spent) if sum(spent) else 0.0


COLD_SAMPLES = 500
"""Cycles of the loop's own work after a 1 ms sleep timed before each run (`cold_p99`)."""

DAEMON_CPUS: set[int] = set()
"""With --pin: the CPUs of the daemon, its log writer and cyclictest (the emulator has the rest)."""
EMULATOR_CPUS: set[int] = set()
"""With --pin: the CPU of `afsmc-sim` over the pty."""


def _on(cpus: set[int]) -> Callable[[], None] | None:
    """A Popen preexec_fn that puts the child on `cpus`; None when not pinning."""
    if not cpus:
        return None
    return lambda: os.sched_setaffinity(0, cpus)


SPIN = 0.0
"""`loop.realtime.spin` of every run (set from --spin)."""
MISS_LIMIT = 0
"""`loop.miss_limit` of every run (set from --miss-limit; 0 the scenario's 15 ms as periods)."""
SIM_SPIN = True
"""`afsmc-sim --spin` over the pty (set from --sim-spin)."""
LOCK_MEMORY: bool = SHIPPED["lock_memory"]
"""`loop.realtime.lock_memory` of every run (set from --lock-memory)."""
GC_MODE: str = SHIPPED["gc"]
"""`loop.realtime.gc` of every run (set from --gc)."""
KEEP_FAULTED: Path | None = None
"""Where a run that did not go whole leaves its log and config (set from --keep-faulted)."""


def _keep_if_faulted(state: str, directory: Path, name: str) -> str:
    """With --keep-faulted: the run's log and config, copied to a folder of their own under
    KEEP_FAULTED when the run did not end DONE, for `afsmc-analyze frames`; that folder, or ""."""
    if KEEP_FAULTED is None or state == "DONE":
        return ""
    kept = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=KEEP_FAULTED))
    for path in directory.iterdir():
        if path.is_file():
            shutil.copy2(path, kept / path.name)
    return str(kept)


def _tables(rate_hz: float, seconds: float, log: bool, fifo: int) -> dict[str, Any]:
    return {
        "loop": {
            "rate_hz": rate_hz,
            "duration_s": seconds,
            "miss_limit": MISS_LIMIT,
            "realtime": {
                "fifo_priority": fifo,
                "lock_memory": LOCK_MEMORY,
                "gc": GC_MODE,
                "spin": SPIN,
            },
        },
        "log": {"enabled": log},
    }


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _subscriber(port: int) -> subprocess.Popen[str]:
    """live_subscriber.py on `port`, on the last CPU where there are two or more."""
    cpus = sorted(os.sched_getaffinity(0))
    return subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("live_subscriber.py")), str(port)],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=_on({cpus[-1]} if len(cpus) >= 2 else set()),
    )


def _received(subscriber: subprocess.Popen[str]) -> int:
    """Messages the subscriber received in all, once the server it watched has gone."""
    out, _ = subscriber.communicate(timeout=30)
    return sum(json.loads(out).values()) if out.strip() else 0


def _virtual_live(config: DaemonConfig, directory: Path) -> tuple[EmulatorRun, int]:
    """The run with its log's writer serving the live view, a subscriber on every channel."""
    port = _free_port()
    subscriber = _subscriber(port)
    clock = MonotonicClock()
    controller = make_controller(
        config.scenario.robot, config.scenario.controller, period_s=1.0 / config.rate_hz
    )
    sink = open_run_log(
        config,
        directory / "bench.mcap",
        clock=clock,
        controller=controller.name,
        internal_names=controller.internal_names,
        on_emulator=True,
        live_port=port,
    )
    try:
        run = run_on_emulator(config, realtime=True, clock=clock, log_sink=sink)
    finally:
        sink.close()
    return run, _received(subscriber)


def run_virtual(rate_hz: float, seconds: float, log: bool, fifo: int, live: bool) -> dict[str, Any]:
    config = config_for_scenario(
        "paper-circle", bus={"interface": "virtual"}, **_tables(rate_hz, seconds, log, fifo)
    )
    received = 0
    with tempfile.TemporaryDirectory() as tmp:
        if live:
            run, received = _virtual_live(config, Path(tmp))
        else:
            run = run_on_emulator(config, realtime=True, log_dir=Path(tmp))
        kept = _keep_if_faulted(run.result.state.value, Path(tmp), f"virtual-{rate_hz:g}")
    cause = run.result.cause.value if run.result.cause else ""
    return {
        **run.result.timing,
        "state": run.result.state.value,
        "cause": cause,
        "message": run.result.message,
        "kept": kept,
        "received": received,
    }


def run_pty(rate_hz: float, seconds: float, log: bool, fifo: int, live: bool) -> dict[str, Any]:
    sim = subprocess.Popen(
        [str(BIN / "afsmc-sim"), "--serial-pty", "--rate-hz", f"{rate_hz:g}"]
        + (["--spin"] if SIM_SPIN else []),
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=_on(EMULATOR_CPUS),
    )
    assert sim.stdout is not None
    device = sim.stdout.readline().strip()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            tables = _tables(rate_hz, seconds, log, fifo)
            tables["bus"] = {"interface": "serial", "channel": device}
            doc = {"scenario": "paper-circle", **tables}
            parse_config(doc, source="<bench>")  # fail here, not in the child, on a bad table
            path = Path(tmp) / "bench.toml"
            path.write_text(_toml(doc), encoding="utf-8")
            port = _free_port()
            subscriber = _subscriber(port) if live else None
            command = [str(BIN / "afsmc-hil"), "run", "--json", "--config", str(path)]
            command += ["--log-dir", tmp] + (["--live", "--live-port", str(port)] if live else [])
            daemon = subprocess.run(
                command,
                capture_output=True,
                text=True,
                timeout=seconds + 60,
                preexec_fn=_on(DAEMON_CPUS),
            )
            if not daemon.stdout.strip():
                raise SystemExit(f"the daemon printed no summary; its stderr:\n{daemon.stderr}")
            record = json.loads(daemon.stdout.strip().splitlines()[-1])
            received = _received(subscriber) if subscriber is not None else 0
            return {
                **record["timing"],
                "state": record["state"],
                "cause": record["cause"] or "",
                "message": record["message"],
                "kept": _keep_if_faulted(record["state"], Path(tmp), f"pty-{rate_hz:g}"),
                "received": received,
            }
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.wait(timeout=10)


def _toml(doc: dict[str, Any], prefix: str = "") -> str:
    """Just enough TOML for the benchmark's config."""
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in doc.items() if isinstance(v, dict)}
    lines = [f"[{prefix}]"] if prefix and scalars else []
    lines += [f"{k} = {json.dumps(v)}" for k, v in scalars.items()]
    text = "\n".join(lines) + "\n"
    for k, v in tables.items():
        text += _toml(v, f"{prefix}.{k}" if prefix else k)
    return text


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each run")
    parser.add_argument(
        "--fifo",
        type=int,
        default=SHIPPED["fifo_priority"],
        help="SCHED_FIFO priority of the loop and of cyclictest (0: none; default "
        f"{SHIPPED['fifo_priority']}, config/example.toml's)",
    )
    parser.add_argument(
        "--pin",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="over the pty, afsmc-sim on the last CPU and the daemon, its log writer and "
        "cyclictest on the others, as a robot's drivers are hardware of their own (default on, "
        "with two CPUs or more)",
    )
    parser.add_argument("--setups", default="virtual,pty", help="virtual, pty or both")
    parser.add_argument("--rates", default="200,1000", help="loop rates in Hz, comma-separated")
    parser.add_argument(
        "--repeat", type=int, default=1, help="runs with the log on and off, taken in turn"
    )
    parser.add_argument(
        "--spin", type=float, default=0.0, help="loop.realtime.spin, fraction of the period"
    )
    parser.add_argument(
        "--miss-limit",
        type=int,
        default=0,
        help="loop.miss_limit (default 0, the daemon's: 3 periods at 200 Hz, 15 at 1 kHz)",
    )
    parser.add_argument(
        "--lock-memory",
        action=argparse.BooleanOptionalAction,
        default=SHIPPED["lock_memory"],
        help=f"loop.realtime.lock_memory (default {SHIPPED['lock_memory']}, config/example.toml's)",
    )
    parser.add_argument(
        "--gc",
        choices=("freeze", "normal", "disable"),
        default=SHIPPED["gc"],
        help=f"loop.realtime.gc (default {SHIPPED['gc']}, config/example.toml's)",
    )
    parser.add_argument(
        "--sim-spin",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="over the pty, afsmc-sim --spin: the emulator polls its link on its CPU, as a "
        "drive's firmware answers at once (default on)",
    )
    parser.add_argument(
        "--keep-faulted",
        type=Path,
        metavar="DIR",
        help="copy the log and config of each run that does not end DONE into a folder of its "
        "own under DIR (made if missing), for afsmc-analyze frames",
    )
    parser.add_argument(
        "--live",
        action="store_true",
        help="compare the live view on against off (the log on in both), a subscriber on "
        "every channel when on",
    )
    return parser


def _measure(
    args: argparse.Namespace, setup: str, rate: float, ref: dict[str, float], hot_us: float
) -> None:
    """`args.repeat` runs of `setup` at `rate` with the log (or the live view) on and off in
    turn, a line each, then what the log changes; `ref` is cyclictest's at that rate."""
    what = "live" if args.live else "log"
    runner = run_virtual if setup == "virtual" else run_pty
    p99_us: dict[bool, list[float]] = {True: [], False: []}
    compute_us: dict[bool, list[float]] = {True: [], False: []}
    whole = 0
    for on in (True, False) * args.repeat:
        log, live = (True, on) if args.live else (on, False)
        _, cold_us, _ = cycle_after_pause_us(time.sleep, samples=COLD_SAMPLES)
        before = cpu_times()
        t = runner(rate, args.seconds, log, args.fifo, live)
        steal = stolen_share(before, cpu_times())
        p99_us[on].append(t["jitter_p99_us"])
        compute_us[on].append(t["compute_p99_us"])
        seen = f", {t['received']} messages to the subscriber" if live else ""
        ratio = t["jitter_p99_us"] / ref["p99_us"] if ref["p99_us"] else float("inf")
        whole += t["state"] == "DONE"
        of_period = t["compute_p99_us"] * rate / 1e6
        # Over the pty: how often the daemon's reader woke to read, per cycle (serial_reads
        # counts the whole run, arming and stop included, as overruns does).
        reads = f"{t['serial_reads'] / t['cycles']:6.2f}" if "serial_reads" in t else "     -"
        print(
            f"{setup:7} {rate:6.0f} {'on' if on else 'off':>4} {t['state']:>6} "
            f"{int(t['cycles']):7d} {int(t['overruns']):8d} {int(t['encoder_misses']):6d} "
            f"{t['jitter_p99_us']:7.0f} {t['jitter_max_us']:7.0f} {ref['p99_us']:8.0f} "
            f"{ref['max_us']:7.0f} {ratio:10.2f} {t['compute_p99_us']:15.0f} "
            f"{of_period:5.1%} {t['compute_p99_us'] / hot_us:7.1f} {t['send_p99_us']:8.0f} "
            f"{cold_us:8.0f} {t['compute_p99_us'] / cold_us:7.2f} {steal:6.1%} {reads}  "
            f"{t['cause']}{seen}",
            flush=True,
        )
        if t["state"] != "DONE":
            kept = f" (log and config in {t['kept']})" if t["kept"] else ""
            print(f"    {t['state']}: {t['message']}{kept}", flush=True)
        time.sleep(0.5)
    print(
        f"{setup:7} {rate:6.0f} whole (DONE) {whole} of {2 * args.repeat}; "
        f"{what} on against off (median of {args.repeat}): "
        f"{_change('wake-up p99', p99_us)}; {_change('compute p99', compute_us)}",
        flush=True,
    )


def main() -> None:
    parser = _parser()
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error(f"--repeat: expected 1 or more runs, got {args.repeat}")
    global SPIN, MISS_LIMIT, SIM_SPIN, LOCK_MEMORY, GC_MODE, KEEP_FAULTED
    SPIN, MISS_LIMIT, SIM_SPIN = args.spin, args.miss_limit, args.sim_spin
    LOCK_MEMORY, GC_MODE, KEEP_FAULTED = args.lock_memory, args.gc, args.keep_faulted
    if KEEP_FAULTED is not None:
        KEEP_FAULTED.mkdir(parents=True, exist_ok=True)
    cpus = sorted(os.sched_getaffinity(0))
    if args.pin and len(cpus) >= 2:
        DAEMON_CPUS.update(cpus[:-1])
        EMULATOR_CPUS.add(cpus[-1])
        print(
            f"over the pty: afsmc-sim on CPU {cpus[-1]}; the daemon, its log writer and "
            f"cyclictest on CPU {','.join(str(c) for c in cpus[:-1])}"
        )
    print(
        f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}; "
        f"SCHED_FIFO {args.fifo or 'off'}, memory {'locked' if LOCK_MEMORY else 'not locked'}, "
        f"gc {GC_MODE}, spin {SPIN:g} of the period, miss limit {MISS_LIMIT or 'the default'}, "
        f"afsmc-sim {'--spin' if SIM_SPIN else 'without --spin'} over the pty; {core_build()}"
    )
    slept_us, slept_p99_us, hot_us = cycle_after_pause_us(time.sleep)
    spun_us, spun_p99_us, _ = cycle_after_pause_us(_busy_wait)
    print(
        f"one cycle's computation (1000 of each, median and p99): {slept_us:.1f} and "
        f"{slept_p99_us:.1f} us after a 1 ms sleep, {spun_us:.1f} and {spun_p99_us:.1f} us after "
        f"a 1 ms busy-wait; median {hot_us:.1f} us right after another cycle (hot)"
    )
    what = "live" if args.live else "log"
    print(
        f"setup    rate {what:>4}  state  cycles overruns misses  p99_us  max_us  cyc_p99 cyc_max"
        "  p99_ratio  compute_p99_us  of_T  of_hot send_p99 cold_p99 of_cold  steal  reads  fault"
    )
    for rate in (float(r) for r in args.rates.split(",")):
        ref = cyclictest(int(1e6 / rate), args.seconds, args.fifo)
        for setup in args.setups.split(","):
            _measure(args, setup, rate, ref, hot_us)


def _change(what: str, runs: dict[bool, list[float]]) -> str:
    """`what` with the log on against off, and the change in per cent (of off)."""
    on_us, off_us = float(np.median(runs[True])), float(np.median(runs[False]))
    change = f", {(on_us - off_us) / off_us:+.0%}" if off_us > 0 else ""
    return f"{what} {on_us:.1f} against {off_us:.1f} us ({on_us - off_us:+.1f} us{change})"


if __name__ == "__main__":
    main()
