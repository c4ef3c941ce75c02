"""The lockstep emulator runs at the host's rate: the daemon's `loop.rate_hz` when it overrides
the scenario's `control_rate_hz`, and `afsmc-sim --rate-hz`."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest

from afsmc_hil.config.daemon import config_for_scenario
from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import EmulatorRun, run_on_emulator
from firmware_protocol import Sync, TruePose
from sim_device.cli import main
from sim_device.emulator import EmulatorConfig, RobotEmulator
from tests.helpers.emulator_rig import lockstep_host, scenario, true_poses
from tests.helpers.sim_process import collect, emulator_process, stopped_with

DURATION_S = 0.5


def _daemon_run(rate_hz: float) -> tuple[EmulatorRun, RobotEmulator]:
    """The paper circle for `DURATION_S` with `loop.rate_hz`, in lockstep on the frame pipe."""
    emulators: list[RobotEmulator] = []
    run = run_on_emulator(
        config_for_scenario("paper-circle", loop={"rate_hz": rate_hz, "duration_s": DURATION_S}),
        link="pipe",
        before_run=lambda _daemon, emulator: emulators.append(emulator),
    )
    assert run.result.state is DaemonState.DONE, run.result.message
    return run, emulators[0]


@pytest.fixture(scope="module")
def at_1_khz() -> tuple[EmulatorRun, RobotEmulator]:
    return _daemon_run(1000.0)


def test_a_daemon_at_1_khz_over_a_200_hz_scenario_runs_the_emulator_at_1_khz(
    at_1_khz: tuple[EmulatorRun, RobotEmulator],
) -> None:
    run, emulator = at_1_khz
    counters = emulator.counters
    # SYNC k is at k ms: the run's RUNNING cycles plus a few of arming and stopping.
    assert emulator.time_s == pytest.approx((counters.syncs - 1) * 0.001)
    assert DURATION_S <= emulator.time_s < DURATION_S + 0.02
    # TRUE_POSE with every 5th SYNC: 200 per second of emulator time.
    assert counters.true_poses_sent == math.ceil(counters.syncs / 5)
    true_x = np.asarray(run.result.trace.true)[:, 0]
    rows = np.flatnonzero(~np.isnan(true_x))
    assert len(rows) >= 100
    assert set(np.diff(rows)) == {5}


def test_the_tracking_of_a_1_khz_run_matches_a_200_hz_run_of_the_same_reference(
    at_1_khz: tuple[EmulatorRun, RobotEmulator],
) -> None:
    fast, _ = at_1_khz
    slow, _ = _daemon_run(200.0)
    assert fast.metrics is not None and slow.metrics is not None
    # The same 0.5 s of the same circle: the robot moved as far in both.
    assert fast.metrics.rmse_m == pytest.approx(slow.metrics.rmse_m, rel=0.05)
    assert fast.metrics.iae_m_s == pytest.approx(slow.metrics.iae_m_s, rel=0.05)
    assert fast.metrics.peak_torque_nm <= 0.5


def test_a_control_period_replaces_the_scenarios_and_sets_the_true_pose_thinning() -> None:
    base = scenario(control_rate_hz=200.0)
    assert EmulatorConfig.from_scenario(base).control_period_s == 0.005
    fast = EmulatorConfig.from_scenario(base, control_period_s=0.001)
    assert (fast.control_period_s, fast.true_pose_every) == (0.001, 5)
    with lockstep_host(fast) as host:
        sent = [k for k in range(20) if true_poses(host.sync())]
        assert host.emulator.time_s == pytest.approx(0.019)
    assert sent == [0, 5, 10, 15]


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("0", "0 Hz is outside (0, 2000]"),
        ("-5", "-5 Hz is outside (0, 2000]"),
        ("2000.5", "2000.5 Hz is outside (0, 2000]"),
        ("nan", "nan Hz is outside (0, 2000]"),
        ("fast", "'fast' is not a number"),
        ("1e-300", "1e-300 Hz is below 1/3600 Hz, a control period longer than the emulator"),
    ],
)
def test_a_rate_outside_the_daemons_range_is_bad_usage(
    value: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--rate-hz", value])
    assert exit_info.value.code == 2
    assert f"--rate-hz: {message}" in capsys.readouterr().err


def test_at_rate_hz_1000_a_lockstep_process_sends_true_pose_with_every_5th_sync() -> None:
    with emulator_process("--lockstep", "--rate-hz", "1000") as (process, client):
        collect(client, 5.0, until=4)  # the boot heartbeats
        with_pose = []
        for k in range(11):
            client.send(Sync(k).encode())
            replies = collect(client, 5.0, until=2) + collect(client, 0.02)  # ENCODERs, TRUE_POSE
            if any(isinstance(m, TruePose) for m in replies):
                with_pose.append(k)
        code, stderr = stopped_with(process, signal.SIGTERM)
    assert with_pose == [0, 5, 10]
    assert code == 0, stderr
    assert "lockstep, host at 1000 Hz" in stderr
