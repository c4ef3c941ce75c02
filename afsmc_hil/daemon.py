"""The control daemon: connect to both drivers, run the fixed-rate loop, stop safely.

One cycle (architecture.md): at the absolute deadline t_k send SYNC(k); collect both drivers'
ENCODER replies until the receive window closes; odometry, reference at t_k, controller;
check the torques; send one TORQUE frame; hand the cycle's records to the logger. A missing,
late or rejected reply is a miss (the cycle goes on with the last good sample); `miss_limit`
consecutive misses of one driver is a fault. Overruns are counted and the loop skips ahead.

States: INIT -> CONNECTING (both HEARTBEATs, protocol version, parameters pushed, SYNC running,
ENABLE sent) -> ARMED (both drivers ENABLED, zero torque, READY=1) -> RUNNING -> STOPPING (zero
torque, DISABLE) -> DONE; any state -> FAULT, which sends zero torque, disables the drivers,
records the reason and ends the run with a non-zero exit code.

The loop runs on any `Clock`: the monotonic wall clock on a robot, or a lockstep clock against
the emulator, where the same code runs a 20 s scenario in well under a second.
"""

from __future__ import annotations

import array
import enum
import math
import os
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from afsmc_hil.clock import Clock, wait_until
from afsmc_hil.config import (
    DRIVER_HEARTBEAT_PERIOD_MS,
    RUN_UNTIL_STOPPED_WINDOW_S,
    SPIN_MIN_SLEEP,
    DaemonConfig,
)
from afsmc_hil.controller import ControlOutput
from afsmc_hil.controllers import make_controller
from afsmc_hil.log_sink import LogSink
from afsmc_hil.metrics import TrackingMetrics, run_metrics
from afsmc_hil.odometry import Odometry
from afsmc_hil.realtime import (
    RealtimeSettings,
    apply_realtime,
    collect_if_due,
    has_cpu_affinity,
    restore_realtime,
)
from afsmc_hil.references import ReferenceSample
from afsmc_hil.robot import RobotState
from afsmc_hil.runlog import CanRecord, CycleRecord, LogLevel, LogRecord, Record, TruePoseRecord
from afsmc_hil.sd_notify import Notifier
from afsmc_hil.transport import Transport, TransportError
from firmware_protocol import (
    BROADCAST_NODE_ID,
    SYNC_ID,
    TORQUE_ID,
    Command,
    CommandCode,
    DriverState,
    Encoder,
    EncoderStatus,
    Fault,
    FaultCode,
    Frame,
    Heartbeat,
    ParamResponse,
    ParamStatus,
    ProtocolError,
    ProtocolVersion,
    Sync,
    Torque,
    TruePose,
    WheelSide,
    decode,
    encoder_checker,
    is_compatible,
    unwrap_true_position,
    write_request,
)
from firmware_protocol import PROTOCOL_VERSION as HOST_PROTOCOL_VERSION


class DaemonState(enum.Enum):
    INIT = "INIT"
    CONNECTING = "CONNECTING"
    ARMED = "ARMED"
    RUNNING = "RUNNING"
    STOPPING = "STOPPING"
    DONE = "DONE"
    FAULT = "FAULT"


class FaultCause(enum.Enum):
    """Why a run ended in FAULT; the value is what the log and the exit message say."""

    CONNECT_TIMEOUT = "driver not found"
    PROTOCOL_VERSION = "incompatible protocol version"
    WHEEL_SIDE = "driver wheel side does not match its node id"
    PARAMETER = "parameter not accepted"
    ARM_TIMEOUT = "driver not enabled"
    ENCODER_MISSES = "encoder frames missed"
    HEARTBEAT_STALE = "heartbeat stale"
    DRIVER_FAULT = "driver fault"
    TORQUE_INVALID = "computed torque not finite or out of range"
    RUNAWAY = "tracking error beyond the safety limit"
    TRANSPORT = "bus failure"
    STOP_TIMEOUT = "driver not disabled"
    ANOTHER_CONTROLLER = "another controller on the bus"
    INTERNAL = "internal error"


#: The process exit code of each way a run can end (DONE is 0).
EXIT_FAULT = 1
EXIT_CONFIG = 2


_COMMAND_RETRY_NS = 100_000_000
"""While CONNECTING, ENABLE goes again this often until both drivers report ENABLED; while
STOPPING, DISABLE until both report IDLE."""


_DRIVER_STATE_BITS = int(EncoderStatus.ENABLED | EncoderStatus.FAULT)
"""The bits of an ENCODER's status that say what state its driver is in; plain ints, since an
IntFlag's `&` runs enum code (about 1.4 us a driver, each cycle)."""
_ENABLED_BITS = int(EncoderStatus.ENABLED)

_LOG_HANDOFF_S = 0.01
"""The loop hands its records to the run log once per this much loop time (every 10th cycle at
1 kHz, every 2nd at 200 Hz): on the wall clock each hand-off wakes the writer process, which
then takes the CPU time the drivers' side may need, and a batch costs less per record."""

_DRAIN_LIMIT_S = 0.25
"""The longest the connect spends discarding what queued up before it: a flood that arrives
faster than it is read must not hold the start up (what comes during the drain is fresh)."""

_LONGEST_DRIVER_WATCHDOG_S = 1.0
"""The longest watchdog timeout a driver takes (PROTOCOL.md, `watchdog_timeout_ms`): a driver
that stays ENABLED this long without a TORQUE on the bus has a live controller behind it, or
none at all; a live one would have sent a TORQUE in that time."""

_SYNC_FRAMES = tuple(Sync(counter).encode() for counter in range(256))
"""The SYNC frame of each counter value, made once: the first thing each cycle sends."""


class _StopRequested(Exception):
    """A stop was requested before the cycles began."""


class DaemonFault(Exception):
    """Raised inside the daemon to enter FAULT; carries the cause and a message naming things."""

    def __init__(self, cause: FaultCause, message: str) -> None:
        super().__init__(f"{cause.value}: {message}")
        self.cause = cause
        self.message = message


@dataclass(slots=True)
class DriverLink:
    """What the daemon knows about one driver."""

    node_id: int
    side: WheelSide
    checker: Any
    heartbeat: Heartbeat | None = None
    heartbeat_ns: int = 0
    heartbeats: int = 0  # HEARTBEATs received in this run
    misses_in_a_row: int = 0
    misses: int = 0
    counts: int = 0
    speed_rad_s: float = 0.0
    status: int = 0  # EncoderStatus bits of the last accepted ENCODER
    fresh: bool = False  # an accepted ENCODER this cycle
    fault_frame: Fault | None = None
    rebooted: bool = False  # a HEARTBEAT in BOOT after the parameters were first written

    @property
    def state(self) -> DriverState | None:
        return None if self.heartbeat is None else self.heartbeat.state

    @property
    def name(self) -> str:
        return f"{self.side.name.lower()} driver (node {self.node_id})"


@dataclass
class Timing:
    """Per-cycle timing, kept compactly for the summary: the lateness and compute samples (and
    so `cycles`) of the RUNNING phase; `overruns` of the whole loop, arming and stop included,
    as the drivers' encoder misses are.

    A cycle's samples are appended until there are `limit` of them; then each one takes the
    place of the oldest (`overwrite_oldest`), so that only the last `limit` cycles are kept.
    """

    lateness_ns: array.array[int] = field(default_factory=lambda: array.array("q"))
    compute_ns: array.array[int] = field(default_factory=lambda: array.array("q"))
    overruns: int = 0
    limit: int = sys.maxsize
    next_slot: int = 0  # once full: where the oldest sample is
    overwritten: int = 0

    @property
    def cycles(self) -> int:
        return len(self.lateness_ns) + self.overwritten

    def overwrite_oldest(self, lateness_ns: int, compute_ns: int) -> None:
        i = self.next_slot
        self.lateness_ns[i] = lateness_ns
        self.compute_ns[i] = compute_ns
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
        return {
            "rate_hz": rate_hz,
            "cycles": self.cycles,
            "overruns": self.overruns,
            **loop_time_figures(late, comp),
            **counts,
        }


def loop_time_figures(lateness_us: np.ndarray, compute_us: np.ndarray) -> dict[str, float]:
    """Percentiles of wake-up lateness and compute time, in microseconds; 0 for no cycles.
    Pure computation: the daemon's summary and the log analysis both use it."""

    def pct(values: np.ndarray, q: float) -> float:
        return float(np.percentile(values, q)) if values.size else 0.0

    return {
        "jitter_p50_us": pct(lateness_us, 50),
        "jitter_p99_us": pct(lateness_us, 99),
        "jitter_max_us": float(lateness_us.max()) if lateness_us.size else 0.0,
        "compute_p50_us": pct(compute_us, 50),
        "compute_p99_us": pct(compute_us, 99),
    }


_NO_POSE = (math.nan, math.nan, math.nan)
_new_tuple = tuple.__new__
"""Builds a NamedTuple record from a tuple without its Python-level ``__new__``."""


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
        s = config.settings
        self.period_ns = round(1e9 / config.rate_hz)
        self.rate_hz = config.rate_hz
        self.left = DriverLink(
            s.bus.left_node_id, WheelSide.LEFT, encoder_checker(s.bus.left_node_id)
        )
        self.right = DriverLink(
            s.bus.right_node_id, WheelSide.RIGHT, encoder_checker(s.bus.right_node_id)
        )
        self.drivers = (self.left, self.right)
        self._by_node = {d.node_id: d for d in self.drivers}
        self._miss_limit = s.loop.miss_limit
        self._heartbeat_timeout_ns = int(s.safety.heartbeat_timeout_s * 1e9)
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
        self._stop_requested = False
        self._records: list[Record] = []
        # Keyed by (node id, parameter id, tag): an answer is the one to its own request.
        self._param_answers: dict[tuple[int, int, int], ParamResponse] = {}
        self._foreign_syncs = 0  # SYNC and TORQUE frames on the bus: another host's, never ours
        self._foreign_torques = 0
        self._bus_touched = False  # a frame of this daemon has gone out
        self._true_xy = (config.scenario.initial_pose.x_m, config.scenario.initial_pose.y_m)
        self._true_pose_ns = -(2**63)  # when the last TRUE_POSE was logged
        self._pending_true: tuple[float, float, float] | None = None
        # The last cycle's record waits one cycle for a TRUE_POSE that comes late (see
        # `_take_true_pose`), with its trace row.
        self._held: tuple[CycleRecord, int] | None = None
        self._unknown_frames = 0
        self._cycle = 0
        self._torque_cycle = -1  # the cycle whose TORQUE went out last
        self._solicited = False  # lockstep: DISABLE sent once to ask for the HEARTBEATs
        self._enable_sent = False  # from then on either driver may be ENABLED
        self._params_written = False  # from then on a driver that restarts has lost them
        self._deadline = 0

    # ------------------------------------------------------------------ public

    def request_stop(self) -> None:
        """Ask for the safe stop at the next cycle (signal handlers call this)."""
        self._stop_requested = True

    def run(self) -> RunResult:
        """Run until DONE or FAULT. Never raises for anything that happens on the bus; a
        KeyboardInterrupt or SystemExit goes on up after the drivers' safe stop."""
        cause: FaultCause | None = None
        message = ""
        settings = self._realtime_settings()
        applied = apply_realtime(settings)
        try:
            if settings.cpu_affinity and self.log is not None and has_cpu_affinity():
                problem = self.log.keep_off_cpus(os.sched_getaffinity(0))
                if problem is not None:
                    applied.warnings.append(problem)
            for warning in applied.warnings:
                self._warn(warning)
            try:
                self._connect()
            except _StopRequested:
                # Nothing was enabled yet: DISABLE, for a driver an earlier run left enabled.
                self._begin_stop("stop requested (SIGTERM, SIGINT or SIGHUP) while connecting")
            else:
                self._loop()
            self._set_state(DaemonState.DONE, "safe stop complete")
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
            # `afsmc-hil run` (a script, a notebook): the drivers stop, then it goes on up.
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
        return self.timing.summary(
            self.rate_hz,
            encoder_misses=sum(d.misses for d in self.drivers),
            crc_errors=sum(d.checker.counts.crc for d in self.drivers),
            counter_errors=sum(_counter_errors(d) for d in self.drivers),
            log_drops=self.log.drops if self.log else 0,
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

    def _set_state(self, state: DaemonState, why: str) -> None:
        self.state = state
        level = LogLevel.ERROR if state is DaemonState.FAULT else LogLevel.INFO
        self._log(level, "state", f"{state.value}: {why}")
        self._report(f"{state.value}: {why}")

    def _connect(self) -> None:
        """CONNECTING up to the start of the cycles: HEARTBEATs, version, side, parameters.

        Nothing that queued up before the connect is acted on (it is logged, then discarded),
        and nothing is sent while another controller's SYNC or TORQUE frames are on the bus.
        """
        safety = self.config.settings.safety
        self._set_state(DaemonState.CONNECTING, "waiting for both drivers' heartbeats")
        if self.clock.free_running:
            # On a simulated clock no time passes before the first SYNC: what is queued is
            # current.
            self._discard_stale_frames()
        self._wait_for(
            lambda: self._another_controller_seen() or all(_heard_from(d) for d in self.drivers),
            safety.connect_timeout_s,
            lambda: DaemonFault(
                FaultCause.CONNECT_TIMEOUT,
                "no HEARTBEAT in IDLE or FAULT within "
                f"{safety.connect_timeout_s} s from "
                + ", ".join(d.name for d in self.drivers if not _heard_from(d)),
            ),
        )
        self._refuse_if_another_controller()
        for d in self.drivers:
            self._check_identity(d)
        if any(d.state is DriverState.ENABLED for d in self.drivers):
            self._listen_for_a_live_controller()
        self._bus_touched = True
        if any(d.state is DriverState.ENABLED for d in self.drivers):
            # Start from a known state.
            self._send(Command(BROADCAST_NODE_ID, CommandCode.DISABLE).encode())
        tag = 0
        self._params_written = True
        for d in self.drivers:
            for name, value in (
                ("torque_limit_nm", safety.torque_limit_nm),
                ("watchdog_timeout_ms", safety.driver_watchdog_ms),
            ):
                tag += 1
                self._write_param(d, name, value, tag)

    def _check_identity(self, d: DriverLink) -> None:
        """The driver's HEARTBEAT speaks a compatible protocol and names the right wheel."""
        hb = d.heartbeat
        assert hb is not None
        version = ProtocolVersion(hb.protocol_major, hb.protocol_minor)
        if not is_compatible(version, HOST_PROTOCOL_VERSION):
            raise DaemonFault(
                FaultCause.PROTOCOL_VERSION,
                f"{d.name} speaks protocol {version}, the daemon {HOST_PROTOCOL_VERSION}",
            )
        if hb.wheel_side is not d.side:
            raise DaemonFault(
                FaultCause.WHEEL_SIDE,
                f"{d.name} reports wheel side {hb.wheel_side.name}; set its wheel_side "
                "parameter or swap bus.left_node_id and bus.right_node_id",
            )

    def _listen_for_a_live_controller(self) -> None:
        """Drivers ENABLED: left so by an earlier run that died, or kept so by a controller
        that is alive, which sends a TORQUE within the drivers' watchdog timeout. Listen that
        long (or until they leave ENABLED) before anything is sent."""
        self._handle_frames_until(
            lambda: (
                self._another_controller_seen()
                or all(d.state is not DriverState.ENABLED for d in self.drivers)
            ),
            _LONGEST_DRIVER_WATCHDOG_S + DRIVER_HEARTBEAT_PERIOD_MS / 1e3,
        )
        self._refuse_if_another_controller()

    def _write_param(self, d: DriverLink, name: str, value: float, tag: int) -> None:
        """One PARAM write, answered OK, or a PARAMETER fault naming driver and parameter.

        The answer is the PARAM_RESPONSE of this driver, parameter and tag: any other on the
        bus (another host's exchange, garbage that decodes) is not taken for it."""
        request = write_request(d.node_id, name, value, tag)
        key = (d.node_id, request.param_id, tag)
        self._send(request.encode())
        self._wait_for(
            lambda: key in self._param_answers or self._another_controller_seen(),
            self.config.settings.safety.connect_timeout_s,
            lambda: DaemonFault(
                FaultCause.PARAMETER, f"{d.name} did not answer the write of {name}"
            ),
        )
        self._refuse_if_another_controller()
        answer = self._param_answers.pop(key)
        if answer.status is not ParamStatus.OK:
            raise DaemonFault(
                FaultCause.PARAMETER, f"{d.name} refused {name} = {value}: {answer.status.name}"
            )

    def _wait_for(
        self, done: Callable[[], bool], timeout_s: float, fault: Callable[[], DaemonFault]
    ) -> None:
        """Handle frames until `done()`, else raise `fault()`; outside the cycles, before SYNC
        runs. A requested stop ends the wait (`_StopRequested`)."""
        if not self._handle_frames_until(done, timeout_s, solicit=True):
            raise fault()

    def _handle_frames_until(
        self, done: Callable[[], bool], timeout_s: float, *, solicit: bool = False
    ) -> bool:
        """Handle frames until `done()` (True) or `timeout_s` passes (False); in lockstep also
        once nothing more arrives. What is received goes to the log as it comes.

        With `solicit`, a lockstep wait that receives nothing asks the drivers for their
        HEARTBEATs once: in lockstep no time passes before the first SYNC, so drivers started
        before this daemon listened sent their boot HEARTBEATs to no one and send no more.
        DISABLE, which changes nothing for a driver not enabled, is answered with one.
        """
        deadline = time.monotonic() + timeout_s
        reply_timeout = self.config.settings.loop.lockstep_reply_timeout_s
        while not done():
            self._flush_records()
            if self._stop_requested:
                raise _StopRequested
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            frame = self.transport.recv(
                min(remaining, 0.05) if self.clock.realtime else min(remaining, reply_timeout)
            )
            if frame is None:
                if self.clock.realtime:
                    continue
                if solicit and not self._solicited:
                    self._solicited = self._bus_touched = True
                    self._send(Command(BROADCAST_NODE_ID, CommandCode.DISABLE).encode())
                    continue
                return False  # in lockstep nothing arrives that has not arrived by now
            self._handle(frame, self.clock.now_ns(), expected_counter=None)
        return True

    def _discard_stale_frames(self) -> None:
        """Log, then discard, what the bus queued before the connect (HEARTBEATs seconds old,
        another run's PARAM_RESPONSEs): for at most `_DRAIN_LIMIT_S`."""
        end = time.monotonic() + _DRAIN_LIMIT_S
        discarded = 0
        while time.monotonic() < end:
            frame = self.transport.recv(0.0)
            if frame is None:
                break
            self._records.append(CanRecord(self.clock.now_ns(), False, *frame))
            discarded += 1
        if discarded:
            self._log(
                LogLevel.INFO,
                "bus",
                f"discarded {discarded} frames that were received before the connect",
            )

    def _another_controller_seen(self) -> bool:
        return self._foreign_syncs + self._foreign_torques > 0

    def _refuse_if_another_controller(self) -> None:
        """Another host's SYNC or TORQUE: two controllers must never drive one pair of
        drivers. Raised before this daemon has sent anything, it ends the run touching
        nothing (`_enter_fault`); in the cycles, with the usual fault stop."""
        if self._another_controller_seen():
            raise DaemonFault(
                FaultCause.ANOTHER_CONTROLLER,
                "another controller is active on this bus: "
                f"{self._foreign_syncs} SYNC (0x{SYNC_ID:03X}) and {self._foreign_torques} "
                f"TORQUE (0x{TORQUE_ID:03X}) frames from another host; stop it before "
                "starting this one",
            )

    def _loop(self) -> None:
        """The cycles: arming in CONNECTING, ARMED, RUNNING, and the safe stop."""
        settings = self.config.settings
        period = self.period_ns
        window_ns = int(settings.loop.receive_window * period)
        duration = self.config.duration_s
        run_cycles = None if duration is None else round(duration * self.rate_hz) + 1
        scenario = self.config.scenario
        controller = make_controller(scenario.robot, scenario.controller)
        start = scenario.initial_pose
        odometry = Odometry(scenario.robot, start.x_m, start.y_m, start.theta_rad)
        reference = scenario.reference
        torque_limit = settings.safety.torque_limit_nm + 1e-9
        max_error = settings.safety.max_position_error_m
        realtime = self.clock.realtime
        perf = time.perf_counter_ns
        status_every = status_window(self.rate_hz)
        status_due = 0  # the deadline index of the next STATUS (k skips some after overruns)
        handoff_every = max(1, round(_LOG_HANDOFF_S * self.rate_hz))
        handoff_due = 0  # the deadline index of the next hand-off of records to the log

        arm_deadline = enable_again = 0
        stop_deadline = disable_again = 0
        k_running = 0  # the deadline index at which RUNNING began: t = 0 on the reference
        last_sample_ns: int | None = None
        last_watchdog_s = -math.inf
        ready_pending = False  # READY=1 not yet taken by the service manager
        notify_warned = False
        spin_ns = int(settings.loop.realtime.spin * period) if realtime else 0
        min_sleep_ns = int(SPIN_MIN_SLEEP * period)
        # gc "freeze": the collector is off in the loop and runs here, after the TORQUE.
        collect_between = realtime and settings.loop.realtime.gc == "freeze"

        t0 = self.clock.now_ns()
        k = 0
        while True:
            deadline = t0 + k * period
            wait_until(self.clock, deadline, spin_ns, min_sleep_ns)
            wake = self.clock.now_ns()
            self._cycle, self._deadline = k, deadline
            self._pending_true = None
            t_a = perf()
            self._send(_SYNC_FRAMES[k & 0xFF], wake)
            t_b = perf()
            for d in self.drivers:
                d.fresh = False
            # The window runs from this cycle's SYNC, whenever that went: a late wake-up is not
            # taken for late drivers. A cycle that woke so late that its window runs past the
            # next deadline overruns, and the loop skips that deadline (below).
            self._receive(k, wake, wake + window_ns)
            if self._held is not None and self._held[0].cycle < k:
                self._release_held_cycle()  # its grace (this cycle's receive window) is over
            t_c = perf()
            self._check_drivers(wake)

            if self.left.fresh and self.right.fresh:
                sample_s = period / 1e9 if last_sample_ns is None else (wake - last_sample_ns) / 1e9
                last_sample_ns = wake
                estimate = odometry.update(
                    self.right.counts,
                    self.left.counts,
                    sample_s,
                    self.right.speed_rad_s,
                    self.left.speed_rad_s,
                )
            else:
                estimate = odometry.state  # a miss: go on with the last good sample

            if self._stop_requested and self.state is not DaemonState.STOPPING:
                self._begin_stop("stop requested (SIGTERM, SIGINT or SIGHUP)")
                stop_deadline = wake + int(settings.safety.stop_timeout_s * 1e9)
                disable_again = wake + _COMMAND_RETRY_NS

            state = self.state
            if state is DaemonState.CONNECTING:
                if k == 0:
                    self._enable()
                    arm_deadline = wake + int(settings.safety.arm_timeout_s * 1e9)
                    enable_again = wake + _COMMAND_RETRY_NS
                elif all(d.state is DriverState.ENABLED for d in self.drivers):
                    self._set_state(DaemonState.ARMED, "both drivers enabled, zero torque")
                    ready_pending = self.notifier.enabled and not self.notifier.ready(
                        self._status_line()
                    )
                elif wake > arm_deadline:
                    raise DaemonFault(
                        FaultCause.ARM_TIMEOUT,
                        f"not ENABLED within {settings.safety.arm_timeout_s} s: "
                        + ", ".join(
                            self._driver_problem(d)
                            for d in self.drivers
                            if d.state is not DriverState.ENABLED
                        ),
                    )
                elif wake >= enable_again:
                    # ENABLE, or the HEARTBEAT that answers it, was lost: ask again (an ENABLED
                    # driver answers with a HEARTBEAT and stays as it is).
                    self._send(Command(BROADCAST_NODE_ID, CommandCode.ENABLE).encode())
                    enable_again = wake + _COMMAND_RETRY_NS
            elif state is DaemonState.ARMED:
                self._set_state(DaemonState.RUNNING, f"tracking with {controller.name}")
                k_running = k

            if self.state is DaemonState.RUNNING:
                # Deadline time, not a count of cycles run: after an overrun the reference
                # jumps ahead with the clock, as the robot does.
                t_s = (k - k_running) / self.rate_hz
                ref = reference.sample(t_s)
                out = controller.step(estimate, ref)
                tau_right, tau_left = out.tau_right_nm, out.tau_left_nm
                if not (
                    math.isfinite(tau_right)
                    and math.isfinite(tau_left)
                    and abs(tau_right) <= torque_limit
                    and abs(tau_left) <= torque_limit
                ):
                    raise DaemonFault(
                        FaultCause.TORQUE_INVALID,
                        f"{controller.name} computed right {tau_right!r} N m, left "
                        f"{tau_left!r} N m (limit {settings.safety.torque_limit_nm} N m); "
                        "not sent",
                    )
                error_m = math.hypot(estimate.x_m - ref.x_m, estimate.y_m - ref.y_m)
                if error_m > max_error:
                    raise DaemonFault(
                        FaultCause.RUNAWAY,
                        f"estimated position {error_m:.3f} m from the reference "
                        f"(limit {max_error} m)",
                    )
                self._send(Torque(k & 0x0F, tau_left, tau_right).encode())
                self._torque_cycle = k
                t_d = perf()
                compute_ns = (t_b - t_a) + (t_d - t_c)
                overrun = realtime and self.clock.now_ns() > deadline + period
                self._record_cycle(
                    k, t_s, deadline, wake - deadline, compute_ns, overrun, estimate, ref, out
                )
                if run_cycles is not None and k - k_running + 1 >= run_cycles:
                    self._begin_stop(f"duration of {duration:g} s reached")
                    stop_deadline = wake + int(settings.safety.stop_timeout_s * 1e9)
                    disable_again = wake + _COMMAND_RETRY_NS
            else:
                # Zero torque outside RUNNING: it feeds the watchdog of an enabled driver.
                self._send(Torque(k & 0x0F, 0.0, 0.0).encode())
                self._torque_cycle = k
                if self.state is DaemonState.STOPPING:
                    for d in self.drivers:
                        if d.state is DriverState.FAULT or d.fault_frame is not None:
                            raise DaemonFault(
                                FaultCause.DRIVER_FAULT,
                                f"during the safe stop: {self._driver_problem(d)}",
                            )
                    if all(d.state is DriverState.IDLE for d in self.drivers):
                        self._flush_records()
                        return
                    if wake > stop_deadline:
                        raise DaemonFault(
                            FaultCause.STOP_TIMEOUT,
                            f"not IDLE within {settings.safety.stop_timeout_s} s after "
                            "DISABLE: "
                            + ", ".join(
                                self._driver_problem(d)
                                for d in self.drivers
                                if d.state is not DriverState.IDLE
                            ),
                        )
                    if wake >= disable_again:
                        # DISABLE, or the HEARTBEAT that answers it, was lost: ask again (an IDLE
                        # driver answers with a HEARTBEAT and stays as it is).
                        self._send(Command(BROADCAST_NODE_ID, CommandCode.DISABLE).encode())
                        disable_again = wake + _COMMAND_RETRY_NS
            if k >= handoff_due:
                handoff_due = k + handoff_every
                self._flush_records()

            if self.notifier.enabled:
                now_s = time.monotonic()
                interval = self.notifier.watchdog_interval_s
                # Healthy: armed or tracking, this deadline met, both heartbeats fresh (checked
                # above). systemd arms its watchdog at READY=1, so none is due before ARMED.
                healthy = self.state in (DaemonState.ARMED, DaemonState.RUNNING) and (
                    self.clock.now_ns() <= deadline + period
                )
                # A ping the socket refused goes again next cycle: the next one due would come
                # a whole WatchdogSec after the last that arrived, as systemd kills.
                if (
                    interval is not None
                    and healthy
                    and now_s - last_watchdog_s >= interval
                    and self.notifier.watchdog()
                ):
                    last_watchdog_s = now_s
                if k >= status_due:
                    status_due = k + status_every
                    if ready_pending and healthy:
                        # READY=1 goes once; one the manager's socket refused (full, at a busy
                        # boot) would leave systemd waiting for it until the start timed out.
                        ready_pending = not self.notifier.ready(self._status_line())
                    else:
                        self.notifier.status(self._status_line())
                if self.notifier.last_error is not None and not notify_warned:
                    notify_warned = True
                    self._warn(
                        "cannot notify the service manager at NOTIFY_SOCKET="
                        f"{self.notifier.socket_name}: {self.notifier.last_error}; it does not "
                        "see READY, WATCHDOG or STATUS from this daemon while that lasts"
                    )

            if collect_between:
                collect_if_due()

            # Next deadline; after an overrun skip ahead instead of bursting to catch up.
            k += 1
            now = self.clock.now_ns()
            if now > t0 + k * period:
                behind = (now - t0) // period + 1
                if (behind - k + 1) % 16 == 0:
                    # The E2E counters (SYNC's low 4 bits) would repeat the last cycle's, and a
                    # repeated counter is rejected, here as by the drivers: one deadline more.
                    behind += 1
                self.timing.overruns += behind - k
                for d in self.drivers:
                    if not d.fresh:
                        # The periods skipped count against a driver that missed this cycle:
                        # loop.miss_limit is periods without its ENCODER, however late the
                        # loop (a silent driver's window runs past the next deadline).
                        d.misses_in_a_row += behind - k
                k = behind

    def _check_drivers(self, now_ns: int) -> None:
        """The faults that end any phase: misses, stale heartbeats, a driver that dropped out."""
        limit = self._miss_limit
        timeout_ns = self._heartbeat_timeout_ns
        if self._another_controller_seen():
            self._refuse_if_another_controller()
        for d in self.drivers:
            if d.rebooted:
                # Re-enabled now, it would run on the torque limit and watchdog timeout of
                # its flash, not those of this configuration.
                raise DaemonFault(
                    FaultCause.DRIVER_FAULT,
                    f"{d.name} restarted (a HEARTBEAT in BOOT) after its parameters were "
                    "written, and lost them",
                )
            if d.fresh:
                d.misses_in_a_row = 0
            else:
                d.misses += 1
                d.misses_in_a_row += 1
                if d.misses_in_a_row >= limit:
                    raise DaemonFault(
                        FaultCause.ENCODER_MISSES,
                        f"{d.name}: no good ENCODER in {d.misses_in_a_row} consecutive periods "
                        f"(limit {limit}); {_encoder_history(d)}",
                    )
            age_ns = now_ns - d.heartbeat_ns
            if age_ns > timeout_ns:
                raise DaemonFault(
                    FaultCause.HEARTBEAT_STALE,
                    f"{d.name}: last HEARTBEAT {age_ns / 1e6:.0f} ms ago "
                    f"(limit {timeout_ns / 1e6:.0f} ms)",
                )
        if self.state in (DaemonState.ARMED, DaemonState.RUNNING):
            for d in self.drivers:
                if d.state is not DriverState.ENABLED or d.fault_frame is not None:
                    raise DaemonFault(FaultCause.DRIVER_FAULT, self._driver_problem(d))
                # This cycle's ENCODER says at once what the next HEARTBEAT (up to 0.1 s, and
                # one more if that is lost) would: a driver that rebooted (its count restarted
                # at 0) or dropped into FAULT by itself must not be steered as if enabled.
                if d.fresh and int(d.status) & _DRIVER_STATE_BITS != _ENABLED_BITS:
                    raise DaemonFault(FaultCause.DRIVER_FAULT, self._encoder_problem(d))

    def _enable(self) -> None:
        """Clear a leftover watchdog fault, then ENABLE (zero TORQUE follows in this cycle)."""
        if any(d.state is DriverState.FAULT for d in self.drivers):
            self._clear_faults_or_refuse()
        self._enable_sent = True
        self._send(Command(BROADCAST_NODE_ID, CommandCode.ENABLE).encode())

    def _begin_stop(self, why: str) -> None:
        self._set_state(DaemonState.STOPPING, why)
        self.notifier.stopping(self._status_line())
        self._send(Command(BROADCAST_NODE_ID, CommandCode.DISABLE).encode())

    def _clear_faults_or_refuse(self) -> None:
        """A watchdog fault is what an earlier run leaves when it dies; anything else needs a
        person (afsmc-bringup clear-faults)."""
        for d in self.drivers:
            hb = d.heartbeat
            if (
                d.state is DriverState.FAULT
                and hb is not None
                and hb.fault_code is not FaultCode.WATCHDOG
            ):
                raise DaemonFault(
                    FaultCause.DRIVER_FAULT,
                    f"{d.name} is in FAULT {hb.fault_code.name} at start-up; find the cause, "
                    "then clear it with afsmc-bringup clear-faults",
                )
        self._send(Command(BROADCAST_NODE_ID, CommandCode.CLEAR_FAULTS).encode())
        for d in self.drivers:
            d.fault_frame = None

    def _enter_fault(self, fault: DaemonFault) -> None:
        """Drivers disabled, zero torque, reason recorded. Never raises.

        DISABLE first: it stops the power stage at once. The zero TORQUE is for a driver that
        missed the DISABLE; a driver accepts it only with the counter of the last SYNC and not
        twice, so if this cycle's TORQUE has gone already a new SYNC comes first. One lost
        frame must not leave a driver enabled on its last torque: DISABLE, SYNC and zero TORQUE
        go again every period until each driver that may be enabled answers with a HEARTBEAT
        that is not ENABLED, for at most `safety.stop_timeout_s` (`_confirm_disabled`).
        """
        if fault.cause is FaultCause.ANOTHER_CONTROLLER and not self._bus_touched:
            # Refused before anything went out (another controller is on the bus): sending
            # DISABLE now would stop that controller's drivers.
            self._set_state(DaemonState.FAULT, str(fault))
            self.notifier.stopping(f"state=FAULT {fault}")
            self._flush_records_after_fault()
            return
        # Before ENABLE only a driver an earlier run left enabled can be; after it, either.
        at_risk = [d for d in self.drivers if self._enable_sent or d.state is DriverState.ENABLED]
        heartbeats_before = [d.heartbeats for d in at_risk]
        counter = self._cycle
        if self._torque_cycle == counter:
            counter += 1
        bus_ok = self._send_fault_stop(counter, with_sync=counter != self._cycle)
        self._set_state(DaemonState.FAULT, str(fault))
        self.notifier.stopping(f"state=FAULT {fault}")
        if bus_ok and at_risk:
            self._confirm_disabled(at_risk, heartbeats_before, counter)
        self._flush_records_after_fault()

    def _send_fault_stop(self, counter: int, *, with_sync: bool) -> bool:
        """DISABLE, the SYNC of `counter` if asked, zero TORQUE; False if the bus refused any."""
        frames = [Command(BROADCAST_NODE_ID, CommandCode.DISABLE).encode()]
        if with_sync:
            frames.append(Sync(counter & 0xFF).encode())
        frames.append(Torque(counter & 0x0F, 0.0, 0.0).encode())
        sent_all = True
        for frame in frames:
            try:
                self._send(frame)
            except Exception:  # the bus is gone: the drivers' watchdogs stop the motors
                sent_all = False
        return sent_all

    def _confirm_disabled(
        self, drivers: list[DriverLink], heartbeats_before: list[int], counter: int
    ) -> None:
        """Repeat the fault's stop each period until every one of `drivers` sent a HEARTBEAT
        not ENABLED since it began; bounded by `safety.stop_timeout_s` and never raises. A bus
        that refuses a frame or fails to receive ends it at once; so does, in lockstep, a peer
        that answers nothing within the bound (nothing arrives there that has not arrived by
        now)."""
        safety = self.config.settings.safety
        period = self.period_ns
        attempts = max(1, math.ceil(safety.stop_timeout_s * 1e9 / period))
        wall_end = time.monotonic() + safety.stop_timeout_s
        reply_timeout_s = self.config.settings.loop.lockstep_reply_timeout_s

        def confirmed() -> bool:
            return all(
                d.heartbeats > before and d.state is not DriverState.ENABLED
                for d, before in zip(drivers, heartbeats_before, strict=True)
            )

        clock = self.clock
        start_ns = clock.now_ns()
        try:
            for attempt in range(1, attempts + 1):
                due_ns = start_ns + attempt * period
                if clock.realtime:
                    while not confirmed():
                        remaining_s = (due_ns - clock.now_ns()) / 1e9
                        if remaining_s <= 0:
                            break
                        frame = self.transport.recv(remaining_s)
                        if frame is not None:
                            self._handle(frame, clock.now_ns(), expected_counter=None)
                else:
                    # A peer in another process takes wall time to answer, within the bound.
                    wait_s = min(reply_timeout_s, max(0.0, wall_end - time.monotonic()))
                    frame = self.transport.recv(wait_s)
                    if frame is None:
                        break
                    while frame is not None:
                        self._handle(frame, clock.now_ns(), expected_counter=None)
                        if confirmed():
                            break
                        frame = self.transport.recv(0.0)
                if confirmed():
                    return
                if attempt == attempts or time.monotonic() > wall_end:
                    break
                if not clock.realtime:
                    clock.sleep_until(due_ns)
                counter += 1
                if not self._send_fault_stop(counter, with_sync=True):
                    return
        except Exception:  # a receive failed: the bus is gone, the drivers' watchdogs act
            return
        names = ", ".join(
            d.name
            for d, before in zip(drivers, heartbeats_before, strict=True)
            if not (d.heartbeats > before and d.state is not DriverState.ENABLED)
        )
        self._warn(
            f"no HEARTBEAT from {names} said it left ENABLED within {safety.stop_timeout_s} s "
            "of the fault's DISABLE and zero TORQUE; a driver's own watchdog drops its torque "
            f"{safety.driver_watchdog_ms} ms after the last TORQUE it accepted"
        )

    def _driver_problem(self, d: DriverLink) -> str:
        if d.fault_frame is not None:
            f = d.fault_frame
            return f"{d.name} sent FAULT {f.fault_code.name} (detail {f.detail})"
        hb = d.heartbeat
        if hb is None:
            return f"{d.name} never sent a HEARTBEAT"
        if hb.state is DriverState.FAULT:
            return f"{d.name} is in FAULT {hb.fault_code.name}"
        return f"{d.name} is {hb.state.name}"

    def _encoder_problem(self, d: DriverLink) -> str:
        said = "FAULT" if d.status & EncoderStatus.FAULT else "not ENABLED"
        return f"{d.name} reports {said} in its ENCODER (status {d.status:#x}, count {d.counts})"

    def _status_line(self) -> str:
        late = self.timing.recent_lateness_ns(status_window(self.rate_hz))
        jitter_max = max(late) / 1e3 if late else 0.0
        drivers = " ".join(
            f"{d.side.name.lower()}={d.state.name if d.state is not None else '?'}"
            for d in self.drivers
        )
        return (
            f"state={self.state.value} rate={self.rate_hz:g}Hz jitter_max={jitter_max:.0f}us "
            f"overruns={self.timing.overruns} misses={sum(d.misses for d in self.drivers)} "
            f"crc_errors={sum(d.checker.counts.crc for d in self.drivers)} "
            f"counter_errors={sum(_counter_errors(d) for d in self.drivers)} {drivers}"
        )

    # ------------------------------------------------------------------ frames

    def _receive(self, k: int, wake_ns: int, window_end_ns: int) -> None:
        """Take frames until both ENCODERs of cycle k are in or the receive window closes."""
        transport = self.transport
        left, right = self.left, self.right
        if self.clock.realtime:
            while not (left.fresh and right.fresh):
                remaining = (window_end_ns - self.clock.now_ns()) / 1e9
                if remaining <= 0:
                    break
                frame = transport.recv(remaining)
                if frame is None:
                    break
                self._handle(frame, self.clock.now_ns(), k)
        else:
            timeout = self.config.settings.loop.lockstep_reply_timeout_s
            while not (left.fresh and right.fresh):
                frame = transport.recv(timeout)
                if frame is None:
                    break
                self._handle(frame, wake_ns, k)
        # Whatever else is already there (TRUE_POSE, heartbeats), without waiting.
        while True:
            frame = transport.recv(0.0)
            if frame is None:
                return
            self._handle(frame, self.clock.now_ns() if self.clock.realtime else wake_ns, k)

    def _handle(self, frame: Frame, now_ns: int, expected_counter: int | None) -> None:
        """Dispatch one received frame. Bad frames are counted, never raised."""
        arbitration_id, data = frame
        self._records.append(_new_tuple(CanRecord, (now_ns, False, arbitration_id, data)))
        for d in self.drivers:
            if arbitration_id == d.checker.arbitration_id:
                if expected_counter is None:
                    return  # outside the cycles nobody asked for it
                try:
                    enc: Encoder = d.checker.accept(frame, expected_counter & 0x0F)
                except ProtocolError:
                    return  # counted by the checker; the cycle treats it as a miss
                d.counts = enc.position_counts
                d.speed_rad_s = enc.speed_rad_s
                d.status = enc.status
                d.fresh = True
                return
        try:
            message = decode(frame)
        except ProtocolError:
            self._unknown_frames += 1
            return
        if isinstance(message, Heartbeat):
            sender = self._by_node.get(message.node_id)
            if sender is not None:
                sender.heartbeat = message
                sender.heartbeat_ns = now_ns
                sender.heartbeats += 1
                if message.state is DriverState.BOOT and self._params_written:
                    sender.rebooted = True
        elif isinstance(message, Fault):
            sender = self._by_node.get(message.node_id)
            if sender is not None:
                sender.fault_frame = message
                self._log(LogLevel.ERROR, "driver", self._driver_problem(sender))
        elif isinstance(message, ParamResponse):
            self._param_answers[(message.node_id, message.param_id, message.tag)] = message
        elif isinstance(message, TruePose):
            self._take_true_pose(message, now_ns)
        elif isinstance(message, (Sync, Torque)):
            self._count_another_hosts(message)

    def _count_another_hosts(self, message: Sync | Torque) -> None:
        """A bus does not give a sender its own frames back: a SYNC or TORQUE received is
        another host's."""
        if isinstance(message, Sync):
            self._foreign_syncs += 1
        else:
            self._foreign_torques += 1

    def _take_true_pose(self, pose: TruePose, now_ns: int) -> None:
        """Pair the emulator's true pose with the cycle it was latched in (its SYNC counter).

        It belongs to the current cycle, or to the previous one when it comes late, up to the
        end of this cycle's receive window; one that comes later still is logged on the true
        pose topic alone, paired with no cycle. Each is logged at the deadline of the cycle it
        was latched in (of the last 16, by its counter), but never before the previous one nor
        after its arrival: the topic's times never go back (an arrival time did, before the
        next, paired, pose's deadline; so would the counter of a SYNC of the fault's stop).
        """
        x = unwrap_true_position(self._true_xy[0], pose.x_m)
        y = unwrap_true_position(self._true_xy[1], pose.y_m)
        self._true_xy = (x, y)
        counter = pose.sync_counter & 0x0F
        true = (x, y, pose.theta_rad)
        latched_ns = self._deadline - ((self._cycle - counter) & 0x0F) * self.period_ns
        t_ns = self._true_pose_ns = max(self._true_pose_ns, min(latched_ns, now_ns))
        held = self._held
        if counter == self._cycle & 0x0F:
            self._pending_true = true  # this cycle's record is made after the controller
        elif held is not None and counter == held[0].cycle & 0x0F and math.isnan(held[0].true_x_m):
            record, row = held
            self._held = (record._replace(true_x_m=x, true_y_m=y, true_theta_rad=true[2]), row)
            if row >= 0:
                self.trace.true[row] = true
        self._records.append(TruePoseRecord(t_ns, *true))

    def _release_held_cycle(self) -> None:
        if self._held is not None:
            self._records.append(self._held[0])
            self._held = None

    def _send(self, frame: Frame, now_ns: int | None = None) -> None:
        try:
            self.transport.send(frame)
        except TransportError as exc:
            raise DaemonFault(FaultCause.TRANSPORT, str(exc)) from exc
        if now_ns is None:
            now_ns = self.clock.now_ns()
        self._records.append(_new_tuple(CanRecord, (now_ns, True, *frame)))

    # ------------------------------------------------------------------ records

    def _record_cycle(
        self,
        k: int,
        t_s: float,
        deadline: int,
        lateness: int,
        compute: int,
        overrun: bool,
        est: RobotState,
        ref: ReferenceSample,
        out: ControlOutput,
    ) -> None:
        true = self._pending_true or _NO_POSE
        self._pending_true = None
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
            timing.lateness_ns.append(lateness)
            timing.compute_ns.append(compute)
        else:
            timing.overwrite_oldest(lateness, compute)
        # The previous cycle's record was released after this cycle's receive window.
        self._held = (
            CycleRecord(
                k,
                t_s,
                deadline,
                lateness,
                compute,
                overrun,
                sum(1 for d in self.drivers if not d.fresh),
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
            ),
            row,
        )

    def _flush_records(self) -> None:
        if self._records:
            records, self._records = self._records, []
            if self.log is not None:
                self.log.put_batch(records)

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
        self._records.append(LogRecord(self.clock.now_ns(), int(level), name, message))

    def _warn(self, message: str) -> None:
        self.warnings.append(message)
        self._log(LogLevel.WARNING, "daemon", message)
        self._report(f"warning: {message}")


_REJECTION_REASONS = (
    ("crc", "a bad CRC"),
    ("unexpected", "another cycle's counter (late)"),
    ("repeated", "a repeated counter"),
    ("out_of_sequence", "a counter out of sequence"),
    ("length", "a wrong length"),
    ("wrong_id", "a wrong identifier"),
)
"""The E2E rejections of an ENCODER, as the FAULT message of encoder misses names them."""


def _heard_from(d: DriverLink) -> bool:
    """A HEARTBEAT out of BOOT has come: the driver's state is known."""
    return d.state in (DriverState.IDLE, DriverState.FAULT, DriverState.ENABLED)


def _counter_errors(d: DriverLink) -> int:
    """The driver's ENCODERs with a good CRC that the E2E check rejected for their counter:
    a repeat, out of sequence, or not the counter of the cycle's SYNC."""
    counts = d.checker.counts
    return int(counts.repeated + counts.out_of_sequence + counts.unexpected)


def _encoder_history(d: DriverLink) -> str:
    """What became of a driver's ENCODERs in this run, in words: whether the missed ones did
    not come or came and were rejected, and why."""
    counts = d.checker.counts
    if not counts.rejected:
        return (
            "the missed ENCODERs did not arrive within the receive window (none was rejected; "
            f"{counts.accepted} accepted in this run)"
        )
    reasons = ", ".join(
        f"{getattr(counts, key)} with {why}"
        for key, why in _REJECTION_REASONS
        if getattr(counts, key)
    )
    return (
        f"in this run {counts.accepted} of its ENCODERs were accepted and {counts.rejected} "
        f"rejected: {reasons}"
    )


def status_window(rate_hz: float) -> int:
    """Cycles in one second."""
    return max(1, round(rate_hz))
