"""Frame loss against the miss limit: how often a run ends in FAULT, how soon, and the theory.

    python benchmarks/bench_frame_loss.py [--seeds 20] [--seconds 20] [--losses 0.5,1,2,3,5,10]
        [--limits 1,2,3,5,10] [--watchdog-ms 25] [--rate-hz 200] [--jobs N] [--quick]

Each run is a full lockstep run of the daemon against the emulator on paper-circle (frames over
an in-process pipe, no run log) with `faults.drop_probability` = the loss rate p,
`miss_limit_periods` = the limit L and the scenario's `seed` = 1..N. The emulator draws every
loss from a generator seeded with that seed, so a (loss, seed) pair loses the same frames at
every limit until its run ends. It loses each frame it receives (SYNC, TORQUE, COMMAND: one draw
that both drivers share) and each frame a driver sends (ENCODER, HEARTBEAT, PARAM_RESPONSE: one
draw per driver) with probability p.

A driver misses a cycle when its SYNC or its ENCODER is lost: q = 1 - (1 - p)^2. A driver takes
a cycle's TORQUE only when it got that cycle's SYNC (the TORQUE must carry its counter), so it
goes without one with the same q, both drivers at once; after W = ceil(watchdog / period) - 1
such cycles in a row its watchdog expires (W = 4 at 200 Hz with the 25 ms default) and the run
ends in FAULT, whatever the miss limit.

Printed:
- per loss rate, on runs that nothing stops (miss limit 1000, watchdog 1000 ms, heartbeat
  timeout 10 s): the measured fraction of cycles in which a driver has no ENCODER, and in which
  it takes no TORQUE, next to q;
- per (loss, limit): the runs that end in FAULT on ENCODER misses and on anything else (by
  cause), the median time in RUNNING to the FAULT of those that do; next to it the theory:
  E[T] = (1 - q^L) / ((1 - q) q^L) periods, the mean time to L misses in a row of one driver,
  and, from the exact Markov chain of both drivers' runs of misses and of the watchdog's run of
  lost TORQUEs over the same number of cycles, P(FAULT) and the median time to the FAULT of the
  runs that fault;
- per limit, the highest loss rate with no FAULT in any run.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from afsmc_hil.config.daemon import DaemonConfig, parse_config
from afsmc_hil.daemon.loop import ControlDaemon, DaemonState, FaultCause
from afsmc_hil.drives.afsmc import AfsmcDrives
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.errors import AfsmcHilError
from sim_device.emulator import RobotEmulator

SCENARIO = "paper-circle"
FREE_MISS_LIMIT = 1000
"""The miss limit of the runs that measure the loss per cycle: the largest a scenario takes."""
FREE_WATCHDOG_MS = 1000
FREE_HEARTBEAT_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class Task:
    loss: float
    limit: int
    seed: int
    seconds: float
    rate_hz: float
    watchdog_ms: int
    heartbeat_timeout_s: float = 0.0
    """0: the daemon's default."""


@dataclass(frozen=True)
class Outcome:
    task: Task
    cause: FaultCause | None
    """None: the run ended DONE."""
    running_s: float
    """Time in RUNNING: up to the FAULT, or the whole run."""
    cycles: int
    """Loop cycles (SYNCs sent) of the whole run."""
    encoder_misses: tuple[int, int]
    torques_taken: tuple[int, int]


def task_config(task: Task) -> DaemonConfig:
    """The config of one run; a ConfigError naming the key where the options make a bad one."""
    safety: dict[str, Any] = {"driver_watchdog_ms": task.watchdog_ms}
    if task.heartbeat_timeout_s:
        safety["heartbeat_timeout_s"] = task.heartbeat_timeout_s
    return parse_config(
        {
            "scenario": SCENARIO,
            "seed": task.seed,
            "duration_s": task.seconds,
            "miss_limit_periods": task.limit,
            "faults": {"drop_probability": task.loss},
            "bus": {"interface": "virtual"},
            "loop": {"rate_hz": task.rate_hz},
            "safety": safety,
            "log": {"enabled": False},
        },
        source="<bench>",
    )


def run_one(task: Task) -> Outcome:
    config = task_config(task)
    seen: dict[str, Any] = {}

    def keep(daemon: ControlDaemon, emulator: RobotEmulator) -> None:
        seen["daemon"], seen["emulator"] = daemon, emulator

    run = run_on_emulator(config, link="pipe", before_run=keep, report=lambda _line: None)
    daemon: ControlDaemon = seen["daemon"]
    emulator: RobotEmulator = seen["emulator"]
    drivers = emulator.drivers
    drives = daemon.drives
    assert isinstance(drives, AfsmcDrives)
    return Outcome(
        task,
        run.result.cause if run.result.state is DaemonState.FAULT else None,
        int(run.result.timing["cycles"]) / config.rate_hz,
        emulator.counters.syncs,
        (drives.left.misses, drives.right.misses),
        (
            drivers[drives.left.node_id].torque_e2e.accepted,
            drivers[drives.right.node_id].torque_e2e.accepted,
        ),
    )


def miss_probability(loss: float) -> float:
    """A driver's chance of no ENCODER (or of no TORQUE taken) in one cycle: q."""
    return 1.0 - (1.0 - loss) ** 2


def mean_periods_to_run(q: float, limit: int) -> float:
    """Mean number of Bernoulli(q) trials until `limit` successes in a row."""
    return (1.0 - q**limit) / ((1.0 - q) * q**limit)


def _step_axis(x: np.ndarray, axis: int, lost: float) -> np.ndarray:
    """One cycle along one run-length axis: lost -> one longer (the longest runs out of the
    array: a fault), else back to 0."""
    out = np.zeros_like(x)
    head = [slice(None)] * x.ndim
    head[axis] = slice(0, 1)
    out[tuple(head)] = (1.0 - lost) * x.sum(axis=axis, keepdims=True)
    into = [slice(None)] * x.ndim
    into[axis] = slice(1, None)
    src = [slice(None)] * x.ndim
    src[axis] = slice(None, -1)
    out[tuple(into)] = lost * x[tuple(src)]
    return out


def _step(x: np.ndarray, loss: float) -> np.ndarray:
    """One cycle of the chain of (left driver's misses in a row, right driver's, cycles in a row
    without a TORQUE taken): a lost SYNC lengthens all three; else each ENCODER, and the TORQUE,
    is lost on its own draw. What leaves the array is a FAULT."""
    received = x
    for axis in range(3):
        received = _step_axis(received, axis, loss)
    synced_out = np.zeros_like(x)
    synced_out[1:, 1:, 1:] = x[:-1, :-1, :-1]
    after: np.ndarray = (1.0 - loss) * received + loss * synced_out
    return after


def survival(loss: float, limit: int, watchdog_periods: int, cycles: int) -> np.ndarray:
    """P(no FAULT yet) after each of `cycles` cycles."""
    x = np.zeros((limit, limit, watchdog_periods))
    x[0, 0, 0] = 1.0
    alive = np.empty(cycles)
    for k in range(cycles):
        x = _step(x, loss)
        alive[k] = x.sum()
    return alive


MAX_CHAIN_STATES = 4000
"""The mean time to a FAULT is one linear solve over the chain's states: this many at most."""
MAX_MEAN_CYCLES = 1e12
"""Beyond this the solve has lost its precision (its condition grows with the mean): what it
gives there, even a negative number, stands for "more than this"."""


def mean_cycles_to_fault(loss: float, limit: int, watchdog_periods: int) -> float:
    """E[cycles until the FAULT] of the chain: sum over k of P(no FAULT after k cycles), that
    is 1' (I - A)^-1 e0 with A the chain's one-cycle matrix; nan where there are too many
    states, inf beyond MAX_MEAN_CYCLES."""
    shape = (limit, limit, watchdog_periods)
    states = limit * limit * watchdog_periods
    if states > MAX_CHAIN_STATES:
        return math.nan
    columns = [_step(np.eye(states)[i].reshape(shape), loss).ravel() for i in range(states)]
    start = np.zeros(states)
    start[0] = 1.0
    cycles = float(np.linalg.solve(np.eye(states) - np.array(columns).T, start).sum())
    return cycles if 0.0 < cycles <= MAX_MEAN_CYCLES else math.inf


MIN_FAULT_PROBABILITY = 1e-9
"""Below this P(FAULT) is rounding error, and no median time to the FAULT is given."""


def theory(
    loss: float, limit: int, watchdog_periods: int, cycles: int, rate_hz: float
) -> tuple[float, float]:
    """P(FAULT within `cycles`) and the median time in seconds to it, given that it comes."""
    alive = survival(loss, limit, watchdog_periods, cycles)
    p_fault = max(0.0, 1.0 - float(alive[-1]))  # not -0.00 from rounding
    if p_fault < MIN_FAULT_PROBABILITY:
        return p_fault, math.nan
    median_k = int(np.searchsorted(1.0 - alive, p_fault / 2.0)) + 1
    return p_fault, median_k / rate_hz


def watchdog_periods(watchdog_ms: int, rate_hz: float) -> int:
    """Cycles in a row without a TORQUE taken that expire a driver's watchdog: it is fed at a
    SYNC's time and expires at the SYNC ceil(watchdog / period) periods later, before that
    cycle's TORQUE."""
    return math.ceil(watchdog_ms * rate_hz / 1000.0 - 1e-9) - 1


def _percents(text: str) -> list[float]:
    """--losses: drop probabilities in per cent, comma-separated."""
    try:
        values = [float(v) / 100.0 for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected per cents like 0.5,1,2, got {text!r}") from None
    if not all(0.0 <= v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"expected per cents from 0 to 100, got {text!r}")
    return values


def _limits(text: str) -> list[int]:
    """--limits: miss limits in periods, comma-separated."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected whole periods like 1,3,5, got {text!r}"
        ) from None
    if not all(1 <= v <= FREE_MISS_LIMIT for v in values):
        raise argparse.ArgumentTypeError(
            f"expected periods from 1 to {FREE_MISS_LIMIT}, got {text!r}"
        )
    return values


def _machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{os.cpu_count()} CPUs, {model}, Python {platform.python_version()}"


def print_loss_per_cycle(outcomes: list[Outcome]) -> int:
    """The table of measured loss per cycle; returns the loop cycles of a whole run (their
    median: the safe stop takes longer where its frames are lost)."""
    print("\nloss per cycle, runs that nothing stops (both drivers, every run pooled):")
    print("   loss  no ENCODER  no TORQUE taken  theory q = 1-(1-p)^2  driver-cycles")
    by_loss: dict[float, list[Outcome]] = {}
    for o in outcomes:
        by_loss.setdefault(o.task.loss, []).append(o)
    for loss, runs in sorted(by_loss.items()):
        cycles = sum(2 * o.cycles for o in runs)
        missed = sum(sum(o.encoder_misses) for o in runs) / cycles
        untaken = 1.0 - sum(sum(o.torques_taken) for o in runs) / cycles
        print(
            f"  {loss:5.1%}  {missed:10.4f}  {untaken:15.4f}  {miss_probability(loss):20.4f}"
            f"  {cycles:13d}"
        )
    stopped = Counter(o.cause.name.lower() for o in outcomes if o.cause is not None)
    if stopped:
        print(f"  (of these runs some ended in FAULT all the same: {_counts(stopped)})")
    return round(statistics.median(o.cycles for o in outcomes))


_COLUMNS = "  {:>5} {:>5} {:>7} {:>7} {:>8} {:>9} {:>9} {:>8} {:>8}  {}"


def _row(runs: list[Outcome], rate_hz: float, cycles: int, watchdog: int) -> str:
    task = runs[0].task
    faulted = [o for o in runs if o.cause is not None]
    causes = Counter(o.cause.name.lower() for o in runs if o.cause is not None)
    misses = causes.pop(FaultCause.ENCODER_MISSES.name.lower(), 0)
    median_s = statistics.median(o.running_s for o in faulted) if faulted else math.nan
    one_driver_s = mean_periods_to_run(miss_probability(task.loss), task.limit) / rate_hz
    chain_cycles = mean_cycles_to_fault(task.loss, task.limit, watchdog)
    chain_s = _number(chain_cycles / rate_hz)
    if math.isinf(chain_cycles):
        chain_s = f">{MAX_MEAN_CYCLES / rate_hz:.0e}"
    p_fault, theory_median_s = theory(task.loss, task.limit, watchdog, cycles, rate_hz)
    return _COLUMNS.format(
        f"{task.loss:.1%}",
        task.limit,
        f"{misses}/{len(runs)}",
        f"{sum(causes.values())}/{len(runs)}",
        _number(median_s),
        _number(one_driver_s),
        chain_s,
        f"{p_fault:.2f}",
        _number(theory_median_s),
        _counts(causes) or "-",
    )


def _number(value: float) -> str:
    if math.isnan(value):
        return "-"
    return f"{value:.3g}" if value < 1e5 else f"{value:.1e}"


def _counts(counts: Counter[str]) -> str:
    return ", ".join(f"{name} {n}" for name, n in sorted(counts.items()))


def print_grid(outcomes: list[Outcome], rate_hz: float, cycles: int, watchdog: int) -> None:
    print(
        f"\nFAULT per (loss, limit); the chain's watchdog expires after {watchdog} cycles in a "
        f"row without a TORQUE taken, its P(FAULT) and median are over {cycles} cycles:"
    )
    print(
        _COLUMNS.format(
            "", "", "FAULT:", "FAULT:", "measured", "E[T] s", "E[T] s", "chain:", "chain:", ""
        )
    )
    print(
        _COLUMNS.format(
            "loss",
            "limit",
            "misses",
            "other",
            "median_s",
            "1 driver",
            "chain",
            "P(FAULT)",
            "median_s",
            "other causes",
        )
    )
    cells: dict[tuple[float, int], list[Outcome]] = {}
    for o in outcomes:
        cells.setdefault((o.task.loss, o.task.limit), []).append(o)
    for _, runs in sorted(cells.items()):
        print(_row(runs, rate_hz, cycles, watchdog))
    print("\nhighest loss with no FAULT in any run:")
    for limit in sorted({limit for _, limit in cells}):
        clean = [loss for (loss, lim), runs in cells.items() if lim == limit and _no_fault(runs)]
        best = f"{max(clean):.1%}" if clean else "none of the rates tried"
        print(f"  limit {limit:3d} ({limit * 1000.0 / rate_hz:5.0f} ms): {best}")


def _no_fault(runs: list[Outcome]) -> bool:
    return all(o.cause is None for o in runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="runs per (loss, limit)")
    parser.add_argument("--seconds", type=float, default=20.0, help="time in RUNNING of a run")
    parser.add_argument(
        "--losses", type=_percents, default="0.5,1,2,3,5,10", help="drop probabilities in %%"
    )
    parser.add_argument(
        "--limits", type=_limits, default="1,2,3,5,10", help="miss limits in periods"
    )
    parser.add_argument(
        "--watchdog-ms", type=int, default=25, help="safety.driver_watchdog_ms (the default 25)"
    )
    parser.add_argument("--rate-hz", type=float, default=200.0, help="loop.rate_hz")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    parser.add_argument(
        "--quick", action="store_true", help="a small grid: 1, 5 %% x limits 1, 3 x 4 seeds, 5 s"
    )
    args = parser.parse_args()
    losses, limits = args.losses, args.limits
    seeds, seconds = args.seeds, args.seconds
    if args.quick:
        losses, limits, seeds, seconds = [0.01, 0.05], [1, 3], 4, 5.0
    if seeds < 1 or seconds <= 0:
        parser.error(f"--seeds and --seconds: expected more than 0, got {seeds} and {seconds:g}")
    rate, watchdog_ms = args.rate_hz, args.watchdog_ms
    free = [
        Task(p, FREE_MISS_LIMIT, s, seconds, rate, FREE_WATCHDOG_MS, FREE_HEARTBEAT_TIMEOUT_S)
        for p in losses
        for s in range(1, seeds + 1)
    ]
    grid = [
        Task(p, limit, s, seconds, rate, watchdog_ms)
        for p in losses
        for limit in limits
        for s in range(1, seeds + 1)
    ]
    try:  # a bad option is one line here, not a traceback from every worker
        task_config(grid[0])
    except AfsmcHilError as exc:
        parser.error(str(exc))
    print(f"machine: {_machine()}; {args.jobs} workers")
    print(
        f"{SCENARIO}, lockstep, {seconds:g} s in RUNNING at {args.rate_hz:g} Hz, {seeds} seeds, "
        f"driver watchdog {args.watchdog_ms} ms"
    )
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        free_outcomes = list(pool.map(run_one, free, chunksize=2))
        grid_outcomes = list(pool.map(run_one, grid, chunksize=2))
    runs_s = time.perf_counter() - start
    cycles = print_loss_per_cycle(free_outcomes)
    print_grid(grid_outcomes, rate, cycles, watchdog_periods(watchdog_ms, rate))
    print(
        f"\n{len(free) + len(grid)} runs in {runs_s:.0f} s, "
        f"{time.perf_counter() - start:.0f} s with the theory"
    )


if __name__ == "__main__":
    main()
