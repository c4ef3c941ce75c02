"""The daemon against the emulator over a CAN bus: tracking, faults, safe stops, sd_notify."""

from __future__ import annotations

import contextlib
import math
import os
import re
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from afsmc_hil.config.emulation import Faults
from afsmc_hil.core.metrics import TrackingMetrics
from afsmc_hil.daemon.loop import ControlDaemon, DaemonState, FaultCause
from afsmc_hil.daemon.sd_notify import Notifier
from afsmc_hil.emulation.harness import EmulatorRun, run_on_emulator
from afsmc_hil.transport import Transport, TransportError
from firmware_protocol import (
    COMMAND_ID,
    SYNC_ID,
    TORQUE_ID,
    Command,
    CommandCode,
    Frame,
    decode,
    encoder_id,
)
from sim_device.emulator import RobotEmulator
from tests.helpers.bus_spy import BusSpy, assert_stopped_safely, run_with_spy
from tests.helpers.daemon_config import config
from tests.helpers.mcap_messages import messages
from tests.helpers.realtime import may_use_fifo
from tests.helpers.true_poses_held import TruePosesHeld

pytestmark = pytest.mark.wallclock


class Runs:
    """Each (scenario, controller) closed loop once per module."""

    def __init__(self) -> None:
        self._runs: dict[tuple[str, str], EmulatorRun] = {}

    def metrics(self, scenario: str, controller: str) -> TrackingMetrics:
        key = (scenario, controller)
        if key not in self._runs:
            self._runs[key] = run_on_emulator(config(scenario, controller={"type": controller}))
        run = self._runs[key]
        assert run.result.state is DaemonState.DONE, run.result.message
        assert run.metrics is not None
        return run.metrics


@pytest.fixture(scope="module")
def runs() -> Runs:
    return Runs()


def settle(m: TrackingMetrics) -> float:
    assert m.settle_time_s is not None, "never settled"
    return m.settle_time_s


def test_through_the_bus_the_afsmc_meets_the_control_core_bounds(runs: Runs) -> None:
    afsmc = runs.metrics("paper-circle", "afsmc")
    smc = runs.metrics("paper-circle", "smc")
    kanayama = runs.metrics("paper-circle", "kanayama")
    assert settle(afsmc) <= 1.5
    assert settle(afsmc) <= settle(kanayama)
    assert settle(afsmc) <= 1.1 * settle(smc)
    assert afsmc.torque_tv_per_s <= smc.torque_tv_per_s / 3
    assert afsmc.steady_max_error_m <= 0.001


def test_through_the_bus_the_afsmc_holds_the_disturbance_better_than_kanayama(
    runs: Runs,
) -> None:
    afsmc = runs.metrics("paper-circle-disturbed", "afsmc")
    kanayama = runs.metrics("paper-circle-disturbed", "kanayama")
    assert afsmc.steady_max_error_m <= 0.0015
    assert afsmc.steady_max_error_m <= kanayama.steady_max_error_m


def test_a_lockstep_run_is_deterministic() -> None:
    a = run_on_emulator(config(loop={"duration_s": 2.0}))
    b = run_on_emulator(config(loop={"duration_s": 2.0}))
    assert a.result.trace == b.result.trace
    assert a.result.timing["cycles"] == 401


def test_an_emulator_that_stops_answering_is_a_fault_within_the_miss_limit() -> None:
    run, spy = run_with_spy(config(loop={"miss_limit": 3}), silent_after_syncs=300)
    assert run.result.state is DaemonState.FAULT
    assert run.result.cause is FaultCause.ENCODER_MISSES
    assert "3 consecutive periods" in run.result.message
    # the third silent cycle is the fault: no more SYNCs after it
    assert spy.syncs == 303
    assert_stopped_safely(spy)
    assert run.result.exit_code == 1


def test_the_encoder_miss_fault_says_in_words_that_the_frames_did_not_come() -> None:
    run, _spy = run_with_spy(config(loop={"miss_limit": 3}), silent_after_syncs=300)
    assert run.result.cause is FaultCause.ENCODER_MISSES
    assert re.fullmatch(
        r"left driver \(node 1\): no good ENCODER in 3 consecutive periods \(limit 3\); the "
        r"missed ENCODERs did not arrive within the receive window \(none was rejected; \d+ "
        r"accepted in this run\)",
        run.result.message,
    ), run.result.message


class _CorruptEncodersAfterSyncs(BusSpy):
    """A BusSpy that flips one data bit of every ENCODER of `node_id` once `syncs` SYNCs went
    out, as a damaged cable past the bus's own check would."""

    def __init__(self, inner: Any, node_id: int, syncs: int) -> None:
        super().__init__(inner)
        self.encoder_id = encoder_id(node_id)
        self.corrupt_after = syncs

    def recv(self, timeout_s: float | None) -> Frame | None:
        frame = super().recv(timeout_s)
        if (
            frame is not None
            and frame.arbitration_id == self.encoder_id
            and self.syncs > self.corrupt_after
        ):
            frame = Frame(frame.arbitration_id, frame.data[:-1] + bytes([frame.data[-1] ^ 1]))
        return frame


def test_the_encoder_miss_fault_says_how_many_frames_were_rejected_and_why() -> None:
    run = run_on_emulator(
        config(loop={"miss_limit": 3}),
        wrap_transport=lambda inner: _CorruptEncodersAfterSyncs(inner, node_id=2, syncs=300),
    )
    assert run.result.cause is FaultCause.ENCODER_MISSES
    assert re.fullmatch(
        r"right driver \(node 2\): no good ENCODER in 3 consecutive periods \(limit 3\); in "
        r"this run \d+ of its ENCODERs were accepted and 3 rejected: 3 with a bad CRC",
        run.result.message,
    ), run.result.message


class _LinkLostAfterSyncs(BusSpy):
    """A BusSpy whose receive fails once `syncs` SYNCs went out, as a serial link whose other
    end was closed does; sending still works."""

    def __init__(self, inner: Any, syncs: int) -> None:
        super().__init__(inner)
        self.fail_after = syncs

    def recv(self, timeout_s: float | None) -> Frame | None:
        if self.syncs > self.fail_after:
            raise TransportError("cannot read from /dev/ttyACM0: it reports data but gives none")
        return super().recv(timeout_s)


def test_a_link_that_fails_on_receive_is_a_bus_failure_with_a_safe_stop() -> None:
    spies: list[BusSpy] = []

    def link_lost(inner: Transport) -> BusSpy:
        spies.append(_LinkLostAfterSyncs(inner, syncs=300))
        return spies[-1]

    run = run_on_emulator(config(), wrap_transport=link_lost)
    assert run.result.state is DaemonState.FAULT
    assert run.result.cause is FaultCause.TRANSPORT  # not an internal error
    assert run.result.message.startswith("cannot read from /dev/ttyACM0")
    assert_stopped_safely(spies[0])


def test_a_driver_that_never_answers_stops_the_start_up() -> None:
    run, spy = run_with_spy(config(), Faults(mute_node_id=2))
    assert run.result.state is DaemonState.FAULT
    assert "right driver (node 2)" in run.result.message
    assert not run.result.trace.t_s  # never reached RUNNING
    assert CommandCode.ENABLE not in spy.commands()


def test_stale_heartbeats_are_a_fault() -> None:
    run, spy = run_with_spy(config(), Faults(heartbeat_stop_node_id=1, heartbeat_stop_at_s=2.0))
    assert run.result.cause is FaultCause.HEARTBEAT_STALE
    assert "left driver (node 1)" in run.result.message
    assert 2.0 <= run.result.trace.t_s[-1] <= 2.0 + 0.35 + 0.1 + 0.02
    assert_stopped_safely(spy)


def test_a_driver_reset_is_a_fault_with_a_safe_stop() -> None:
    run, spy = run_with_spy(config(), Faults(reset_node_id=2, reset_at_s=1.5))
    assert run.result.cause is FaultCause.DRIVER_FAULT
    assert "node 2" in run.result.message
    assert_stopped_safely(spy)


def test_a_run_to_its_duration_ends_in_a_safe_stop() -> None:
    run, spy = run_with_spy(config(loop={"duration_s": 1.0}))
    assert run.result.state is DaemonState.DONE
    assert run.result.exit_code == 0
    assert_stopped_safely(spy)
    assert spy.commands()[0] is CommandCode.ENABLE


@pytest.fixture
def manager(tmp_path: Path) -> Iterator[tuple[list[str], str]]:
    """A stand-in for systemd: an AF_UNIX datagram socket read by a thread."""
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.05)
    received: list[str] = []
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            try:
                received.append(sock.recv(4096).decode())
            except TimeoutError:
                continue

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    yield received, path
    stop.set()
    reader.join(timeout=2)
    sock.close()


def test_sd_notify_says_ready_when_armed_then_watchdog_status_and_stopping(
    manager: tuple[list[str], str],
) -> None:
    received, path = manager
    # a ping every 50 ms of wall time
    notifier = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"})
    with contextlib.closing(notifier):
        run = run_on_emulator(config(loop={"duration_s": 2.0}), notifier=notifier)
    assert run.result.state is DaemonState.DONE
    assert notifier.send_errors == 0
    time.sleep(0.2)
    kinds = [m.split("\n", 1)[0].split("=", 1)[0] for m in received]
    ready = kinds.index("READY")
    assert set(kinds[:ready]) <= {"STATUS"}  # only status lines while connecting
    assert "state=CONNECTING" in received[0]
    assert "state=ARMED" in received[ready]
    assert "WATCHDOG" in kinds and "STATUS" in kinds
    assert kinds[-1] == "STOPPING"
    assert kinds.count("READY") == 1 and kinds.count("STOPPING") == 1
    status = next(m for m in received if m.startswith("STATUS=state=RUNNING"))
    assert "rate=200Hz" in status and "left=ENABLED right=ENABLED" in status


def test_sd_notify_status_goes_once_a_second_while_every_cycle_overruns(tmp_path: Path) -> None:
    from afsmc_hil.daemon.clock import LockstepClock

    period_ns = 5_000_000

    class OverloadedClock(LockstepClock):
        """From the 101st deadline on, every wake-up is 1.5 periods late: the loop skips every
        other deadline, all of them odd from then on."""

        def sleep_until(self, deadline_ns: int) -> None:
            super().sleep_until(deadline_ns)
            if deadline_ns >= 101 * period_ns:
                self.advance_ns(period_ns * 3 // 2)

    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.setblocking(False)

    notifier = Notifier({"NOTIFY_SOCKET": path})
    try:
        run = run_on_emulator(
            config(loop={"duration_s": 3.0}), clock=OverloadedClock(), notifier=notifier
        )
        received: list[str] = []
        with contextlib.suppress(BlockingIOError):
            while True:
                received.append(sock.recv(4096).decode())
    finally:
        notifier.close()
        sock.close()
    assert run.result.state is DaemonState.DONE, run.result.message
    assert run.result.timing["overruns"] > 200
    overloaded = [m for m in received if m.startswith("STATUS=") and "overruns=0 " not in m]
    # some three seconds of tracking with every cycle late: a status line each second
    assert len(overloaded) >= 2, received


class _NanController:
    """A controller whose law breaks after a second: what a bug would look like."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner
        self.name = inner.name
        self.internal_names = inner.internal_names
        self.steps = 0

    def step(self, state: Any, reference: Any) -> Any:
        out = self._inner.step(state, reference)
        self.steps += 1
        return out._replace(tau_right_nm=float("nan")) if self.steps > 200 else out


def test_a_torque_that_is_not_finite_is_never_sent(monkeypatch: pytest.MonkeyPatch) -> None:
    import afsmc_hil.daemon.loop as daemon_module
    from afsmc_hil.core.controllers import make_controller

    monkeypatch.setattr(
        daemon_module, "make_controller", lambda *a, **k: _NanController(make_controller(*a, **k))
    )
    run, spy = run_with_spy(config())
    assert run.result.cause is FaultCause.TORQUE_INVALID
    assert "nan" in run.result.message
    torques = spy.torques()
    assert all(math.isfinite(t.left_nm) and math.isfinite(t.right_nm) for t in torques)
    assert_stopped_safely(spy)


def test_a_fault_in_the_first_running_cycle_still_ends_in_order(tmp_path: Path) -> None:
    # the paper circle starts 0.11 m off the reference: a 1 mm runaway limit trips at once
    run = run_on_emulator(config(safety={"max_position_error_m": 0.001}), log_dir=tmp_path)
    assert run.result.cause is FaultCause.RUNAWAY
    assert run.metrics is None  # one sample is not enough for the figures of merit
    assert run.log_path is not None and run.log_path.stat().st_size > 0


def test_after_an_overrun_the_loop_skips_ahead_and_the_reference_keeps_time() -> None:
    from afsmc_hil.daemon.clock import LockstepClock

    period_ns = 5_000_000

    class StallingClock(LockstepClock):
        """Wakes 3.5 periods late once, as a stalled machine would."""

        stalled = False

        def sleep_until(self, deadline_ns: int) -> None:
            super().sleep_until(deadline_ns)
            if not self.stalled and deadline_ns >= 100 * period_ns:
                self.stalled = True
                self.advance_ns(period_ns * 7 // 2)

    run = run_on_emulator(config(loop={"duration_s": 1.0}), clock=StallingClock())
    assert run.result.state is DaemonState.DONE, run.result.message
    assert run.result.timing["overruns"] == 3
    steps = np.diff(np.asarray(run.result.trace.t_s))
    assert sorted(set(np.round(steps, 9))) == [0.005, 0.02]  # one jump of 4 periods
    assert run.result.trace.t_s[-1] == pytest.approx(1.0)  # the duration is wall time


def test_a_late_wake_up_is_not_taken_for_late_encoder_replies() -> None:
    from afsmc_hil.daemon.clock import LockstepClock

    period_ns = 5_000_000
    reply_ns = 750_000
    frame_ns = 20_000

    class LateWakingClock(LockstepClock):
        """A wall clock as the loop sees it (real time) that wakes 0.8 periods late from every
        tenth sleep: later than the 0.6-period receive window is long, and so late that the
        replies to its SYNC come after 0.9 of the period (a VM's CPU, woken late, at 1 kHz)."""

        realtime = True
        sleeps = 0

        def sleep_until(self, deadline_ns: int) -> None:
            super().sleep_until(deadline_ns)
            self.sleeps += 1
            if self.sleeps % 10 == 0:
                self.advance_ns(period_ns * 4 // 5)

    class RepliesAfterSync:
        """The daemon's transport, on a bus where each frame sent takes 20 us, the replies to a
        SYNC arrive 0.15 periods after it (a receive waits for them on the clock if its timeout
        lets it), and after every twentieth sleep, a late one, do not arrive at all."""

        def __init__(self, inner: Any, clock: LateWakingClock) -> None:
            self.inner, self.clock, self.arrival_ns = inner, clock, 0
            self.rejected = 0
            self.silent_cycles = 0

        def send(self, frame: Frame) -> None:
            self.clock.advance_ns(frame_ns)
            if frame.arbitration_id == SYNC_ID:
                self.arrival_ns = self.clock.now_ns() + reply_ns
                if self.clock.sleeps % 20 == 0:
                    self.arrival_ns = 2**62  # this cycle's replies are lost
                    self.silent_cycles += 1
            self.inner.send(frame)

        def recv(self, timeout_s: float | None) -> Frame | None:
            wait_ns = self.arrival_ns - self.clock.now_ns()
            if wait_ns > 0:
                if timeout_s is not None and timeout_s * 1e9 < wait_ns:
                    self.clock.advance_ns(int(timeout_s * 1e9))
                    return None
                self.clock.advance_ns(wait_ns)
            frame: Frame | None = self.inner.recv(timeout_s)
            return frame

        def close(self) -> None:
            self.inner.close()

    clock = LateWakingClock()
    transports: list[RepliesAfterSync] = []

    def replies_after_sync(inner: Transport) -> RepliesAfterSync:
        transports.append(RepliesAfterSync(inner, clock))
        return transports[-1]

    run = run_on_emulator(
        config(loop={"duration_s": 1.0}), clock=clock, wrap_transport=replies_after_sync
    )
    assert run.result.state is DaemonState.DONE, run.result.message
    timing = run.result.timing
    assert timing["jitter_max_us"] == pytest.approx(4000.0)  # the late wake-ups were there
    # Late but answered, even after the deadline's 0.9 period: no miss, and no overrun. Late
    # and silent: a miss of each driver after a whole window from the SYNC, which ran past the
    # next deadline: one overrun each.
    assert transports[0].silent_cycles >= 5
    assert timing["encoder_misses"] == 2 * transports[0].silent_cycles
    assert timing["overruns"] == transports[0].silent_cycles


def test_a_driver_that_falls_silent_faults_within_the_miss_limit_in_periods_however_late() -> None:
    """A loop that wakes half a period late every time: a silent driver's window runs past the
    next deadline, which the loop skips. The skipped periods count as misses: the FAULT comes
    within loop.miss_limit periods of the first SYNC it left unanswered."""
    from afsmc_hil.daemon.clock import LockstepClock

    period_ns = 5_000_000

    class AlwaysLateClock(LockstepClock):
        realtime = True

        def sleep_until(self, deadline_ns: int) -> None:
            super().sleep_until(deadline_ns)
            self.advance_ns(period_ns // 2)

    class LeftFallsSilent:
        """The daemon's transport; from the 100th SYNC on the left driver's ENCODERs are lost.
        A receive that finds nothing waits out its timeout on the clock."""

        def __init__(self, inner: Any, clock: AlwaysLateClock) -> None:
            self.inner, self.clock = inner, clock
            self.rejected = 0
            self.syncs = 0
            self.silent_from_ns: int | None = None
            self.disable_ns: int | None = None

        def send(self, frame: Frame) -> None:
            if frame.arbitration_id == SYNC_ID:
                self.syncs += 1
                if self.syncs == 100:
                    self.silent_from_ns = self.clock.now_ns()
            message = decode(frame) if frame.arbitration_id == COMMAND_ID else None
            if (
                isinstance(message, Command)
                and message.command is CommandCode.DISABLE
                and self.silent_from_ns is not None
                and self.disable_ns is None
            ):
                self.disable_ns = self.clock.now_ns()
            self.inner.send(frame)

        def recv(self, timeout_s: float | None) -> Frame | None:
            while True:
                frame: Frame | None = self.inner.recv(timeout_s)
                if frame is None:
                    if timeout_s:
                        self.clock.advance_ns(int(timeout_s * 1e9))
                    return None
                if self.syncs < 100 or frame.arbitration_id != encoder_id(1):
                    return frame

        def close(self) -> None:
            self.inner.close()

    clock = AlwaysLateClock()
    transports: list[LeftFallsSilent] = []

    def left_falls_silent(inner: Transport) -> LeftFallsSilent:
        transports.append(LeftFallsSilent(inner, clock))
        return transports[-1]

    run = run_on_emulator(
        config(loop={"duration_s": 2.0, "miss_limit": 3}, safety={"heartbeat_timeout_s": 1.0}),
        clock=clock,
        wrap_transport=left_falls_silent,
    )
    assert run.result.cause is FaultCause.ENCODER_MISSES, run.result.message
    assert "left driver (node 1): no good ENCODER in 3 consecutive periods" in run.result.message
    seen = transports[0]
    assert seen.silent_from_ns is not None and seen.disable_ns is not None
    assert seen.disable_ns - seen.silent_from_ns <= 3 * period_ns


def test_a_true_pose_one_cycle_late_is_paired_with_its_cycle_in_the_trace_and_log(
    tmp_path: Path,
) -> None:
    cfg = config(loop={"duration_s": 1.0})
    on_time = run_on_emulator(cfg)
    # Every TRUE_POSE held until after the next SYNC: one cycle late.
    late = run_on_emulator(cfg, wrap_transport=TruePosesHeld, log_dir=tmp_path)
    assert late.result.state is DaemonState.DONE, late.result.message
    true_on_time = np.asarray(on_time.result.trace.true)
    true_late = np.asarray(late.result.trace.true)
    assert not np.isnan(true_late).any()
    np.testing.assert_array_equal(true_late, true_on_time)
    assert late.metrics == on_time.metrics
    assert late.log_path is not None
    logged = messages(late.log_path, "/afsmc/controller")
    assert len(logged) == len(true_late)
    assert [(m["true_x_m"], m["true_y_m"], m["true_theta_rad"]) for m in logged] == [
        tuple(row) for row in true_late.tolist()
    ]


class _StopAfterSyncs(BusSpy):
    """A BusSpy that asks the daemon to stop once it has sent `syncs` SYNCs (a SIGTERM)."""

    def __init__(self, inner: Any, syncs: int) -> None:
        super().__init__(inner)
        self.daemon: ControlDaemon | None = None
        self.stop_at = syncs

    def send(self, frame: Frame) -> None:
        super().send(frame)
        if self.syncs == self.stop_at:
            assert self.daemon is not None
            self.daemon.request_stop()


def test_a_run_until_stopped_keeps_the_samples_of_a_bounded_window(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A service that runs for days at `loop.forever` must not grow with the cycles it runs
    (the trace took over 400 bytes a cycle, and the figures of merit computed from it at the
    stop took seconds an hour): the trace of its first window, the timing of its last."""
    import afsmc_hil.daemon.loop as daemon_module

    monkeypatch.setattr(daemon_module, "RUN_UNTIL_STOPPED_WINDOW_S", 1.0, raising=False)
    spies: list[_StopAfterSyncs] = []
    daemons: list[ControlDaemon] = []

    def stop_after_syncs(inner: Transport) -> _StopAfterSyncs:
        spies.append(_StopAfterSyncs(inner, syncs=700))
        return spies[-1]

    def install(daemon: ControlDaemon, _emulator: RobotEmulator) -> None:
        spies[-1].daemon = daemon
        daemons.append(daemon)

    run = run_on_emulator(
        config(loop={"forever": True}), wrap_transport=stop_after_syncs, before_run=install
    )
    assert run.result.state is DaemonState.DONE, run.result.message
    trace = run.result.trace
    assert trace.t_s == pytest.approx([k / 200 for k in range(200)])  # its first second
    assert len(trace.est) == len(trace.ref) == len(trace.true) == len(trace.torque) == 200
    assert run.metrics is not None
    timing = daemons[0].timing
    assert len(timing.lateness_ns) == len(timing.compute_ns) == 200  # 1 s at 200 Hz
    assert run.result.timing["cycles"] >= 690  # every RUNNING cycle is counted


LENIENT_SAFETY = {"driver_watchdog_ms": 1000, "heartbeat_timeout_s": 2.0}
"""For the real-time runs that check where threads run, not how well they keep time: a stall
of a loaded machine must not end them."""


class PlacementSeen:
    """The daemon's transport, noting where the loop, the emulator's thread and the log writer
    may run when the first TORQUE goes out (the loop sends it, from its own thread); `watch`
    names the daemon and the emulator of the run before it starts."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        self.daemon: ControlDaemon | None = None
        self.emulator: RobotEmulator | None = None
        self.seen: dict[str, set[int]] | None = None
        self.policies: dict[str, int] = {}
        self.rejected = 0

    def watch(self, daemon: ControlDaemon, emulator: RobotEmulator) -> None:
        self.daemon, self.emulator = daemon, emulator

    def send(self, frame: Frame) -> None:
        if frame.arbitration_id == TORQUE_ID and self.seen is None:
            assert self.emulator is not None and self.daemon is not None
            assert self.emulator.thread_id is not None and self.daemon.log is not None
            writer = self.daemon.log._proc.pid  # type: ignore[attr-defined]
            writer_threads = [int(t) for t in os.listdir(f"/proc/{writer}/task")]
            self.seen = {
                "loop": os.sched_getaffinity(0),
                "emulator": os.sched_getaffinity(self.emulator.thread_id),
                "writer": set().union(*(os.sched_getaffinity(t) for t in writer_threads)),
            }
            self.policies = {
                "loop": os.sched_getscheduler(0),
                "emulator": os.sched_getscheduler(self.emulator.thread_id),
                "writer": os.sched_getscheduler(writer),
            }
        self.inner.send(frame)

    def recv(self, timeout_s: float | None) -> Frame | None:
        frame: Frame | None = self.inner.recv(timeout_s)
        return frame

    def close(self) -> None:
        self.inner.close()


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
@pytest.mark.parametrize("configured", ["none", "highest", "all"])
def test_a_real_time_run_in_one_process_puts_loop_and_emulator_on_the_same_cpus_log_off_them(
    configured: str, tmp_path: Path
) -> None:
    """The loop and the emulator's thread take turns under one interpreter lock: on two CPUs
    each SYNC and each reply would wake a CPU that idles. Without a configured CPU affinity
    both take the lowest CPU; with one, both take the configured CPUs, all of them. The log
    writer keeps off those where there are others."""
    before = os.sched_getaffinity(0)
    loop_cpus = {
        "none": {min(before)},
        "highest": {max(before)},
        "all": before,
    }[configured]
    affinity = [] if configured == "none" else sorted(loop_cpus)
    watched: list[PlacementSeen] = []

    def placement_seen(inner: Transport) -> PlacementSeen:
        watched.append(PlacementSeen(inner))
        return watched[-1]

    def watch(daemon: ControlDaemon, emulator: RobotEmulator) -> None:
        watched[-1].watch(daemon, emulator)

    cfg = config(
        loop={"duration_s": 0.2, "miss_limit": 1000, "realtime": {"cpu_affinity": affinity}},
        safety=LENIENT_SAFETY,
    )
    run = run_on_emulator(
        cfg, realtime=True, log_dir=tmp_path, wrap_transport=placement_seen, before_run=watch
    )
    assert run.result.state is DaemonState.DONE, run.result.message
    assert watched[0].seen == {
        "loop": loop_cpus,
        "emulator": loop_cpus,
        "writer": before - loop_cpus or before,
    }
    assert os.sched_getaffinity(0) == before  # the caller's thread is as it was


@pytest.mark.skipif(not may_use_fifo(), reason="needs CAP_SYS_NICE for SCHED_FIFO")
def test_a_run_leaves_the_callers_thread_as_it_found_it_so_the_next_run_starts_clean(
    tmp_path: Path,
) -> None:
    """The demo's --compare runs three controllers in one process: the loop's SCHED_FIFO and
    CPU must not outlive its run, or the next run's emulator thread and log writer inherit
    them and take the loop's CPU from it."""
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    watched: list[PlacementSeen] = []

    def placement_seen(inner: Transport) -> PlacementSeen:
        watched.append(PlacementSeen(inner))
        return watched[-1]

    def watch(daemon: ControlDaemon, emulator: RobotEmulator) -> None:
        watched[-1].watch(daemon, emulator)

    cfg = config(
        loop={"duration_s": 0.2, "miss_limit": 1000, "realtime": {"fifo_priority": 10}},
        safety=LENIENT_SAFETY,
    )
    for _ in range(2):
        run = run_on_emulator(
            cfg, realtime=True, log_dir=tmp_path, wrap_transport=placement_seen, before_run=watch
        )
        assert run.result.state is DaemonState.DONE, run.result.message
        assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
    for seen in watched:
        assert seen.policies == {
            "loop": os.SCHED_FIFO,
            "emulator": os.SCHED_OTHER,
            "writer": os.SCHED_OTHER,
        }


@pytest.mark.parametrize("affinity", [[], [0]])
def test_where_the_system_has_no_cpu_affinity_a_real_time_run_goes_on_without_it(
    affinity: list[int], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As on macOS: no sched_getaffinity or sched_setaffinity. A configured affinity is a
    warning, as every real-time setting that cannot be had."""
    monkeypatch.delattr(os, "sched_getaffinity")
    monkeypatch.delattr(os, "sched_setaffinity")
    cfg = config(
        loop={"duration_s": 0.2, "miss_limit": 1000, "realtime": {"cpu_affinity": affinity}},
        safety=LENIENT_SAFETY,
    )
    run = run_on_emulator(cfg, realtime=True, log_dir=tmp_path)
    assert run.result.state is DaemonState.DONE, run.result.message
    if affinity:
        (warning,) = run.result.warnings
        assert warning.startswith("cannot set CPU affinity to [0]: this system has no ")
    else:
        assert run.result.warnings == []
