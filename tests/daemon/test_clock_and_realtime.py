"""Clocks and real-time settings."""

from __future__ import annotations

import gc
import os
import signal
import sys

import pytest

from afsmc_hil.daemon.clock import LockstepClock, MonotonicClock, wait_until
from afsmc_hil.daemon.realtime import RealtimeSettings, apply_realtime, restore_gc, restore_realtime
from afsmc_hil.emulation.harness import SHARED_SWITCH_INTERVAL_S, _switch_interval
from tests.helpers.realtime import may_use_fifo


def test_lockstep_clock_jumps_to_the_deadline_and_never_goes_back() -> None:
    clock = LockstepClock()
    clock.sleep_until(5_000_000)
    assert clock.now_ns() == 5_000_000
    clock.sleep_until(1_000)  # a past deadline returns at once
    assert clock.now_ns() == 5_000_000
    clock.advance_ns(10)
    assert clock.now_ns() == 5_000_010
    with pytest.raises(ValueError, match="back in time"):
        clock.advance_ns(-1)


def test_monotonic_clock_sleeps_until_an_absolute_deadline() -> None:
    clock = MonotonicClock()
    deadline = clock.now_ns() + 3_000_000
    clock.sleep_until(deadline)
    assert clock.now_ns() >= deadline
    before = clock.now_ns()
    clock.sleep_until(before - 1_000_000_000)  # in the past: no sleep
    assert clock.now_ns() - before < 500_000_000


class _ScriptedClock:
    """A real-time clock whose sleeps wake `late_ns` after the target; each read takes 1 us."""

    realtime = True
    free_running = False  # its time moves only when it is read or slept on

    def __init__(self, late_ns: int) -> None:
        self.t_ns = 0
        self.late_ns = late_ns
        self.sleeps: list[int] = []
        self.reads = 0

    def now_ns(self) -> int:
        self.reads += 1
        self.t_ns += 1_000
        return self.t_ns

    def sleep_until(self, deadline_ns: int) -> None:
        self.sleeps.append(deadline_ns)
        self.t_ns = max(self.t_ns, deadline_ns + self.late_ns)

    def spin_until(self, deadline_ns: int) -> None:
        while self.now_ns() < deadline_ns:
            pass


def test_spinning_wakes_early_and_busy_waits_to_the_deadline() -> None:
    clock = _ScriptedClock(late_ns=80_000)
    wait_until(clock, 1_000_000, spin_ns=200_000)
    assert clock.sleeps == [800_000]  # woke at 880 us, then read the clock up to 1 ms
    assert 1_000_000 <= clock.t_ns <= 1_001_000
    assert clock.reads == 120


def test_a_spinning_wait_sleeps_its_minimum_first_within_the_real_time_limit() -> None:
    clock = _ScriptedClock(late_ns=0)
    wait_until(clock, 1_000_000, spin_ns=950_000, min_sleep_ns=100_000)
    assert clock.sleeps == [101_000]  # read at 1 us: at least 100 us asleep, then the spin
    assert 1_000_000 <= clock.t_ns <= 1_001_000
    clock = _ScriptedClock(late_ns=0)
    clock.t_ns = 949_000
    wait_until(clock, 1_000_000, spin_ns=950_000, min_sleep_ns=100_000)
    assert clock.sleeps == [1_000_000]  # the deadline is nearer: sleep to it, no spin


def test_a_sleep_that_wakes_past_the_deadline_does_not_spin() -> None:
    clock = _ScriptedClock(late_ns=300_000)
    wait_until(clock, 1_000_000, spin_ns=200_000)
    assert clock.reads == 1 and clock.t_ns == 1_101_000


def test_without_spin_the_wait_is_one_sleep_to_the_deadline() -> None:
    clock = _ScriptedClock(late_ns=80_000)
    wait_until(clock, 1_000_000)
    assert clock.sleeps == [1_000_000] and clock.reads == 0


def test_a_clock_that_cannot_spin_sleeps_to_the_deadline_instead() -> None:
    class SimulatedWallClock(LockstepClock):
        realtime = True  # time passes only when it sleeps: a busy-wait would never end

    clock = SimulatedWallClock()
    wait_until(clock, 5_000_000, spin_ns=1_000_000)
    assert clock.now_ns() == 5_000_000


def test_the_monotonic_clock_spins_to_the_deadline() -> None:
    clock = MonotonicClock()
    deadline = clock.now_ns() + 2_000_000
    wait_until(clock, deadline, spin_ns=500_000)
    assert clock.now_ns() >= deadline


def test_a_signal_does_not_end_the_sleep_before_its_deadline() -> None:
    handled: list[int] = []
    previous = signal.signal(signal.SIGALRM, lambda signum, _frame: handled.append(signum))
    try:
        clock = MonotonicClock()
        deadline = clock.now_ns() + 200_000_000
        signal.setitimer(signal.ITIMER_REAL, 0.02)
        clock.sleep_until(deadline)
        assert clock.now_ns() >= deadline
        assert handled == [signal.SIGALRM]  # the handler ran, during the sleep
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def test_a_setting_that_cannot_be_applied_warns_and_goes_on() -> None:
    applied = apply_realtime(RealtimeSettings(cpu_affinity=(4095,)))
    assert applied.applied == []
    assert len(applied.warnings) == 1
    assert "CPU affinity" in applied.warnings[0]
    assert os.sched_getaffinity(0)  # still runnable


@pytest.mark.parametrize("cpu", [4095, 2**40])
def test_a_cpu_affinity_to_cpus_the_machine_does_not_have_warns_naming_them(cpu: int) -> None:
    before = os.sched_getaffinity(0)
    try:
        applied = apply_realtime(RealtimeSettings(cpu_affinity=(cpu,)))
        assert os.sched_getaffinity(0) == before
    finally:
        os.sched_setaffinity(0, before)
    assert applied.applied == []
    assert applied.warnings == [
        f"cannot set CPU affinity to [{cpu}]: no such CPU here (the daemon may run on CPUs "
        f"{sorted(before)}); running on any of those"
    ]


def test_a_cpu_affinity_with_one_cpu_the_machine_does_not_have_warns_and_pins_the_others() -> None:
    before = os.sched_getaffinity(0)
    cpu = min(before)
    try:
        applied = apply_realtime(RealtimeSettings(cpu_affinity=(cpu, 4095)))
        assert os.sched_getaffinity(0) == {cpu}
    finally:
        os.sched_setaffinity(0, before)
    assert applied.applied == [f"cpu_affinity=[{cpu}]"]
    assert len(applied.warnings) == 1
    assert applied.warnings[0].startswith(f"CPU affinity [{cpu}, 4095]: no CPU 4095 here")
    assert applied.warnings[0].endswith(f"; running on [{cpu}]")


def test_gc_freeze_and_disable_are_undone_by_restore() -> None:
    assert gc.isenabled()
    applied = apply_realtime(RealtimeSettings(gc_mode="disable"))
    try:
        assert not gc.isenabled()
        assert "gc disabled" in applied.applied
    finally:
        restore_gc(applied)
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_overlapping_real_time_runs_leave_the_switch_interval_as_they_found_it() -> None:
    before = sys.getswitchinterval()
    with _switch_interval(SHARED_SWITCH_INTERVAL_S):
        with _switch_interval(SHARED_SWITCH_INTERVAL_S):
            pass  # the inner run ends first: the outer one still has its interval
        assert sys.getswitchinterval() == pytest.approx(SHARED_SWITCH_INTERVAL_S, rel=0.05)
    assert sys.getswitchinterval() == before


@pytest.mark.skipif(not may_use_fifo(), reason="needs CAP_SYS_NICE for SCHED_FIFO")
def test_a_scheduling_policy_that_cannot_be_given_back_is_a_warning(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    applied = apply_realtime(RealtimeSettings(fifo_priority=5))
    setscheduler = os.sched_setscheduler

    def refused(*_args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    try:
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        monkeypatch.setattr(os, "sched_setscheduler", refused)
        (warning,) = restore_realtime(applied)
    finally:
        setscheduler(0, *before)
    assert warning.startswith("cannot give the loop's thread back its scheduling policy 0 ")
    assert warning.endswith("it stays at SCHED_FIFO")
