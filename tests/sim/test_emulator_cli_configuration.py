"""A bad configuration of `afsmc-sim` (scenario, fault) is one line and exit 2, as for
`afsmc-hil`."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from sim_device.cli import main
from tests.helpers.console_scripts import script


def _one_line_exit_2(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("afsmc-sim: error: ")
    assert message in err
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "no-such-scenario"], "unknown scenario 'no-such-scenario'"),
        (["--scenario", "/nonexistent.toml"], "/nonexistent.toml: cannot read the scenario"),
    ],
)
def test_a_bad_configuration_is_one_line_and_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    _one_line_exit_2(argv, message, capsys)


def test_a_fault_out_of_range_in_the_scenario_file_exits_2_as_the_same_flag_does(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "lossy.toml"
    path.write_text("[faults]\ndrop_probability = 2\n", encoding="utf-8")
    _one_line_exit_2(["--scenario", str(path)], "lossy.toml: key 'faults.drop_probability'", capsys)
    with pytest.raises(SystemExit) as exit_info:
        main(["--drop-probability", "2"])
    assert exit_info.value.code == 2


def test_the_installed_program_exits_2_on_a_missing_scenario_file() -> None:
    done = subprocess.run(
        [script("afsmc-sim"), "--scenario", "/nonexistent.toml"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1


def test_a_plant_encoder_finer_than_counts_per_rev_holds_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "fine.toml"
    path.write_text("[plant]\nencoder_cpr = 20000000\n", encoding="utf-8")
    _one_line_exit_2(
        ["--scenario", str(path)],
        "fine.toml: plant.encoder_cpr: 20000000 counts is outside the range of the drivers' "
        "counts_per_rev parameter, [1, 16777216]",
        capsys,
    )


def test_a_fault_on_no_driver_in_the_scenario_file_is_one_line_naming_the_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "ghost.toml"
    path.write_text("[faults]\nmute_node_id = 9\n", encoding="utf-8")
    _one_line_exit_2(
        ["--scenario", str(path)],
        "ghost.toml: faults.mute_node_id: node 9 is neither the left driver (1) nor the right "
        "driver (2)",
        capsys,
    )


@pytest.mark.parametrize(
    ("rate_hz", "why"),
    [("5000.0", "5000 Hz is outside (0, 2000]"), ("0.0001", "0.0001 Hz is below 1/3600 Hz")],
)
def test_a_scenario_control_rate_the_rate_flag_refuses_exits_2_naming_the_key(
    rate_hz: str, why: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "rate.toml"
    path.write_text(f"control_rate_hz = {rate_hz}\nduration_s = 1e5\n", encoding="utf-8")
    # Refused before the link is opened: this serial port does not exist.
    _one_line_exit_2(
        ["--interface", "serial", "--channel", str(tmp_path / "no-tty"), "--scenario", str(path)],
        f"rate.toml: key 'control_rate_hz': {why}",
        capsys,
    )


@pytest.mark.parametrize(
    ("flag", "node_flag"),
    [
        ("--stuck-encoder-at-s", "--stuck-encoder-node-id"),
        ("--reset-at-s", "--reset-node-id"),
        ("--heartbeat-stop-at-s", "--heartbeat-stop-node-id"),
    ],
)
def test_a_fault_time_for_no_driver_exits_2_naming_the_flag_that_selects_one(
    flag: str, node_flag: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Refused before the link is opened: this serial port does not exist.
    no_link = ["--interface", "serial", "--channel", str(tmp_path / "no-tty")]
    _one_line_exit_2(
        [*no_link, flag, "2"],
        f"{flag}: no driver is selected for this fault; give {node_flag}",
        capsys,
    )


def test_a_fault_time_flag_times_the_fault_of_the_driver_the_scenario_selects(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "stuck.toml"
    path.write_text("[faults]\nstuck_encoder_node_id = 2\n", encoding="utf-8")
    no_link = ["--interface", "serial", "--channel", str(tmp_path / "no-tty")]
    assert main([*no_link, "--scenario", str(path), "--stuck-encoder-at-s", "2"]) == 1
    assert "cannot open serial port" in capsys.readouterr().err


def test_a_hand_edited_flash_file_that_does_not_pass_is_a_warning_naming_the_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flash = tmp_path / "left-driver.json"
    flash.write_text(
        '{"format": "afsmc-sim driver flash 1", "parameters": {"torque_limit_nm": "0.3"}}',
        encoding="utf-8",
    )
    no_link = ["--interface", "serial", "--channel", str(tmp_path / "no-tty")]
    assert main([*no_link, "--flash-dir", str(tmp_path)]) == 1
    warning, _ = capsys.readouterr().err.splitlines()
    assert warning.startswith(f"afsmc-sim: warning: {flash}: PARAM.torque_limit_nm: ")
    assert warning.endswith("the left driver boots with its defaults in FAULT PARAMETERS")
