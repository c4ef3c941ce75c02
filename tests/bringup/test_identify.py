"""identify on the emulator whose plant differs from the [robot] model: the estimates of M_v and
M_w come within 10 % of the plant's, and the [robot] fragment is one the daemon accepts."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterator
from pathlib import Path

import pytest

from afsmc_hil.config import parse_config
from sim_device.emulator import RobotEmulator
from sim_device.plant import PlantParams
from tests.bringup.conftest import Bench, emulator_config, running_emulator

MISMATCHED = PlantParams(chassis_mass_kg=1.3, chassis_inertia_kg_m2=0.013)
"""The robot model says 1.0 kg and 0.01 kg m^2."""


@pytest.fixture
def mismatched(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> Iterator[tuple[Bench, RobotEmulator]]:
    rig = Bench(capsys, tmp_path)
    with running_emulator(rig.channel, emulator_config(plant=MISMATCHED)) as emulator:
        yield rig, emulator


def test_identify_refuses_without_yes(mismatched: tuple[Bench, RobotEmulator]) -> None:
    rig, emulator = mismatched
    result = rig.run("identify")
    assert result.code == 2 and "--yes" in result.err
    assert emulator.counters.frames_received == 0


def test_identify_comes_within_ten_percent_of_the_plant(
    mismatched: tuple[Bench, RobotEmulator], tmp_path: Path
) -> None:
    rig, _ = mismatched
    out = tmp_path / "robot.toml"
    result = rig.run(
        "identify", "--yes", "--json", "--out", str(out), "--rate-hz", "100", "--watchdog-ms", "200"
    )
    assert result.code == 0, result.err
    found = json.loads(result.out)
    true_m_v = MISMATCHED.translational_inertia_kg
    true_m_w = MISMATCHED.rotational_inertia_kg_m2
    print(f"M_v {found['m_v_kg']:.5f} +- {found['m_v_kg_95']:.5f} (plant {true_m_v:.5f})")
    print(f"M_w {found['m_w_kg_m2']:.6f} +- {found['m_w_kg_m2_95']:.6f} (plant {true_m_w:.6f})")
    assert found["m_v_kg"] == pytest.approx(true_m_v, rel=0.10)
    assert found["m_w_kg_m2"] == pytest.approx(true_m_w, rel=0.10)
    assert 0 < found["m_v_kg_95"] < 0.1 * true_m_v
    robot = parse_config(tomllib.loads(out.read_text()), source=str(out)).scenario.robot
    assert robot.translational_inertia_kg == pytest.approx(true_m_v, rel=0.10)
    assert robot.rotational_inertia_kg_m2 == pytest.approx(true_m_w, rel=0.10)
    assert robot.chassis_mass_kg == pytest.approx(1.3, rel=0.12)
