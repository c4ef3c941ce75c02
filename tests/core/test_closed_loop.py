"""What the control core must show at 200 Hz with encoder odometry, metrics on the true pose."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from afsmc_hil.config.scenario import Scenario, load_scenario
from afsmc_hil.core.metrics import TrackingMetrics
from afsmc_hil.core.references import LineReference
from afsmc_hil.emulation.simulation import RunRecord, run_scenario


class Runs:
    """Each (scenario, controller) run once per module: a 20 s run takes a fraction of a second."""

    def __init__(self) -> None:
        self._records: dict[tuple[str, str], RunRecord] = {}

    def record(self, scenario: str, controller: str) -> RunRecord:
        key = (scenario, controller)
        if key not in self._records:
            self._records[key] = run_scenario(load_scenario(scenario), controller)
        return self._records[key]

    def metrics(self, scenario: str, controller: str) -> TrackingMetrics:
        return self.record(scenario, controller).metrics()


@pytest.fixture(scope="module")
def runs() -> Runs:
    return Runs()


def settle(m: TrackingMetrics) -> float:
    assert m.settle_time_s is not None, "the run never settled"
    return m.settle_time_s


def test_afsmc_settles_on_the_paper_circle_within_1_5_s(runs: Runs) -> None:
    assert settle(runs.metrics("paper-circle", "afsmc")) <= 1.5


def test_afsmc_settles_no_later_than_kanayama(runs: Runs) -> None:
    afsmc = settle(runs.metrics("paper-circle", "afsmc"))
    assert afsmc <= settle(runs.metrics("paper-circle", "kanayama"))


def test_afsmc_settles_within_ten_percent_of_the_smc(runs: Runs) -> None:
    afsmc = settle(runs.metrics("paper-circle", "afsmc"))
    assert afsmc <= 1.1 * settle(runs.metrics("paper-circle", "smc"))


def test_afsmc_chatters_at_most_a_third_as_much_as_the_smc(runs: Runs) -> None:
    afsmc = runs.metrics("paper-circle", "afsmc").torque_tv_per_s
    assert afsmc <= runs.metrics("paper-circle", "smc").torque_tv_per_s / 3.0


def test_afsmc_steady_error_on_the_paper_circle_is_below_a_millimetre(runs: Runs) -> None:
    assert runs.metrics("paper-circle", "afsmc").steady_max_error_m <= 0.001


def test_afsmc_steady_error_under_disturbance_is_below_1_5_mm(runs: Runs) -> None:
    assert runs.metrics("paper-circle-disturbed", "afsmc").steady_max_error_m <= 0.0015


def test_afsmc_steady_error_under_disturbance_is_no_worse_than_kanayamas(runs: Runs) -> None:
    afsmc = runs.metrics("paper-circle-disturbed", "afsmc").steady_max_error_m
    assert afsmc <= runs.metrics("paper-circle-disturbed", "kanayama").steady_max_error_m


def with_sliding_gains(scenario: Scenario, **gains: float) -> Scenario:
    sliding = dataclasses.replace(scenario.controller.sliding, **gains)
    return dataclasses.replace(
        scenario, controller=dataclasses.replace(scenario.controller, sliding=sliding)
    )


def test_with_control_md_default_fuzzy_scales_the_disturbed_afsmc_still_holds_1_5_mm() -> None:
    scenario = with_sliding_gains(
        load_scenario("paper-circle-disturbed"), error_scale_m=0.05, error_rate_scale_m_s=0.02
    )
    assert run_scenario(scenario, "afsmc").metrics().steady_max_error_m <= 0.0015


def test_afsmc_with_d_min_above_the_disturbance_bound_beats_kanayama_twice(runs: Runs) -> None:
    # The robustness condition of control.md 4.4: D_min > p_m (about 0.18 m/s^2 here).
    scenario = with_sliding_gains(
        load_scenario("paper-circle-disturbed"), min_switching_gain_m_s2=0.2
    )
    afsmc = run_scenario(scenario, "afsmc").metrics().steady_max_error_m
    assert afsmc <= runs.metrics("paper-circle-disturbed", "kanayama").steady_max_error_m / 2


def test_odometry_tracks_the_true_pose_to_a_tenth_of_a_millimetre(runs: Runs) -> None:
    record = runs.record("paper-circle", "afsmc")
    drift = np.hypot(
        record.column("est_x_m") - record.column("true_x_m"),
        record.column("est_y_m") - record.column("true_y_m"),
    )
    assert drift.max() < 1e-4


def test_every_controller_tracks_both_scenarios(runs: Runs) -> None:
    for scenario in ("paper-circle", "paper-circle-disturbed"):
        for controller in ("afsmc", "smc", "kanayama"):
            m = runs.metrics(scenario, controller)
            assert m.settle_time_s is not None and m.settle_time_s < 2.0
            assert m.peak_torque_nm <= 0.5


def test_counter_wrap_during_the_run_changes_nothing(runs: Runs) -> None:
    scenario = load_scenario("paper-circle")
    near_wrap = dataclasses.replace(
        scenario, plant=dataclasses.replace(scenario.plant, encoder_start_counts=2**31 - 3000)
    )
    wrapped = run_scenario(near_wrap, "afsmc")
    plain = runs.record("paper-circle", "afsmc")
    np.testing.assert_array_equal(wrapped.table, plain.table)


def test_reversed_left_encoder_is_handled_when_the_model_knows_it(runs: Runs) -> None:
    scenario = load_scenario("paper-circle")
    reversed_left = dataclasses.replace(
        scenario,
        robot=dataclasses.replace(scenario.robot, encoder_sign_left=-1),
        plant=dataclasses.replace(scenario.plant, encoder_sign_left=-1),
    )
    reversed_run = run_scenario(reversed_left, "afsmc")
    np.testing.assert_array_equal(reversed_run.table, runs.record("paper-circle", "afsmc").table)


def test_a_heavier_robot_than_modelled_is_still_tracked() -> None:
    scenario = load_scenario("paper-circle")
    heavier = dataclasses.replace(
        scenario, plant=dataclasses.replace(scenario.plant, chassis_mass_kg=1.3)
    )
    m = run_scenario(heavier, "afsmc").metrics()
    assert m.settle_time_s is not None and m.steady_max_error_m < 0.001


def test_the_run_is_deterministic(runs: Runs) -> None:
    again = run_scenario(load_scenario("paper-circle"), "afsmc")
    np.testing.assert_array_equal(again.table, runs.record("paper-circle", "afsmc").table)


@pytest.mark.parametrize("controller", ["afsmc", "smc", "kanayama"])
def test_a_line_that_starts_behind_the_robot_is_tracked(controller: str) -> None:
    # The robot faces 2.5 rad away from the line: on the way round its wheels pass the 32.767
    # rad/s that the drivers can report, and odometry must not take that for their speed.
    scenario = dataclasses.replace(
        load_scenario("paper-circle"), reference=LineReference(heading_rad=2.5)
    )
    m = run_scenario(scenario, controller).metrics()
    assert m.settle_time_s is not None and m.settle_time_s < 5.0
    assert m.steady_max_error_m < 0.001
