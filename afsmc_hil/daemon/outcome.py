"""What a run of the daemon leaves: its timing, the samples of its tracking cycles, and how it
ended. Pure bookkeeping, no I/O: the daemon fills them, the demo, the CLI and the analyser
read them.
"""

from __future__ import annotations

import array
import enum
import sys
from dataclasses import dataclass, field

import numpy as np

from afsmc_hil.config.daemon import DaemonConfig
from afsmc_hil.core.metrics import TrackingMetrics, run_metrics
from afsmc_hil.daemon.faults import FaultCause


class DaemonState(enum.Enum):
    INIT = "INIT"
    CONNECTING = "CONNECTING"
    ARMED = "ARMED"
    RUNNING = "RUNNING"
    STOPPING = "STOPPING"
    DONE = "DONE"
    FAULT = "FAULT"


#: The process exit code of each way a run can end (DONE is 0).
EXIT_FAULT = 1
EXIT_CONFIG = 2


@dataclass
class Timing:
    """Per-cycle timing, kept compactly for the summary: the lateness, compute and send samples
    (and so `cycles`) of the RUNNING phase; `overruns` of the whole loop, arming and stop included,
    as the drivers' encoder misses are.

    A cycle's samples are appended until there are `limit` of them; then each one takes the
    place of the oldest (`overwrite_oldest`), so that only the last `limit` cycles are kept.
    """

    lateness_ns: array.array[int] = field(default_factory=lambda: array.array("q"))
    compute_ns: array.array[int] = field(default_factory=lambda: array.array("q"))
    send_ns: array.array[int] = field(default_factory=lambda: array.array("q"))
    overruns: int = 0
    limit: int = sys.maxsize
    next_slot: int = 0  # once full: where the oldest sample is
    overwritten: int = 0

    @property
    def cycles(self) -> int:
        return len(self.lateness_ns) + self.overwritten

    def overwrite_oldest(self, lateness_ns: int, compute_ns: int, send_ns: int) -> None:
        i = self.next_slot
        self.lateness_ns[i] = lateness_ns
        self.compute_ns[i] = compute_ns
        self.send_ns[i] = send_ns
        self.next_slot = i + 1 if i + 1 < self.limit else 0
        self.overwritten += 1

    def recent_lateness_ns(self, n: int) -> array.array[int]:
        """The wake-up lateness of (at most) the last `n` cycles kept, in no particular order."""
        late = self.lateness_ns
        full = len(late) >= self.limit
        end = self.next_slot if full else len(late)
        if end >= n or not full:
            return late[max(0, end - n) : end]
        return late[:end] + late[len(late) - min(n - end, len(late) - end) :]

    def summary(self, rate_hz: float, **counts: int) -> dict[str, float | int]:
        late = np.frombuffer(self.lateness_ns, dtype=np.int64) / 1e3
        comp = np.frombuffer(self.compute_ns, dtype=np.int64) / 1e3
        send = np.frombuffer(self.send_ns, dtype=np.int64) / 1e3
        return {
            "rate_hz": rate_hz,
            "cycles": self.cycles,
            "overruns": self.overruns,
            **loop_time_figures(late, comp, send),
            **counts,
        }


def loop_time_figures(
    lateness_us: np.ndarray, compute_us: np.ndarray, send_us: np.ndarray
) -> dict[str, float]:
    """Percentiles of wake-up lateness, compute time and the sends' part of it, in
    microseconds; 0 for no cycles. Pure computation: the daemon's summary and the log analysis
    both use it."""

    def pct(values: np.ndarray, q: float) -> float:
        return float(np.percentile(values, q)) if values.size else 0.0

    return {
        "jitter_p50_us": pct(lateness_us, 50),
        "jitter_p99_us": pct(lateness_us, 99),
        "jitter_max_us": float(lateness_us.max()) if lateness_us.size else 0.0,
        "compute_p50_us": pct(compute_us, 50),
        "compute_p99_us": pct(compute_us, 99),
        "send_p50_us": pct(send_us, 50),
        "send_p99_us": pct(send_us, 99),
    }


@dataclass
class Trace:
    """The RUNNING cycles' samples the figures of merit are computed from."""

    t_s: list[float] = field(default_factory=list)
    est: list[tuple[float, float, float]] = field(default_factory=list)
    ref: list[tuple[float, float, float]] = field(default_factory=list)
    true: list[tuple[float, float, float]] = field(default_factory=list)
    torque: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class RunResult:
    """How a run ended, with its timing summary and what the metrics need."""

    state: DaemonState
    cause: FaultCause | None
    message: str
    timing: dict[str, float | int]
    trace: Trace
    log_drops: int
    warnings: list[str]

    @property
    def exit_code(self) -> int:
        return 0 if self.state is DaemonState.DONE else EXIT_FAULT


def metrics_from_trace(trace: Trace, config: DaemonConfig) -> TrackingMetrics:
    """The figures of merit of a run (control.md section 6): the error figures on the true pose
    where the emulator sent it, else on the estimate; the torque figures on every cycle."""
    scenario = config.scenario
    return run_metrics(
        time_s=trace.t_s,
        estimate=trace.est,
        reference=trace.ref,
        true=trace.true,
        torque=trace.torque,
        torque_limit_nm=scenario.robot.torque_limit_nm,
        settle_band_m=scenario.metrics.settle_band_m,
        steady_start_s=scenario.metrics.steady_start_s,
    )
