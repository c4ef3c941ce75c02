"""`check` fails a run that did not end DONE or whose log is incomplete, unless allowed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.config.emulation import Faults
from afsmc_hil.emulation.harness import run_on_emulator
from tests.helpers.analyze_cli import analyze

BOUNDS = ("--max-settle-s", "2", "--max-peak-torque-nm", "0.5")


@pytest.fixture(scope="module")
def faulted_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper circle with the left driver's heartbeats stopping at 4 s: FAULT at about 4.25 s."""
    config = config_for_scenario(
        "paper-circle", bus={"interface": "virtual"}, loop={"duration_s": 6.0}
    )
    run = run_on_emulator(
        config,
        log_dir=tmp_path_factory.mktemp("fault"),
        faults=Faults(heartbeat_stop_node_id=1, heartbeat_stop_at_s=4.0),
    )
    assert run.result.state.value == "FAULT" and run.log_path is not None
    return run.log_path


def test_check_fails_a_run_that_ended_in_fault_whatever_its_bounds(faulted_log: Path) -> None:
    code, out, _ = analyze("check", str(faulted_log), *BOUNDS)
    assert code == 1
    lines = out.splitlines()
    assert lines[0].startswith("FAIL ended = FAULT, not DONE (fault cause: ")
    assert [line[:4] for line in lines[1:]] == ["ok  ", "ok  "]


def test_check_with_allow_fault_judges_a_faulted_run_on_its_bounds(faulted_log: Path) -> None:
    code, out, _ = analyze("check", str(faulted_log), *BOUNDS, "--allow-fault")
    assert code == 0
    assert out.splitlines()[0].startswith("ok   ended = FAULT") and "FAIL" not in out


def test_check_fails_a_log_cut_short(short_afsmc: dict[str, Any], tmp_path: Path) -> None:
    data = Path(short_afsmc["log"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    code, out, _ = analyze("check", str(cut), "--max-peak-torque-nm", "1")
    assert code == 1
    assert "FAIL ended = unknown" in out and "FAIL complete = no" in out
    code, out, _ = analyze("check", str(cut), "--max-peak-torque-nm", "1", "--allow-fault")
    assert code == 0 and "FAIL" not in out


def test_check_of_a_whole_run_that_ended_done_prints_only_its_bounds(
    short_afsmc: dict[str, Any],
) -> None:
    code, out, _ = analyze("check", short_afsmc["log"], "--max-peak-torque-nm", "1")
    assert code == 0 and out.splitlines() == [
        line for line in out.splitlines() if "peak_torque_nm" in line
    ]


def test_check_of_a_run_that_faulted_before_tracking_says_how_it_ended(tmp_path: Path) -> None:
    # The right driver never answers: its parameters are not accepted, and the run ends in
    # FAULT before its first control cycle.
    config = config_for_scenario(
        "paper-circle", bus={"interface": "virtual"}, loop={"duration_s": 1.0}
    )
    run = run_on_emulator(config, log_dir=tmp_path, faults=Faults(mute_node_id=2))
    assert run.result.state.value == "FAULT" and run.log_path is not None
    code, out, err = analyze("check", str(run.log_path), *BOUNDS)
    assert code == 1
    assert out.splitlines() == [
        f"FAIL ended = FAULT, not DONE (fault cause: parameter not accepted; {run.result.message})"
    ]
    assert err.endswith("fewer than two control cycles were logged\n")
