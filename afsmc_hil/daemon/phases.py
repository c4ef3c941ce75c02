"""The phases of a run's cycles, each with its own retries and timeouts: arming (CONNECTING),
ARMED, tracking (RUNNING) and the safe stop (STOPPING).

Each cycle the loop hands the phase the cycle's times and the pose estimate; the phase writes
the cycle's torques (zero but while tracking: they feed the drives' watchdogs), and moves the
run on to the next phase or ends it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from afsmc_hil.core.robot import RobotState
from afsmc_hil.daemon.faults import DaemonFault, FaultCause
from afsmc_hil.daemon.outcome import DaemonState
from afsmc_hil.drives.afsmc import COMMAND_RETRY_NS

if TYPE_CHECKING:
    from afsmc_hil.daemon.loop import ControlDaemon


def compute_clock(realtime: bool) -> Callable[[], int]:
    """What a cycle's compute time is measured on: the wall clock (the perf counter) in real
    time, where waiting for the CPU is part of the cycle's cost; the thread's own CPU time in
    lockstep, where simulated time does not pass and the wall clock would measure the
    machine's other loads."""
    return time.perf_counter_ns if realtime else time.thread_time_ns


@dataclass(slots=True)
class CycleTimes:
    """When the current cycle ran: its index, deadline and wake-up on the loop's clock, and
    the reads of `now` (`compute_clock`) that bound its computation (before and after the
    cycle's first frame, and once its frames were read). The loop fills one in place each
    cycle."""

    cycle: int = 0
    deadline_ns: int = 0
    wake_ns: int = 0
    sync_start: int = 0
    sync_end: int = 0
    read_end: int = 0
    now: Callable[[], int] = time.perf_counter_ns


class Phase(Protocol):
    def run_cycle(self, times: CycleTimes, estimate: RobotState) -> None: ...


class Arming:
    """CONNECTING in the cycles: ENABLE with zero torque, again every 0.1 s, until both drives
    report ENABLED, within `safety.arm_timeout_s`."""

    def __init__(self, daemon: ControlDaemon) -> None:
        self.daemon = daemon
        self._timeout_s = daemon.config.settings.safety.arm_timeout_s
        self._deadline_ns: int | None = None
        self._again_ns = 0

    def run_cycle(self, times: CycleTimes, estimate: RobotState) -> None:
        daemon, drives, wake = self.daemon, self.daemon.drives, times.wake_ns
        if self._deadline_ns is None:
            drives.enable()
            self._deadline_ns = wake + int(self._timeout_s * 1e9)
            self._again_ns = wake + COMMAND_RETRY_NS
        elif drives.enabled():
            daemon.set_state(DaemonState.ARMED, "both drivers enabled, zero torque")
            daemon.supervision.armed()
            daemon.phase = Armed(daemon)
        elif wake > self._deadline_ns:
            raise DaemonFault(
                FaultCause.ARM_TIMEOUT,
                f"not ENABLED within {self._timeout_s} s: " + drives.problems(wanted="ENABLED"),
            )
        elif wake >= self._again_ns:
            drives.enable_again()  # ENABLE, or the HEARTBEAT that answers it, was lost
            self._again_ns = wake + COMMAND_RETRY_NS
        drives.write(times.cycle, 0.0, 0.0)


class Armed:
    """Both drives enabled for a cycle: tracking begins with the next."""

    def __init__(self, daemon: ControlDaemon) -> None:
        self.daemon = daemon

    def run_cycle(self, times: CycleTimes, estimate: RobotState) -> None:
        daemon = self.daemon
        tracking = Tracking(daemon, times.cycle)
        daemon.set_state(DaemonState.RUNNING, f"tracking with {tracking.controller.name}")
        daemon.phase = tracking
        tracking.run_cycle(times, estimate)


class Tracking:
    """RUNNING: the reference at the deadline's time, the controller, the checks, the
    torques; until the run's duration is reached."""

    def __init__(self, daemon: ControlDaemon, first_cycle: int) -> None:
        self.daemon = daemon
        self.first_cycle = first_cycle  # t = 0 on the reference
        self.controller = daemon.controller
        self.reference = daemon.config.scenario.reference
        safety = daemon.config.settings.safety
        self._limit_nm = safety.torque_limit_nm
        self._max_error_m = safety.max_position_error_m
        duration_s = daemon.config.duration_s
        self._cycles = None if duration_s is None else round(duration_s * daemon.rate_hz) + 1

    def run_cycle(self, times: CycleTimes, estimate: RobotState) -> None:
        daemon, k = self.daemon, times.cycle
        # Deadline time, not a count of cycles run: after an overrun the reference jumps
        # ahead with the clock, as the robot does.
        t_s = (k - self.first_cycle) / daemon.rate_hz
        ref = self.reference.sample(t_s)
        out = self.controller.step(estimate, ref)
        self._check(out.tau_right_nm, out.tau_left_nm)
        error_m = math.hypot(estimate.x_m - ref.x_m, estimate.y_m - ref.y_m)
        if error_m > self._max_error_m:
            raise DaemonFault(
                FaultCause.RUNAWAY,
                f"estimated position {error_m:.3f} m from the reference "
                f"(limit {self._max_error_m} m)",
            )
        write_start = times.now()
        daemon.drives.write(k, out.tau_left_nm, out.tau_right_nm)
        end = times.now()
        sync_ns = times.sync_end - times.sync_start
        compute_ns = sync_ns + (end - times.read_end)
        daemon.record_cycle(
            times, t_s, compute_ns, sync_ns + (end - write_start), estimate, ref, out
        )
        if self._cycles is not None and k - self.first_cycle + 1 >= self._cycles:
            daemon.begin_stop(f"duration of {daemon.config.duration_s:g} s reached", times.wake_ns)

    def _check(self, tau_right: float, tau_left: float) -> None:
        limit = self._limit_nm + 1e-9
        if not (
            math.isfinite(tau_right)
            and math.isfinite(tau_left)
            and abs(tau_right) <= limit
            and abs(tau_left) <= limit
        ):
            raise DaemonFault(
                FaultCause.TORQUE_INVALID,
                f"{self.controller.name} computed right {tau_right!r} N m, left "
                f"{tau_left!r} N m (limit {self._limit_nm} N m); not sent",
            )


class Stopping:
    """STOPPING: zero torque, DISABLE again every 0.1 s until both drives report IDLE, within
    `safety.stop_timeout_s`; a drive that faults meanwhile is a FAULT."""

    def __init__(self, daemon: ControlDaemon, wake_ns: int) -> None:
        self.daemon = daemon
        self._timeout_s = daemon.config.settings.safety.stop_timeout_s
        self._deadline_ns = wake_ns + int(self._timeout_s * 1e9)
        self._again_ns = wake_ns + COMMAND_RETRY_NS

    def run_cycle(self, times: CycleTimes, estimate: RobotState) -> None:
        daemon, drives, wake = self.daemon, self.daemon.drives, times.wake_ns
        drives.write(times.cycle, 0.0, 0.0)
        drives.check_stopping()
        if drives.disabled():
            daemon.finish()
        elif wake > self._deadline_ns:
            raise DaemonFault(
                FaultCause.STOP_TIMEOUT,
                f"not IDLE within {self._timeout_s} s after DISABLE: "
                + drives.problems(wanted="IDLE"),
            )
        elif wake >= self._again_ns:
            drives.disable()  # DISABLE, or the HEARTBEAT that answers it, was lost
            self._again_ns = wake + COMMAND_RETRY_NS
