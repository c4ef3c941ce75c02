"""Each fault-injection knob does what the `[faults]` schema says, reproducibly in lockstep."""

from __future__ import annotations

import time
import uuid
from pathlib import Path

import pytest

from afsmc_hil.config.emulation import Faults, NoiseParams
from afsmc_hil.config.scenario import load_scenario
from afsmc_hil.errors import ConfigError, ScenarioError
from afsmc_hil.transport import open_transport
from firmware_protocol import (
    TRUE_POSE_ID,
    Command,
    CommandCode,
    CrcError,
    DriverState,
    Encoder,
    Frame,
    ParamResponse,
    Sync,
    Torque,
    TruePose,
    decode,
    encoder_checker,
    read_request,
)
from sim_device.emulator import EmulatorConfig, RobotEmulator
from tests.helpers.emulator_rig import (
    LEFT,
    RIGHT,
    config,
    encoders,
    heartbeats,
    lockstep_host,
    only,
    scenario,
)


def _frames_of_a_run(emulator_config: EmulatorConfig, cycles: int = 100) -> list[Frame]:
    """Every frame the emulator sends in a run of enable + `cycles` cycles with torque."""
    with lockstep_host(emulator_config) as host:
        host.send(Command(0, CommandCode.ENABLE))
        sent = host.frames()
        for k in range(cycles):
            host.send(Sync(k))
            sent += host.frames()
            host.send(Torque(k & 0xF, 0.1 + 0.001 * k, 0.1))
    return sent


def test_at_drop_probability_one_the_drivers_are_silent_and_deaf_but_time_goes_on() -> None:
    with lockstep_host(config(faults=Faults(drop_probability=1.0))) as host:
        boot = host.last  # before the first SYNC, in lockstep: no frame faults yet
        replies = host.cycles(5)
        counters = host.emulator.counters
        assert host.emulator.time_s == pytest.approx(0.020)
    assert len(heartbeats(boot)) == 4
    assert {type(m) for m in replies} == {TruePose}  # the emulator's own frame is never lost
    assert counters.rx_dropped == 5
    assert counters.tx_dropped == 0  # the drivers heard no SYNC


def test_frames_are_dropped_at_the_given_probability_and_the_same_ones_for_the_same_seed() -> None:
    lossy = config(faults=Faults(drop_probability=0.3))
    clean = _frames_of_a_run(config())
    first = _frames_of_a_run(lossy)
    assert first == _frames_of_a_run(lossy)
    other_seed = _frames_of_a_run(config(scenario(seed=1), faults=Faults(drop_probability=0.3)))
    assert other_seed != first
    encoder_frames = [f for f in first if 0x041 <= f.arbitration_id <= 0x042]
    # TX and RX losses combine: an ENCODER needs its SYNC heard and itself sent.
    assert 0.3 < len(encoder_frames) / 200 < 0.7
    assert len([f for f in clean if 0x041 <= f.arbitration_id <= 0x042]) == 200


def test_corrupted_frames_fail_their_e2e_check_and_true_pose_is_spared() -> None:
    checkers = {node_id: encoder_checker(node_id) for node_id in (LEFT, RIGHT)}
    poses = []
    with lockstep_host(config(faults=Faults(corrupt_probability=1.0))) as host:
        host.command(0, CommandCode.ENABLE)
        for k in range(20):
            host.send(Sync(k))
            for frame in host.frames():
                if frame.arbitration_id in (0x041, 0x042):
                    with pytest.raises(CrcError):
                        checkers[frame.arbitration_id & 0x1F].accept(frame, k & 0xF)
                elif frame.arbitration_id == TRUE_POSE_ID:
                    poses.append(decode(frame))
            host.send(Torque(k & 0xF, 0.1, 0.1))
        e2e = host.emulator.drivers[LEFT].torque_e2e
        counters = host.emulator.counters
    assert checkers[LEFT].counts.crc == checkers[RIGHT].counts.crc == 20
    assert len(poses) == 20
    assert (e2e.accepted, e2e.crc + e2e.unexpected) == (0, 19)
    assert counters.rx_corrupted == 20 + 19  # SYNCs, TORQUEs; the COMMAND came before SYNC 0
    assert counters.tx_corrupted >= 40


@pytest.mark.parametrize(("latency_s", "late_cycles"), [(0.005, 1), (0.002, 1), (0.012, 3)])
def test_in_lockstep_latency_holds_replies_back_whole_cycles(
    latency_s: float, late_cycles: int
) -> None:
    with lockstep_host(config(faults=Faults(latency_s=latency_s))) as host:
        exchanges = [encoders(host.sync()) for _ in range(10)]
    for k, replies in enumerate(exchanges):
        if k < late_cycles:
            assert replies == {}
        else:
            assert {e.counter for e in replies.values()} == {(k - late_cycles) & 0xF}


@pytest.mark.wallclock
def test_in_real_time_latency_delays_every_reply() -> None:
    channel = f"sim-{uuid.uuid4()}"
    host = open_transport("virtual", channel)
    device = open_transport("virtual", channel)
    emulator = RobotEmulator(device, config(faults=Faults(latency_s=0.05)), lockstep=False)
    try:
        with emulator:
            time.sleep(0.1)  # the boot heartbeats, delayed too
            while host.recv(0.0) is not None:
                pass
            host.send(Sync(3).encode())
            sent_s = time.monotonic()
            frame = host.recv(1.0)
            while frame is not None and not isinstance(decode(frame), Encoder):
                frame = host.recv(1.0)
            delay_s = time.monotonic() - sent_s
    finally:
        host.close()
        device.close()
    assert frame is not None
    assert 0.05 <= delay_s < 0.5


def test_a_stuck_encoder_freezes_its_count_and_reports_no_speed() -> None:
    stuck = config(faults=Faults(stuck_encoder_node_id=LEFT, stuck_encoder_at_s=0.05))
    with lockstep_host(stuck) as host:
        host.enable()  # SYNC 0
        cycles = [encoders(host.sync((0.1, 0.1))) for _ in range(19)]  # SYNC 1 to 19
        driver = host.emulator.drivers[LEFT]
    before, after = cycles[8], cycles[9:]  # SYNC 9 at 45 ms, SYNC 10 at 50 ms on
    assert {c[LEFT].position_counts for c in after} == {before[LEFT].position_counts}
    assert {c[LEFT].speed_rad_s for c in after} == {0.0}
    assert after[-1][RIGHT].position_counts > after[0][RIGHT].position_counts
    assert driver.state is DriverState.ENABLED  # nothing tells the driver


def test_a_driver_reset_restarts_it_at_the_given_time() -> None:
    reset = config(faults=Faults(reset_node_id=RIGHT, reset_at_s=0.1))
    with lockstep_host(reset) as host:
        host.write_ok(RIGHT, "torque_limit_nm", 0.2)  # not saved: lost in the reset
        host.enable()
        host.cycles(19, (0.1, 0.1))  # up to SYNC 19, at 95 ms
        at_reset = host.sync()  # SYNC 20 at 100 ms
        assert host.read(RIGHT, "torque_limit_nm").value == 5.0
        driver = host.emulator.drivers[RIGHT]
    assert [h.state for h in heartbeats(at_reset, RIGHT)] == [DriverState.BOOT, DriverState.IDLE]
    assert encoders(at_reset)[RIGHT].position_counts == 0
    assert encoders(at_reset)[LEFT].enabled
    assert driver.counters.boots == 2


def test_heartbeats_stop_at_the_given_time_and_the_driver_works_on() -> None:
    silent = config(faults=Faults(heartbeat_stop_node_id=LEFT, heartbeat_stop_at_s=0.1))
    with lockstep_host(silent) as host:
        received = host.cycles(61)  # 0 .. 300 ms
        received += host.command(0, CommandCode.ENABLE)
        received += host.sync()
        suppressed = host.emulator.counters.heartbeats_suppressed
    assert heartbeats(received, LEFT) == []
    assert len(heartbeats(received, RIGHT)) == 4  # 100, 200 and 300 ms, and after ENABLE
    assert encoders(received[-3:])[LEFT].enabled
    assert suppressed == 4


def test_a_mute_driver_never_answers_but_its_heartbeats_still_come() -> None:
    with lockstep_host(config(faults=Faults(mute_node_id=RIGHT))) as host:
        replies = host.cycles(21)
        host.send(read_request(RIGHT, "node_id"))
        host.send(read_request(LEFT, "node_id"))
        answers = host.messages()
    assert set(encoders(replies)) == {LEFT}
    assert len(heartbeats(replies, RIGHT)) == 1
    assert [r.node_id for r in only(ParamResponse, answers)] == [LEFT]


def test_a_scenario_file_sets_the_faults(tmp_path: Path) -> None:
    path = tmp_path / "lossy.toml"
    path.write_text(
        "control_rate_hz = 500.0\nseed = 3\n\n[faults]\ndrop_probability = 0.25\n"
        "mute_node_id = 2\nreset_node_id = 1\nreset_at_s = 1.5\n",
        encoding="utf-8",
    )
    emulator_config = EmulatorConfig.from_scenario(load_scenario(str(path)))
    assert emulator_config.faults == Faults(
        drop_probability=0.25, mute_node_id=2, reset_node_id=1, reset_at_s=1.5
    )
    assert (emulator_config.seed, emulator_config.control_period_s) == (3, 0.002)
    assert emulator_config.true_pose_every == 3
    path.write_text("[faults]\ndrop_probability = 1.5\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"lossy.toml: key 'faults.drop_probability'"):
        load_scenario(str(path))


def test_a_fault_on_a_node_id_that_is_no_driver_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"faults.mute_node_id: node 9 is neither"):
        config(faults=Faults(mute_node_id=9))


def test_a_lockstep_run_with_noise_and_faults_is_reproducible() -> None:
    noisy = scenario(seed=11, noise=NoiseParams(encoder_counts=2.0, wheel_speed_rad_s=0.02))
    knobs = Faults(drop_probability=0.1, corrupt_probability=0.1, latency_s=0.004)
    assert _frames_of_a_run(config(noisy, faults=knobs)) == _frames_of_a_run(
        config(noisy, faults=knobs)
    )
