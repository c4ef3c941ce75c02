"""The run log's times say when things happened: a frame sent is logged when it went, after the
frames it was computed from, and the true pose's times never go back."""

from __future__ import annotations

import itertools
from typing import Any

import pytest

from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.runlog import CanRecord, TruePoseRecord
from afsmc_hil.transport import Transport
from firmware_protocol import SYNC_ID, TORQUE_ID, encoder_id
from tests.helpers.daemon_config import config
from tests.helpers.recording_sink import RecordingSink
from tests.helpers.true_poses_held import TruePosesHeld


def _records(sink: RecordingSink) -> list[Any]:
    return [record for batch in sink.batches for record in batch]


@pytest.mark.wallclock
def test_a_torque_is_logged_when_it_was_sent_after_the_encoders_it_answers() -> None:
    sink = RecordingSink()
    # On the wall clock, where the times differ; a busy machine may end the run early (a miss
    # limit of 1000 keeps late replies from doing so): what it logged until then is checked.
    cfg = config(loop={"duration_s": 0.3, "rate_hz": 1000.0, "miss_limit": 1000})
    run_on_emulator(cfg, realtime=True, log_sink=sink)
    frames = [r for r in _records(sink) if isinstance(r, CanRecord)]
    encoders = {encoder_id(1), encoder_id(2)}
    last_encoder_ns = None
    checked = 0
    for frame in frames:
        if frame.arbitration_id == SYNC_ID:
            last_encoder_ns = None
        elif not frame.tx and frame.arbitration_id in encoders:
            last_encoder_ns = frame.t_ns
        elif frame.tx and frame.arbitration_id == TORQUE_ID and last_encoder_ns is not None:
            assert frame.t_ns >= last_encoder_ns
            checked += 1
    assert checked >= 10
    sent = [frame.t_ns for frame in frames if frame.tx]
    assert sent == sorted(sent)


def test_true_poses_that_come_late_are_logged_at_their_cycles_never_back_in_time() -> None:
    sink = RecordingSink()

    def late_true_poses(inner: Transport) -> TruePosesHeld:
        # Every 10th cycle's TRUE_POSE and the next one's come after the SYNC of the cycle
        # after: two cycles and one cycle late, in order, as after a stall of the emulator.
        return TruePosesHeld(
            inner,
            held=lambda syncs: syncs % 10 in (1, 2),
            released=lambda syncs: syncs % 10 == 3,
        )

    cfg = config(loop={"duration_s": 1.0})
    run = run_on_emulator(cfg, log_sink=sink, wrap_transport=late_true_poses)
    assert run.result.state is DaemonState.DONE, run.result.message
    times = [r.t_ns for r in _records(sink) if isinstance(r, TruePoseRecord)]
    assert len(times) > 150
    assert times == sorted(times)
    period_ns = round(1e9 / cfg.rate_hz)
    # In lockstep each is at the deadline of the cycle it was latched in: a whole period on.
    assert {b - a for a, b in itertools.pairwise(times)} == {period_ns}
