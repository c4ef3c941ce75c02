"""Speed of the control core: microseconds per control step, and lockstep runs per wall second.

    .venv/bin/python benchmarks/bench_control.py [--repeat N]

Prints, for the paper-circle scenario at 200 Hz:
- the time of one controller step (odometry update + controller), per controller, replayed over
  the encoder readings and reference samples of a recorded 20 s run (goal: <= 20 us for AFSMC);
- the simulated seconds per wall second of the whole 20 s lockstep run (goal: >= 200), and of
  the plant alone (RK4 at 1 ms), with each whole run's speed as a share of the plant's (goal:
  at least half): the plant and the whole runs are taken in turn, round by round, so that the
  share holds on a machine whose speed changes by the minute.
Each figure is the best of `--repeat` runs: the least disturbed by other load on the machine.
Even so the shares move by a few points from one run to the next on a shared machine;
bench_lockstep_instructions.py counts the same runs' instructions, a figure that load does not
move, to tell a change of a few per cent of the control step.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import timeit
from collections.abc import Callable

from afsmc_hil.compiled import core_build
from afsmc_hil.config.scenario import Scenario, load_scenario
from afsmc_hil.core.controllers import CONTROLLERS, make_controller
from afsmc_hil.core.odometry import Odometry
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.emulation.simulation import run_scenario
from sim_device.plant import Plant
from sim_device.sensors import EncoderReading

SCENARIO = "paper-circle"


def recorded_inputs(scenario: Scenario) -> list[tuple[EncoderReading, ReferenceSample]]:
    """The readings and reference samples of one closed-loop run, to replay without the plant."""
    controller = make_controller(
        scenario.robot, scenario.controller, "afsmc", period_s=1.0 / scenario.control_rate_hz
    )
    start = scenario.initial_pose
    plant = Plant(scenario.plant, x_m=start.x_m, y_m=start.y_m, theta_rad=start.theta_rad)
    odometry = Odometry(scenario.robot, start.x_m, start.y_m, start.theta_rad)
    period_s = 1.0 / scenario.control_rate_hz
    inputs = []
    for k in range(round(scenario.duration_s * scenario.control_rate_hz) + 1):
        reading = plant.read_encoders()
        reference = scenario.reference.sample(k * period_s)
        inputs.append((reading, reference))
        out = controller.step(odometry.update(*reading[:2], period_s, *reading[2:]), reference)
        plant.step(period_s, out.tau_right_nm, out.tau_left_nm)
    return inputs


def best_of(repeat: int, run: Callable[[], None]) -> tuple[float, float]:
    """(best, median) wall time of `run` in seconds."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="runs per figure (default 7)")
    args = parser.parse_args()
    scenario = load_scenario(SCENARIO)
    period_s = 1.0 / scenario.control_rate_hz
    inputs = recorded_inputs(scenario)
    steps = len(inputs)
    print(
        f"{platform.python_implementation()} {platform.python_version()}, {SCENARIO}, "
        f"{scenario.control_rate_hz:g} Hz, {steps} steps, best (median) of {args.repeat}"
    )
    # A yardstick of the machine, to compare figures taken on different machines.
    yardstick_s = min(timeit.repeat("sum(range(1000))", number=1000, repeat=7)) / 1000
    print(f"yardstick: sum(range(1000)) takes {yardstick_s * 1e6:.1f} us; {core_build()}")

    def replay(name: str | None) -> Callable[[], None]:
        def run() -> None:
            odometry = Odometry(scenario.robot, 0.2, 0.1, 0.0)
            controller = make_controller(
                scenario.robot,
                scenario.controller,
                name or "afsmc",
                period_s=1.0 / scenario.control_rate_hz,
            )
            update, step = odometry.update, controller.step
            for reading, reference in inputs:
                state = update(reading[0], reading[1], period_s, reading[2], reading[3])
                if name is not None:
                    step(state, reference)

        return run

    print("\ncontrol step (odometry + controller), microseconds per step:")
    for label, name in [("odometry alone", None), *((n, n) for n in CONTROLLERS)]:
        best, median = best_of(args.repeat, replay(name))
        shown = label if name is None else f"odometry + {label}"
        print(f"  {shown:<22} {best / steps * 1e6:6.2f}  ({median / steps * 1e6:.2f})")

    def plant_only() -> None:
        plant = Plant(scenario.plant, x_m=0.2, y_m=0.1)
        for _ in range(steps - 1):
            plant.step(period_s, 0.01, 0.012)

    def whole_run(controller: str) -> Callable[[], None]:
        def run() -> None:
            run_scenario(scenario, controller).metrics()

        return run

    # Taken in turn, round by round: a machine whose speed changes from one minute to the next
    # slows the plant and the whole runs alike, and their ratio holds.
    runs = {"plant alone (RK4, 1 ms)": plant_only}
    runs.update({f"whole run, {name}": whole_run(name) for name in CONTROLLERS})
    times: dict[str, list[float]] = {label: [] for label in runs}
    for _ in range(args.repeat):
        for label, run in runs.items():
            start = time.perf_counter()
            run()
            times[label].append(time.perf_counter() - start)
    plant_best = min(times["plant alone (RK4, 1 ms)"])
    print(
        f"\nlockstep {scenario.duration_s:g} s run, simulated seconds per wall second, and the"
        " speed against the plant alone's (best rounds):"
    )
    for label, taken in times.items():
        best, median = min(taken), statistics.median(taken)
        print(
            f"  {label:<30} {scenario.duration_s / best:7.0f}x"
            f"  ({scenario.duration_s / median:.0f}x)  {plant_best / best:6.1%}"
        )


if __name__ == "__main__":
    main()
