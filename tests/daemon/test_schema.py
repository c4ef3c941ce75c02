"""The configuration schema: defaults filled in, every kind of mistake named precisely."""

from __future__ import annotations

import pytest

from afsmc_hil.schema import ConfigError, Key, Section, markdown_table, validate

SCHEMA = Section(
    "",
    keys=(Key("name", "str", choices=("afsmc", "smc")),),
    sections=(
        Section(
            "loop",
            keys=(
                Key(
                    "rate_hz",
                    "float",
                    200.0,
                    "Hz",
                    "control rate",
                    minimum=0,
                    exclusive_minimum=True,
                ),
                Key("miss_limit", "int", 3, "", "consecutive misses", minimum=1, maximum=100),
                Key("cpus", "int_list", (), "", "CPU affinity", minimum=0),
                Key("lock", "bool", False),
                Key("priority", "int", None, nullable=True),
            ),
        ),
        Section("gains", open_keys=True, open_key_description="controller gains"),
    ),
)


def test_defaults_are_filled_in_and_integers_accepted_as_floats() -> None:
    out = validate({"name": "afsmc", "loop": {"rate_hz": 1000}}, SCHEMA, "x.toml")
    assert out == {
        "name": "afsmc",
        "loop": {"rate_hz": 1000.0, "miss_limit": 3, "cpus": [], "lock": False, "priority": None},
        "gains": {},
    }
    assert isinstance(out["loop"]["rate_hz"], float)


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({}, "x.toml: name: missing; expected a string"),
        ({"name": "pid"}, "x.toml: name: expected one of afsmc, smc, found 'pid'"),
        (
            {"name": "smc", "lop": {}},
            "x.toml: lop: unknown key (known keys here: gains, loop, name)",
        ),
        ({"name": "smc", "loop": {"rate_hz": 0}}, "x.toml: loop.rate_hz: expected a value > 0 Hz"),
        (
            {"name": "smc", "loop": {"rate_hz": "fast"}},
            "loop.rate_hz: expected a number, found str",
        ),
        ({"name": "smc", "loop": {"miss_limit": 2.5}}, "loop.miss_limit: expected an integer"),
        ({"name": "smc", "loop": {"miss_limit": 101}}, "loop.miss_limit: expected a value <= 100"),
        ({"name": "smc", "loop": {"lock": 1}}, "loop.lock: expected true or false, found int"),
        ({"name": "smc", "loop": {"cpus": [0, -1]}}, "loop.cpus[1]: expected a value >= 0"),
        ({"name": "smc", "loop": 5}, "x.toml: loop: expected a table, found int"),
        ({"name": "smc", "gains": {"K": True}}, "gains.K: expected a number, found bool"),
        ({"name": "smc", "loop": {"rate_hz": float("nan")}}, "expected a finite number"),
    ],
)
def test_each_mistake_names_file_key_and_expectation(doc: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError) as info:
        validate(doc, SCHEMA, "x.toml")
    assert message in str(info.value)


def test_documentation_table_lists_every_key_with_unit_and_default() -> None:
    table = markdown_table(SCHEMA)
    assert "| `loop.rate_hz` | float | Hz | 200.0 | > 0 | control rate |" in table
    assert "| `name` | str |  | required | afsmc / smc |  |" in table
    assert "| `gains.*` | float |" in table
