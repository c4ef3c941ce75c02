"""Clocks and real-time settings."""

from __future__ import annotations

import gc
import os

import pytest

from afsmc_hil.clock import LockstepClock, MonotonicClock
from afsmc_hil.realtime import RealtimeSettings, apply_realtime, restore_gc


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


def test_a_setting_that_cannot_be_applied_warns_and_goes_on() -> None:
    applied = apply_realtime(RealtimeSettings(cpu_affinity=(4095,)))
    assert applied.applied == []
    assert len(applied.warnings) == 1
    assert "CPU affinity" in applied.warnings[0]
    assert os.sched_getaffinity(0)  # still runnable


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
