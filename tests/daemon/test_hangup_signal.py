"""SIGHUP, a terminal that went away, starts the safe stop; under `nohup`, which starts the
daemon with SIGHUP ignored so that the run outlives the SSH session, it changes nothing."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator

import pytest

from afsmc_hil.cli.stop_signals import stop_signals


class _Daemon:
    def __init__(self) -> None:
        self.stop_requested = False

    def request_stop(self) -> None:
        self.stop_requested = True


@pytest.fixture
def hangup_disposition() -> Iterator[None]:
    """Whatever a test sets for SIGHUP is undone after it."""
    previous = signal.getsignal(signal.SIGHUP)
    yield
    signal.signal(signal.SIGHUP, previous)


def _hang_up_inside_stop_signals() -> _Daemon:
    daemon = _Daemon()
    with stop_signals(daemon):
        os.kill(os.getpid(), signal.SIGHUP)
        signal.getsignal(signal.SIGHUP)  # a Python handler has run by the next call
    return daemon


def test_a_terminal_that_goes_away_starts_the_safe_stop(hangup_disposition: None) -> None:
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    assert _hang_up_inside_stop_signals().stop_requested


def test_a_daemon_started_under_nohup_keeps_running_when_the_terminal_goes_away(
    hangup_disposition: None,
) -> None:
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    daemon = _hang_up_inside_stop_signals()
    assert not daemon.stop_requested
    assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN  # still ignored after the run
