"""The control daemon: connect to both drives, run the fixed-rate loop, stop safely.

One cycle (architecture.md), as ros2_control's read / update / write: wait for the absolute
deadline t_k; begin the cycle on the drives (the afsmc protocol's SYNC); read both wheels until
the receive window closes; supervise the drives (misses, heartbeats, faults); odometry; the
phase's step (arming, tracking: reference at t_k and controller, stopping), which writes the
cycle's torques; hand the cycle's records to the logger; tell the service manager; schedule
the next deadline (overruns are counted and skipped). A missing, late or rejected reading is
a miss (the cycle goes on with the last good sample); `miss_limit` consecutive misses of one
drive is a fault.

States: INIT -> CONNECTING (drives connected and checked, parameters pushed, cycles running,
enable sent) -> ARMED (both drives enabled, zero torque, READY=1) -> RUNNING -> STOPPING (zero
torque, disable) -> DONE; any state -> FAULT, which disables the drives with zero torque,
records the reason and ends the run with a non-zero exit code.

The protocol is the drives' (`afsmc_hil.drives`); the loop runs on any `Clock`: the monotonic
wall clock on a robot, or a lockstep clock against the emulator, where the same code runs a
20 s scenario in well under a second.
"""

from __future__ import annotations

import math
import os
import sys
import traceback
from collections.abc import Callable

from afsmc_hil.config.daemon import RUN_UNTIL_STOPPED_WINDOW_S, SPIN_MIN_SLEEP, DaemonConfig
from afsmc_hil.core.controllers import make_controller
from afsmc_hil.core.controllers.base import ControlOutput
from afsmc_hil.core.odometry import Odometry
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.core.robot import RobotState
from afsmc_hil.daemon.clock import Clock
from afsmc_hil.daemon.faults import DaemonFault, FaultCause, StopRequested
from afsmc_hil.daemon.outcome import (
    EXIT_CONFIG,
    EXIT_FAULT,
    DaemonState,
    RunResult,
    Timing,
    Trace,
    loop_time_figures,
    metrics_from_trace,
)
from afsmc_hil.daemon.phases import Arming, CycleTimes, Phase, Stopping, compute_clock
from afsmc_hil.daemon.realtime import (
    RealtimeSettings,
    apply_realtime,
    collect_if_due,
    has_cpu_affinity,
    restore_realtime,
)
from afsmc_hil.daemon.schedule import CycleSchedule
from afsmc_hil.daemon.sd_notify import Notifier
from afsmc_hil.daemon.supervision import Supervision
from afsmc_hil.drives import make_drives
from afsmc_hil.drives.interface import DriveContext, DrivePair, Records, WheelSample
from afsmc_hil.drives.receiving import receiving_for
from afsmc_hil.runlog import CycleRecord, LogLevel, LogRecord, TruePoseRecord
from afsmc_hil.runlog.sink import LogSink
from afsmc_hil.transport import Transport, TransportError, link_counts

__all__ = [
    "EXIT_CONFIG",
    "EXIT_FAULT",
    "ControlDaemon",
    "DaemonFault",
    "DaemonState",
    "FaultCause",
    "RunResult",
    "Timing",
    "Trace",
    "loop_time_figures",
    "metrics_from_trace",
    "status_window",
]

_LOG_HANDOFF_S = 0.01
"""The loop hands its records to the run log once per this much loop time (every 10th cycle at
1 kHz, every 2nd at 200 Hz): on the wall clock each hand-off wakes the writer process, which
then takes the CPU time the drivers' side may need, and a batch costs less per record."""

_NO_POSE = (math.nan, math.nan, math.nan)


def status_window(rate_hz: float) -> int:
    """Cycles in one second."""
    return max(1, round(rate_hz))


class ControlDaemon:
    """One run of the controller over a transport, from connect to safe stop."""

    def __init__(
        self,
        config: DaemonConfig,
        transport: Transport,
        clock: Clock,
        *,
        log: LogSink | None = None,
        notifier: Notifier | None = None,
        report: Callable[[str], None] | None = None,
    ) -> None:
        self.config = config
        self.transport = transport
        self.clock = clock
        self.log = log
        self.notifier = notifier or Notifier({})
        self._report = report or (lambda _line: None)
        self.period_ns = round(1e9 / config.rate_hz)
        self.rate_hz = config.rate_hz
        self.state = DaemonState.INIT
        # A run until stopped keeps the trace of its first window and the timing of its last:
        # its memory must not grow with the hours it runs.
        self.timing = Timing()
        self._trace_limit = sys.maxsize
        if config.duration_s is None:
            self.timing.limit = self._trace_limit = max(
                2, round(RUN_UNTIL_STOPPED_WINDOW_S * config.rate_hz)
            )
        self.trace = Trace()
        self.warnings: list[str] = []
        self.records = Records()
        self._stop_requested = False
        self._finished = False
        self._cycle = 0
        self._deadline = 0
        self._true_pose_ns = -(2**63)  # when the last TRUE_POSE was logged
        self._pending_true: tuple[float, float, float] | None = None
        # The last cycle's record waits one cycle for a TRUE_POSE that comes late (see
        # `_take_true_pose`), with its trace row.
        self._held: tuple[CycleRecord, int] | None = None
        # Made when the run starts, from the transport and clock then in place.
        self.drives: DrivePair
        self.schedule: CycleSchedule
        self.supervision: Supervision
        self.phase: Phase
        self.controller = make_controller(
            config.scenario.robot, config.scenario.controller, period_s=1.0 / config.rate_hz
        )

    # ------------------------------------------------------------------ public

    def request_stop(self) -> None:
        """Ask for the safe stop at the next cycle (signal handlers call this)."""
        self._stop_requested = True

    def run(self) -> RunResult:
        """Run until DONE or FAULT. Never raises for anything that happens on the bus; a
        KeyboardInterrupt or SystemExit goes on up after the drives' safe stop."""
        cause: FaultCause | None = None
        message = ""
        self._make_parts()
        settings = self._realtime_settings()
        applied = apply_realtime(settings)
        try:
            if settings.cpu_affinity and self.log is not None and has_cpu_affinity():
                problem = self.log.keep_off_cpus(os.sched_getaffinity(0))
                if problem is not None:
                    applied.warnings.append(problem)
            for warning in applied.warnings:
                self._warn(warning)
            self._connect_and_loop()
            self.set_state(DaemonState.DONE, "safe stop complete")
        except DaemonFault as fault:
            cause, message = fault.cause, fault.message
            self._enter_fault(fault)
        except TransportError as exc:  # a receive failed: the bus or link went away
            cause, message = FaultCause.TRANSPORT, str(exc)
            self._enter_fault(DaemonFault(cause, message))
        except Exception as exc:  # any bug must still end in zero torque
            cause, message = FaultCause.INTERNAL, f"{type(exc).__name__}: {exc}"
            self._log(LogLevel.FATAL, "traceback", traceback.format_exc())
            self._enter_fault(DaemonFault(cause, message))
        except BaseException as exc:
            # KeyboardInterrupt or SystemExit in a caller without the signal handlers of
            # `afsmc-hil run` (a script, a notebook): the drives stop, then it goes on up.
            self._enter_fault(
                DaemonFault(FaultCause.INTERNAL, f"interrupted by {type(exc).__name__}")
            )
            raise
        finally:
            for warning in restore_realtime(applied):
                self._warn(warning)
            self._release_held_cycle()
            self._flush_records_after_fault()
        return RunResult(
            self.state,
            cause,
            message,
            self.timing_summary(),
            self.trace,
            self.log.drops if self.log else 0,
            self.warnings,
        )

    def timing_summary(self) -> dict[str, float | int]:
        drives = getattr(self, "drives", None)
        counts = drives.counts() if drives is not None else {}
        return self.timing.summary(
            self.rate_hz,
            encoder_misses=drives.misses() if drives is not None else 0,
            crc_errors=counts.get("crc_errors", 0),
            counter_errors=counts.get("counter_errors", 0),
            log_drops=self.log.drops if self.log else 0,
            **link_counts(self.transport),
        )

    # ------------------------------------------------------------------ the run

    def _make_parts(self) -> None:
        settings = self.config.settings
        realtime = self.clock.realtime
        context = DriveContext(
            config=self.config,
            transport=self.transport,
            clock=self.clock,
            receiving=receiving_for(self.clock, settings.loop.lockstep_reply_timeout_s),
            records=self.records,
            log=self._log,
            warn=self._warn,
            stop_requested=lambda: self._stop_requested,
            flush=self._flush_records,
            report=self._report,
        )
        self.drives = make_drives(settings.drives.protocol, context, self._take_true_pose)
        self.schedule = CycleSchedule(
            self.clock,
            self.period_ns,
            counter_modulus=self.drives.counter_modulus,
            spin_ns=int(settings.loop.realtime.spin * self.period_ns) if realtime else 0,
            min_sleep_ns=int(SPIN_MIN_SLEEP * self.period_ns),
        )
        self.supervision = Supervision(
            self.notifier, status_window(self.rate_hz), self._status_line, self._warn
        )

    def _connect_and_loop(self) -> None:
        self.set_state(DaemonState.CONNECTING, "waiting for both drivers' heartbeats")
        try:
            self.drives.connect()
        except StopRequested:
            # Nothing was enabled yet: disable, for a drive an earlier run left enabled.
            self.begin_stop(
                "stop requested (SIGTERM, SIGINT or SIGHUP) while connecting", self.clock.now_ns()
            )
            return
        self.phase = Arming(self)
        self._loop()

    def _loop(self) -> None:
        """The cycles: arming in CONNECTING, ARMED, RUNNING, and the safe stop."""
        drives, schedule, perf = self.drives, self.schedule, compute_clock(self.clock.realtime)
        window_ns = int(self.config.settings.loop.receive_window * self.period_ns)
        handoff_every = max(1, round(_LOG_HANDOFF_S * self.rate_hz))
        # gc "freeze": the collector is off in the loop and runs here, after the torques.
        collect_between = self.clock.realtime and self.config.settings.loop.realtime.gc == "freeze"
        estimator = _Estimator(self.config, self.period_ns)
        handoff_due = 0  # the deadline index of the next hand-off of records to the log
        times = CycleTimes(now=perf)
        schedule.start()
        k = 0
        while True:
            deadline, wake = schedule.wait(k)
            self._cycle, self._deadline, self._pending_true = k, deadline, None
            times.cycle, times.deadline_ns, times.wake_ns = k, deadline, wake
            times.sync_start = perf()
            drives.begin_cycle(k, wake)
            times.sync_end = perf()
            # The window runs from the cycle's start, whenever that was: a late wake-up is not
            # taken for late drives. A cycle that woke so late that its window runs past the
            # next deadline overruns, and the loop skips that deadline.
            left, right = drives.read(k, wake, wake + window_ns)
            if self._held is not None and self._held[0].cycle < k:
                self._release_held_cycle()  # its grace (this cycle's receive window) is over
            times.read_end = perf()
            drives.supervise(wake, armed=self.state in (DaemonState.ARMED, DaemonState.RUNNING))
            estimate = estimator.update(left, right, wake)
            if self._stop_requested and self.state is not DaemonState.STOPPING:
                self.begin_stop("stop requested (SIGTERM, SIGINT or SIGHUP)", wake)
            self.phase.run_cycle(times, estimate)
            if self._finished:
                return
            if k >= handoff_due:
                handoff_due = k + handoff_every
                self._flush_records()
            if self.supervision.notifier.enabled:
                self.supervision.after_cycle(k, self._healthy(deadline))
            if collect_between:
                collect_if_due()
            k, skipped = schedule.next_cycle(k)
            if skipped:
                self.timing.overruns += skipped
                drives.count_skipped(skipped)

    def _healthy(self, deadline_ns: int) -> bool:
        """Armed or tracking, this deadline met, both heartbeats fresh (supervised above)."""
        return self.state in (DaemonState.ARMED, DaemonState.RUNNING) and (
            self.clock.now_ns() <= deadline_ns + self.period_ns
        )

    # ------------------------------------------------------------------ states

    def _realtime_settings(self) -> RealtimeSettings:
        rt = self.config.settings.loop.realtime
        if not self.clock.realtime:
            return RealtimeSettings()
        return RealtimeSettings(
            fifo_priority=rt.fifo_priority or None,
            cpu_affinity=rt.cpu_affinity,
            lock_memory=rt.lock_memory,
            gc_mode=rt.gc,  # type: ignore[arg-type]
        )

    def set_state(self, state: DaemonState, why: str) -> None:
        self.state = state
        level = LogLevel.ERROR if state is DaemonState.FAULT else LogLevel.INFO
        self._log(level, "state", f"{state.value}: {why}")
        self._report(f"{state.value}: {why}")

    def begin_stop(self, why: str, wake_ns: int) -> None:
        """STOPPING: the drives are disabled, with zero torque each cycle until they are."""
        self.set_state(DaemonState.STOPPING, why)
        self.notifier.stopping(self._status_line())
        self.drives.disable()
        self.phase = Stopping(self, wake_ns)

    def finish(self) -> None:
        """The safe stop is complete: the loop ends after this cycle."""
        self._flush_records()
        self._finished = True

    def _enter_fault(self, fault: DaemonFault) -> None:
        """Drives disabled, zero torque, reason recorded. Never raises."""

        def announce() -> None:
            self.set_state(DaemonState.FAULT, str(fault))
            self.notifier.stopping(f"state=FAULT {fault}")

        self.drives.fault_stop(announce)
        self._flush_records_after_fault()

    def _status_line(self) -> str:
        late = self.timing.recent_lateness_ns(status_window(self.rate_hz))
        jitter_max = max(late) / 1e3 if late else 0.0
        counts = self.drives.counts()
        return (
            f"state={self.state.value} rate={self.rate_hz:g}Hz jitter_max={jitter_max:.0f}us "
            f"overruns={self.timing.overruns} misses={self.drives.misses()} "
            f"crc_errors={counts['crc_errors']} counter_errors={counts['counter_errors']} "
            f"{self.drives.states()}"
        )

    # ------------------------------------------------------------------ records

    def _take_true_pose(
        self, x_m: float, y_m: float, theta_rad: float, cycles_ago: int, now_ns: int
    ) -> None:
        """Pair the emulator's true pose with the cycle it was latched in.

        It belongs to the current cycle, or to the previous one when it comes late, up to the
        end of this cycle's receive window; one that comes later still is logged on the true
        pose topic alone, paired with no cycle. Each is logged at the deadline of the cycle it
        was latched in, but never before the previous one nor after its arrival: the topic's
        times never go back (an arrival time did, before the next, paired, pose's deadline;
        so would the counter of a SYNC of the fault's stop).
        """
        true = (x_m, y_m, theta_rad)
        latched_ns = self._deadline - cycles_ago * self.period_ns
        t_ns = self._true_pose_ns = max(self._true_pose_ns, min(latched_ns, now_ns))
        held = self._held
        if cycles_ago == 0:
            self._pending_true = true  # this cycle's record is made after the controller
        elif (
            held is not None
            and self._cycles_between(held[0].cycle, self._cycle) == cycles_ago
            and math.isnan(held[0].true_x_m)
        ):
            record, row = held
            self._held = (
                record._replace(true_x_m=x_m, true_y_m=y_m, true_theta_rad=theta_rad),
                row,
            )
            if row >= 0:
                self.trace.true[row] = true
        self.records.append(TruePoseRecord(t_ns, *true))

    def _cycles_between(self, earlier: int, later: int) -> int:
        """`later - earlier` as the wire's cycle counter tells it (modulo its range)."""
        modulus = self.drives.counter_modulus
        return (later - earlier) % modulus if modulus else later - earlier

    def _release_held_cycle(self) -> None:
        if self._held is not None:
            self.records.append(self._held[0])
            self._held = None

    def record_cycle(
        self,
        times: CycleTimes,
        t_s: float,
        compute_ns: int,
        send_ns: int,
        est: RobotState,
        ref: ReferenceSample,
        out: ControlOutput,
    ) -> None:
        true = self._pending_true or _NO_POSE
        self._pending_true = None
        lateness_ns = times.wake_ns - times.deadline_ns
        trace = self.trace
        row = len(trace.t_s)
        if row < self._trace_limit:
            trace.t_s.append(t_s)
            trace.est.append((est.x_m, est.y_m, est.theta_rad))
            trace.ref.append((ref.x_m, ref.y_m, ref.theta_rad))
            trace.torque.append((out.tau_right_nm, out.tau_left_nm))
            trace.true.append(true)
        else:
            row = -1
        timing = self.timing
        if len(timing.lateness_ns) < timing.limit:
            timing.lateness_ns.append(lateness_ns)
            timing.compute_ns.append(compute_ns)
            timing.send_ns.append(send_ns)
        else:
            timing.overwrite_oldest(lateness_ns, compute_ns, send_ns)
        # The previous cycle's record was released after this cycle's receive window.
        record = CycleRecord(
            times.cycle,
            t_s,
            times.deadline_ns,
            lateness_ns,
            compute_ns,
            send_ns,
            self.schedule.overran(times.deadline_ns),
            self.drives.missed_this_cycle(),
            *est,
            ref.x_m,
            ref.y_m,
            ref.theta_rad,
            ref.v_m_s,
            ref.w_rad_s,
            out.tau_right_nm,
            out.tau_left_nm,
            *true,
            tuple(out.internals),
        )
        self._held = (record, row)

    def _flush_records(self) -> None:
        if self.records:
            batch = self.records.take()
            if self.log is not None:
                self.log.put_batch(batch)

    def _flush_records_after_fault(self) -> None:
        """Flush at the end of a run: a log that fails now (a full disk under the lockstep
        loop's inline writer) is a warning, so that the run still ends with its result."""
        try:
            self._flush_records()
        except Exception as exc:
            message = f"the run log lost its last records: {type(exc).__name__}: {exc}"
            self.warnings.append(message)
            self._report(f"warning: {message}")

    def _log(self, level: LogLevel, name: str, message: str) -> None:
        self.records.append(LogRecord(self.clock.now_ns(), int(level), name, message))

    def _warn(self, message: str) -> None:
        self.warnings.append(message)
        self._log(LogLevel.WARNING, "daemon", message)
        self._report(f"warning: {message}")


class _Estimator:
    """Odometry on the cycles both wheels were read in; the last estimate on a miss."""

    def __init__(self, config: DaemonConfig, period_ns: int) -> None:
        start = config.scenario.initial_pose
        self.odometry = Odometry(config.scenario.robot, start.x_m, start.y_m, start.theta_rad)
        self._period_s = period_ns / 1e9
        self._last_sample_ns: int | None = None

    def update(self, left: WheelSample, right: WheelSample, wake_ns: int) -> RobotState:
        if not (left.fresh and right.fresh):
            return self.odometry.state  # a miss: go on with the last good sample
        last = self._last_sample_ns
        sample_s = self._period_s if last is None else (wake_ns - last) / 1e9
        self._last_sample_ns = wake_ns
        return self.odometry.update(
            right.counts, left.counts, sample_s, right.speed_rad_s, left.speed_rad_s
        )
