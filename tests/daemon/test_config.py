"""The daemon's configuration: scenario plus bus, loop, safety and log, checked before the bus."""

from __future__ import annotations

from pathlib import Path

import pytest

from afsmc_hil.config.daemon import (
    check_describes_a_robot,
    config_for_scenario,
    config_schema_markdown,
    load_config,
)
from afsmc_hil.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _config_error(tmp_path: Path, text: str) -> str:
    """The message of the ConfigError that loading `text` as a config file raises."""
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, text))
    return str(info.value)


def test_the_shipped_example_config_loads() -> None:
    config = load_config(REPO / "config" / "example.toml")
    assert config.settings.bus.channel == "can0"
    assert config.rate_hz == 200.0
    assert config.duration_s is None  # forever = true
    assert config.settings.loop.realtime.cpu_affinity == (1,)
    assert config.scenario.reference.name == "circle"
    check_describes_a_robot(config)  # by its scenario


def test_config_tables_override_the_scenario_key_by_key(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        'scenario = "paper-circle"\n[loop]\nrate_hz = 1000\n[controller]\ntype = "smc"\n'
        "[controller.sliding]\nsurface_gain_per_s = 4.0\n",
    )
    config = load_config(path)
    assert config.rate_hz == 1000.0
    assert config.scenario.controller.type == "smc"
    assert config.scenario.controller.sliding.surface_gain_per_s == 4.0
    # untouched scenario keys keep the scenario's values
    assert config.scenario.controller.sliding.error_scale_m == 0.01
    assert config.duration_s == 20.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[bus]\nchanel = 'can0'\n", "robot.toml: unknown key 'bus.chanel'"),
        ("[loop]\nrate_hz = 'fast'\n", "robot.toml: key 'loop.rate_hz': expected number"),
        ("[loop]\nmiss_limit = -1\n", "key 'loop.miss_limit': expected a number [0, 1000], got -1"),
        ("[safety]\ntorque_limit_nm = -1\n", "key 'safety.torque_limit_nm'"),
        ("[bus]\nleft_node_id = 2\n", "left_node_id and right_node_id must differ"),
        (
            "[bus]\ninterface = 'socketcn'\n",
            "robot.toml: key 'bus.interface': expected \"serial\" or a python-can interface (",
        ),
        ("[robot]\ntorque_limit_nm = 0.8\n", "above safety.torque_limit_nm 0.5 N m"),
        ("[loop.realtime]\ngc = 'sometimes'\n", "key 'loop.realtime.gc'"),
        ("[loop.realtime]\nspin = 0.9\n", "key 'loop.realtime.spin': expected a number [0.0, 0.8]"),
        ("[wheels]\nx = 1\n", "robot.toml: unknown key 'wheels'"),
        ("[bus]\nchannel = ''\n", "robot.toml: table 'bus': channel: expected a CAN channel"),
        ("[log]\ndirectory = ' '\n", "robot.toml: table 'log': directory: expected the folder"),
        ("scenario = 'no-such-scenario'\n", "unknown scenario 'no-such-scenario'"),
        ("[loop\n", "robot.toml: not valid TOML"),
    ],
)
def test_a_bad_config_is_an_error_naming_file_and_key(
    tmp_path: Path, text: str, message: str
) -> None:
    assert message in _config_error(tmp_path, text)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[bus]\nchanel = 'can0'\n", "unknown key 'bus.chanel' (did you mean 'bus.channel'?)"),
        ("[loop.realtime]\nfifo_prio = 80\n", "(did you mean 'loop.realtime.fifo_priority'?)"),
        ("[logg]\nenabled = false\n", "unknown key 'logg' (did you mean 'log'?)"),
    ],
)
def test_a_misspelt_key_is_named_with_the_key_it_is_most_likely_meant_to_be(
    tmp_path: Path, text: str, message: str
) -> None:
    assert message in _config_error(tmp_path, text)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[safety]\nmiss_limit = 3\n", "key 'safety.miss_limit': miss_limit goes in [loop],"),
        ("[loop]\nlock_memory = true\n", "lock_memory goes in [loop.realtime], not in [loop]"),
        ("miss_limit = 3\n", "key 'miss_limit': miss_limit goes in [loop], not at the top level"),
        (
            "[loop]\ncontrol_rate_hz = 1000.0\n",
            "key 'loop.control_rate_hz': control_rate_hz goes at the top level",
        ),
    ],
)
def test_a_key_in_the_wrong_table_is_named_with_the_table_it_goes_in(
    tmp_path: Path, text: str, message: str
) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, text))
    assert str(info.value).startswith(f"{tmp_path / 'robot.toml'}: unknown key ")
    assert message in str(info.value)


def test_a_missing_config_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read"):
        load_config(tmp_path / "nope.toml")


def test_a_config_file_that_is_not_utf8_is_named(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes('scenario = "paper-circle"  # r\u00e9glage\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match=r"latin1\.toml: not UTF-8 text, as TOML must be"):
        load_config(path)


@pytest.mark.parametrize("text", ["", "# [bus]\n# channel = 'can0'\n"])
def test_an_empty_config_file_is_an_error_not_a_run_on_the_defaults(
    tmp_path: Path, text: str
) -> None:
    with pytest.raises(ConfigError, match=r"robot\.toml: the configuration is empty"):
        load_config(write(tmp_path, text))


def test_the_schema_documents_every_daemon_key_with_unit_and_default() -> None:
    table = config_schema_markdown()
    assert "| `loop.rate_hz` | number | Hz | 0.0 |" in table
    assert "`safety.driver_watchdog_ms` | integer | ms | 25 |" in table
    assert "`log.flush_interval_s`" in table


def test_demo_configs_take_tables_as_dicts() -> None:
    config = config_for_scenario("paper-circle", bus={"interface": "virtual", "channel": "x"})
    assert config.settings.bus.interface == "virtual"


def test_the_schema_document_is_current() -> None:
    text = (REPO / "config" / "SCHEMA.md").read_text(encoding="utf-8")
    assert config_schema_markdown() in text, "regenerate config/SCHEMA.md"


def test_a_duration_longer_than_a_loop_can_count_is_refused_naming_the_key(tmp_path: Path) -> None:
    path = tmp_path / "long.toml"
    path.write_text('scenario = "paper-circle"\n[loop]\nduration_s = 1e308\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"loop\.duration_s.*1e\+308"):
        load_config(path)
