"""The loop hands its records to the run log in batches of 10 ms of loop time, losing none."""

from __future__ import annotations

from typing import Any

from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.runlog import CanRecord, CycleRecord
from tests.helpers.daemon_config import config
from tests.helpers.recording_sink import RecordingSink


def _run(rate_hz: float) -> tuple[Any, RecordingSink]:
    sink = RecordingSink()
    run = run_on_emulator(config(loop={"rate_hz": rate_hz, "duration_s": 0.5}), log_sink=sink)
    assert run.result.state is DaemonState.DONE, run.result.message
    return run, sink


def test_a_1khz_loop_hands_its_records_over_every_tenth_cycle_and_loses_none() -> None:
    run, sink = _run(1000.0)
    cycles = [r for batch in sink.batches for r in batch if isinstance(r, CycleRecord)]
    assert len(cycles) == run.result.timing["cycles"] == 501
    running = [batch for batch in sink.batches if any(isinstance(r, CycleRecord) for r in batch)]
    # 501 cycles of RUNNING in hand-offs of 10 cycles: 51 batches (one more where a hand-off
    # falls either side of the start), not one a cycle.
    assert 50 <= len(running) <= 52
    assert all(sum(isinstance(r, CycleRecord) for r in batch) <= 10 for batch in running)
    sent_torques = [r for batch in sink.batches for r in batch if isinstance(r, CanRecord) and r.tx]
    assert len(sent_torques) >= len(cycles)  # every frame sent is in the log too


def test_a_200hz_loop_hands_its_records_over_every_second_cycle() -> None:
    run, sink = _run(200.0)
    running = [batch for batch in sink.batches if any(isinstance(r, CycleRecord) for r in batch)]
    cycles = sum(sum(isinstance(r, CycleRecord) for r in batch) for batch in running)
    assert cycles == run.result.timing["cycles"] == 101
    assert 50 <= len(running) <= 52
