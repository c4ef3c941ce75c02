"""A daemon killed outright on the wall clock leaves its log to the writer process, which
closes the file with a summary record saying so: the analysis tells that ending as it is."""

from __future__ import annotations

from pathlib import Path

import pytest

from afsmc_hil.runlog.sink import ProcessLogSink
from tests.helpers.analyze_cli import analyze
from tests.helpers.synthetic_logs import OFFSET_NS, RUN_INFO, cycle


@pytest.fixture(scope="module")
def vanished_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("vanished") / "run.mcap"
    sink = ProcessLogSink(
        path, epoch_offset_ns=OFFSET_NS, run_info=RUN_INFO, config={}, internal_names=()
    )
    for k in range(100):
        assert sink.put(cycle(k))
    sink._pipe.close()  # what the kernel does when the daemon is killed
    assert sink._proc.wait(timeout=60) == 0
    return path


def test_info_says_the_daemon_vanished(vanished_log: Path) -> None:
    code, out, err = analyze("info", str(vanished_log))
    assert code == 0, err
    assert "ended:       unknown (daemon vanished before closing the log)" in out
    assert "?" not in out.split("ended:")[1]


def test_check_fails_it_saying_the_daemon_vanished(vanished_log: Path) -> None:
    code, out, _ = analyze("check", str(vanished_log), "--max-peak-torque-nm", "1")
    assert code == 1
    assert out.splitlines()[0] == (
        "FAIL ended = unknown (daemon vanished before closing the log: the run did not end "
        "in order)"
    )
