"""The `scenario` key of a config file: a shipped name, or a path taken from the file's folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from afsmc_hil.config.daemon import load_config
from afsmc_hil.core.references import CircleReference, WaypointReference
from afsmc_hil.errors import ConfigError


def test_a_relative_scenario_path_is_taken_from_the_config_files_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "etc"
    (folder / "scenarios").mkdir(parents=True)
    (folder / "scenarios" / "lab.toml").write_text("duration_s = 7.0\n", encoding="utf-8")
    config_path = folder / "robot.toml"
    config_path.write_text('scenario = "scenarios/lab.toml"\n', encoding="utf-8")
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # systemd starts the daemon in /
    config = load_config(config_path)
    assert config.scenario.duration_s == 7.0
    assert config.scenario.name == "lab"


def test_a_shipped_scenario_name_still_works(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text('scenario = "paper-circle"\n', encoding="utf-8")
    assert load_config(path).scenario.name == "paper-circle"


def test_an_unreadable_scenario_names_the_config_file_the_key_and_the_path(
    tmp_path: Path,
) -> None:
    path = tmp_path / "robot.toml"
    path.write_text('scenario = "missing.toml"\n', encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value) == (
        f"{path}: key 'scenario': {tmp_path / 'missing.toml'}: cannot read the scenario: "
        "No such file or directory"
    )


def test_an_unknown_top_level_table_lists_every_valid_top_level_key(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[logg]\nenabled = false\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert message.startswith(f"{path}: unknown key 'logg' (did you mean 'log'?); ")
    assert "; expected one of: " in message
    expected = message.split("expected one of: ", 1)[1].split(", ")
    for key in ("description", "control_rate_hz", "robot", "controller", "reference", "plant"):
        assert key in expected
    for key in ("scenario", "bus", "loop", "safety", "log"):
        assert key in expected


def test_a_reference_of_another_type_replaces_the_scenarios_not_merges_with_it(
    tmp_path: Path,
) -> None:
    # paper-circle's reference is a circle: its centre and radius are no waypoint path's keys.
    path = tmp_path / "robot.toml"
    path.write_text(
        'scenario = "paper-circle"\n[reference]\ntype = "waypoints"\n'
        "waypoints_m = [[0.2, 0.1], [0.5, 0.3], [0.8, 0.1]]\n",
        encoding="utf-8",
    )
    assert isinstance(load_config(path).scenario.reference, WaypointReference)


def test_a_reference_of_the_same_type_is_merged_key_by_key(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text('scenario = "paper-circle"\n[reference]\nradius_m = 0.3\n', encoding="utf-8")
    reference = load_config(path).scenario.reference
    assert isinstance(reference, CircleReference)
    assert reference.radius_m == 0.3
    assert reference.angular_speed_rad_s == 0.5  # the scenario's


def test_another_controller_type_keeps_the_scenarios_gains(tmp_path: Path) -> None:
    # The controller table holds every controller's gains; `type` only picks one.
    path = tmp_path / "robot.toml"
    path.write_text('scenario = "paper-circle"\n[controller]\ntype = "smc"\n', encoding="utf-8")
    controller = load_config(path).scenario.controller
    assert controller.type == "smc"
    assert controller.sliding.error_scale_m == 0.01  # paper-circle's, not the default 0.05
