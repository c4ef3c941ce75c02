"""With `loop.realtime.gc = "freeze"` the garbage collector runs between cycles, after the
TORQUE: never between a SYNC and its TORQUE, where its tens of microseconds would be compute."""

from __future__ import annotations

import gc
from typing import Any

import pytest

from afsmc_hil.daemon.clock import LockstepClock
from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.daemon.realtime import collect_if_due
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.transport import Transport
from firmware_protocol import SYNC_ID, TORQUE_ID, Frame
from tests.helpers.daemon_config import config


class _RealTimeLockstepClock(LockstepClock):
    """Lockstep time that the loop takes for the wall clock: its real-time settings apply."""

    realtime = True


class _Garbage:
    def __init__(self) -> None:
        self.me = self  # a reference cycle: only the collector frees it


class _MakesGarbageInEachCycle:
    """The daemon's transport; after each SYNC it makes 300 objects in reference cycles, as a
    careless controller might, and it notes whether each collection started inside a cycle
    (between its SYNC and its TORQUE)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.in_cycle = False
        self.rejected = 0
        self.collections_in_cycle: list[bool] = []

    def on_gc(self, phase: str, _info: dict[str, int]) -> None:
        if phase == "start":
            self.collections_in_cycle.append(self.in_cycle)

    def send(self, frame: Frame) -> None:
        self.inner.send(frame)
        if frame.arbitration_id == SYNC_ID:
            self.in_cycle = True
            for _ in range(300):
                _Garbage()
        elif frame.arbitration_id == TORQUE_ID:
            self.in_cycle = False

    def recv(self, timeout_s: float | None) -> Frame | None:
        frame: Frame | None = self.inner.recv(timeout_s)
        return frame

    def close(self) -> None:
        self.inner.close()


@pytest.mark.parametrize("mode", ["freeze", "normal"])
def test_with_gc_freeze_the_collector_runs_only_between_cycles(mode: str) -> None:
    watched: list[_MakesGarbageInEachCycle] = []

    def makes_garbage(inner: Transport) -> _MakesGarbageInEachCycle:
        watched.append(_MakesGarbageInEachCycle(inner))
        gc.callbacks.append(watched[0].on_gc)
        return watched[0]

    try:
        run = run_on_emulator(
            config(loop={"duration_s": 1.0, "realtime": {"gc": mode}}),
            clock=_RealTimeLockstepClock(),
            wrap_transport=makes_garbage,
        )
    finally:
        gc.callbacks.remove(watched[0].on_gc)
    assert run.result.state is DaemonState.DONE, run.result.message
    assert gc.isenabled()  # as it was before the run
    seen = watched[0].collections_in_cycle
    assert len(seen) >= 50  # the 60000 objects in cycles were collected as the run went
    if mode == "freeze":
        assert not any(seen)
    else:  # the interpreter's own schedule: mostly where the objects are made
        assert any(seen)


def _generations_collected(between_cycles: bool) -> list[int]:
    """The generation of each collection over 200 cycles of 11 new objects in reference
    cycles, thresholds (10, 2, 2): automatic, or with collect_if_due after each cycle."""
    generations: list[int] = []

    def note(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            generations.append(info["generation"])

    before = gc.get_threshold()
    gc.collect()
    gc.set_threshold(10, 2, 2)
    gc.callbacks.append(note)
    if between_cycles:
        gc.disable()
    try:
        for _ in range(200):
            for _ in range(11):
                _Garbage()
            if between_cycles:
                collect_if_due()
    finally:
        gc.enable()
        gc.callbacks.remove(note)
        gc.set_threshold(*before)
    return generations


def test_collect_if_due_collects_when_and_what_the_interpreter_would() -> None:
    """The same collections at the same points, up to the first full one: that comes once
    generation 1 was collected more often than its threshold (2), where the interpreter may
    put it off further for its long-lived objects."""
    automatic = _generations_collected(between_cycles=False)
    between = _generations_collected(between_cycles=True)
    first_full = between.index(2)
    assert between[:first_full] == automatic[:first_full]
    # The next collection due after generation 1's third, as the interpreter's rule has it.
    assert between[:first_full].count(1) == 3 and between[first_full - 1] == 1
    assert len(between) >= len(automatic)


def test_collect_if_due_does_nothing_before_the_first_threshold() -> None:
    gc.collect()
    gc.disable()
    try:
        assert collect_if_due() == 0  # nothing allocated yet
        first, _second, _third = gc.get_threshold()
        for _ in range(first + 1):
            _Garbage()
        assert collect_if_due() == first + 1  # the youngest: every one was garbage
        assert gc.get_count()[0] == 0
        assert collect_if_due() == 0
    finally:
        gc.enable()
