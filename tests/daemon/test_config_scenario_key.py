"""The `scenario` key of a config file: a shipped name, or a path taken from the file's folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from afsmc_hil.config import load_config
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
