"""The run's summary gives the part of each cycle's compute time spent sending its frames
(`send_p50_us`, `send_p99_us`): over a serial link most of a cycle's cost is the kernel's."""

from __future__ import annotations

import time

import pytest

from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.drives.afsmc import AfsmcDrives
from afsmc_hil.emulation.harness import run_on_emulator
from tests.helpers.daemon_config import config

SEND_CPU_S = 0.0003


def test_the_send_time_is_a_part_of_the_compute_time() -> None:
    run = run_on_emulator(config(loop={"duration_s": 0.5}))
    t = run.result.timing
    assert run.result.state is DaemonState.DONE
    # Each cycle's send time is within its compute time, so every percentile is too.
    assert 0.0 < t["send_p50_us"] <= t["compute_p50_us"]
    assert 0.0 < t["send_p99_us"] <= t["compute_p99_us"]


def test_a_slow_send_shows_as_send_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """Sends that each take 0.3 ms of the loop thread's CPU (lockstep measures compute on it):
    the SYNC's and the TORQUE's make at least 0.6 ms of each cycle's send time."""
    original = AfsmcDrives._send

    def slow_send(self: AfsmcDrives, *args: object) -> None:
        end = time.thread_time() + SEND_CPU_S
        while time.thread_time() < end:
            pass
        original(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(AfsmcDrives, "_send", slow_send)
    run = run_on_emulator(config(loop={"duration_s": 0.2}))
    t = run.result.timing
    assert run.result.state is DaemonState.DONE
    assert t["send_p50_us"] >= 2 * SEND_CPU_S * 1e6
    assert t["compute_p50_us"] - t["send_p50_us"] < 2 * SEND_CPU_S * 1e6
