"""The cycle's send time: the part of its compute time spent in the drives' sending calls, which
is where a slow link (a pty, a serial port) shows."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.runlog import TOPIC_TIMING
from afsmc_hil.transport import Transport
from firmware_protocol import Frame
from tests.helpers.daemon_config import config
from tests.helpers.mcap_messages import messages

SLOW_SEND_NS = 400_000


class SlowLink:
    """The daemon's transport, each send taking `SLOW_SEND_NS` of the thread's CPU time (what
    a lockstep run's compute time is measured on)."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        self.rejected = 0

    def send(self, frame: Frame) -> None:
        until = time.thread_time_ns() + SLOW_SEND_NS
        while time.thread_time_ns() < until:
            pass
        self.inner.send(frame)

    def recv(self, timeout_s: float | None) -> Frame | None:
        return self.inner.recv(timeout_s)

    def close(self) -> None:
        self.inner.close()


def test_the_send_time_is_the_part_of_the_compute_time_the_sends_take(tmp_path: Path) -> None:
    run = run_on_emulator(
        config(loop={"duration_s": 0.2}), log_dir=tmp_path, wrap_transport=SlowLink
    )
    assert run.result.state is DaemonState.DONE, run.result.message
    timing = run.result.timing
    # Two sends a cycle on the afsmc protocol: the SYNC and the TORQUE.
    assert 2 * SLOW_SEND_NS / 1e3 <= timing["send_p50_us"] < 3 * SLOW_SEND_NS / 1e3
    assert timing["send_p50_us"] < timing["compute_p50_us"]
    assert timing["send_p99_us"] <= timing["compute_p99_us"]
    assert run.log_path is not None
    logged = messages(run.log_path, TOPIC_TIMING)
    send = np.array([m["send_us"] for m in logged])
    compute = np.array([m["compute_us"] for m in logged])
    assert len(logged) == timing["cycles"] and np.all(send >= 2 * SLOW_SEND_NS / 1e3)
    assert np.all(send < compute)
    assert float(np.percentile(send, 99)) == timing["send_p99_us"]
