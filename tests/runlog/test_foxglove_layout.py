"""docs/foxglove-layout.json opens a run log as it is: every topic it names is a channel of a
demo's log, every plotted field a field of that channel's schema, every frame one the log's
transforms have, and its panels are the ones the docs promise."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.runlog import TOPIC_TF
from afsmc_hil.runlog.cdr import parse_ros2msg
from tests.helpers.mcap_messages import messages_by_topic

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"


@pytest.fixture(scope="module")
def layout() -> dict[str, Any]:
    document: dict[str, Any] = json.loads(LAYOUT.read_text(encoding="utf-8"))
    return document


@pytest.fixture(scope="module")
def demo_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = config_for_scenario(
        "paper-circle", bus={"interface": "virtual"}, loop={"duration_s": 1.0}
    )
    run = run_on_emulator(config, log_dir=tmp_path_factory.mktemp("layout"))
    assert run.log_path is not None
    return run.log_path


def _fields(path: Path) -> dict[str, set[str]]:
    """Topic -> the top-level field names its schema gives."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    out = {}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        if schema.encoding == "ros2msg":
            message = parse_ros2msg(schema.name, schema.data.decode())
            out[channel.topic] = {field.name for field in message.fields}
        else:
            out[channel.topic] = set(json.loads(schema.data)["properties"])
    return out


def _leaves(tree: Any) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    return _leaves(tree["first"]) + _leaves(tree["second"])


def test_the_layout_shows_the_panels_the_docs_promise(layout: dict[str, Any]) -> None:
    panels = _leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    kinds = sorted(panel.split("!")[0] for panel in panels)
    assert kinds == ["3D", "Plot", "Plot", "Plot", "Plot", "Plot", "RosOut"]
    titles = " ".join(layout["configById"][p].get("title", "") for p in panels).lower()
    for wanted in ("tracking error", "torques", "sliding surfaces", "switching gains", "lateness"):
        assert wanted in titles


def test_every_plotted_field_is_a_field_of_a_channel_of_the_log(
    layout: dict[str, Any], demo_log: Path
) -> None:
    fields = _fields(demo_log)
    plotted = [
        series["value"]
        for config in layout["configById"].values()
        for series in config.get("paths", [])
    ]
    assert len(plotted) == 11
    for value in plotted:
        topic, _, field = value.partition(".")
        assert field in fields[topic], value


def test_every_topic_and_frame_the_layout_names_is_in_the_log(
    layout: dict[str, Any], demo_log: Path
) -> None:
    fields = _fields(demo_log)
    configs = layout["configById"]
    three_d = configs["3D!afsmc-scene"]
    assert set(three_d["topics"]) <= set(fields)
    assert configs["RosOut!afsmc-log"]["topicToRender"] in fields
    frames = {"odom"} | {
        tf["child_frame_id"] for _, tf in messages_by_topic(demo_log, [TOPIC_TF])[TOPIC_TF]
    }
    named = {key.removeprefix("frame:") for key in three_d["transforms"]}
    assert named == frames
    assert three_d["followTf"] in frames
