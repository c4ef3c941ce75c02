"""monitor of a node that is not on the bus is an error naming it, not an empty row."""

from __future__ import annotations

import pytest

from sim_device.emulator import RobotEmulator
from tests.helpers.bringup_bench import Bench

pytestmark = pytest.mark.wallclock

Rig = tuple[Bench, RobotEmulator]


def test_monitor_of_a_node_that_does_not_answer_names_it(bench: Rig) -> None:
    rig, _ = bench
    result = rig.run("monitor", "9", "--once")
    assert result.code == 1
    assert result.err.strip() == (
        "afsmc-bringup: error: node 9 did not answer with a HEARTBEAT or an ENCODER within 0.3 s"
    )
    assert result.out == ""


def test_monitor_of_a_node_among_others_names_the_silent_one(bench: Rig) -> None:
    rig, _ = bench
    result = rig.run("monitor", "1", "9", "--once", "--sync-hz", "0")
    assert result.code == 1
    assert "node 9 did not answer" in result.err


def test_monitor_of_named_nodes_that_answer_prints_them(bench: Rig) -> None:
    rig, _ = bench
    result = rig.run("monitor", "2", "--once")
    assert result.code == 0, result.err
    assert [row.split()[:2] for row in result.out.strip().splitlines()[1:]] == [["2", "IDLE"]]
