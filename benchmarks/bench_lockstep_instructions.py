"""Instructions per step of the lockstep run without a bus, and the plant's share of them.

    .venv/bin/python benchmarks/bench_lockstep_instructions.py [--scenario NAME]

bench_control.py's lockstep figures counted instead of timed: the plant alone (RK4 at 1 ms, as
there) and the whole run of each controller (`run_scenario` and its metrics: plant, encoders,
odometry, reference, controller and the record), in CPU instructions per control step under
valgrind's callgrind, and the plant's count as a share of each whole run's. Each count is one
run in its own process, taken after a first run of the same (imports, caches and the
interpreter's specialisation are then settled), and callgrind counts only inside the measured
call (`--toggle-collect`: the run is made inside a `functools.reduce`, which nothing else in it
calls). So the same code gives the same count whatever else the machine is doing, and a change
of a few hundred instructions per step shows where the timed shares, a few points apart from
one run to the next on a shared machine, cannot tell. Instructions are not time: the whole
runs' instructions take longer each than the plant's, and bench_control.py's shares are the
lower ones. Needs valgrind (Debian's package of that name); takes about two minutes.
"""

from __future__ import annotations

import argparse
import os
import shutil
from concurrent.futures import ThreadPoolExecutor

from bench_cycle_instructions import callgrind

from afsmc_hil.compiled import core_build
from afsmc_hil.core.controllers import CONTROLLERS

# The child: build the job, run it once to settle, then once more inside functools.reduce.
RUN = """
import functools, sys
from afsmc_hil.config.scenario import load_scenario
from afsmc_hil.emulation.simulation import run_scenario
from sim_device.plant import Plant

scenario = load_scenario(sys.argv[1])
job = sys.argv[2]
period_s = 1.0 / scenario.control_rate_hz
steps = round(scenario.duration_s * scenario.control_rate_hz)

def run():
    if job == "plant":
        plant = Plant(scenario.plant, x_m=0.2, y_m=0.1)
        for _ in range(steps):
            plant.step(period_s, 0.01, 0.012)
    else:
        run_scenario(scenario, job).metrics()

run()
functools.reduce(lambda _a, _b: run(), [0, 0])
print(steps + 1)
"""


def instructions(scenario: str, job: str) -> tuple[int, int]:
    """(instructions of one `job` run, control steps) under callgrind."""
    return callgrind(
        RUN,
        scenario,
        job,
        options=("--collect-atstart=no", "--toggle-collect=functools_reduce"),
        # A fixed hash seed: the same dictionaries in the same order, run after run.
        env={**os.environ, "PYTHONHASHSEED": "0"},
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-circle", help="a shipped scenario")
    args = parser.parse_args()
    if shutil.which("valgrind") is None:
        print("bench_lockstep_instructions: skipped, needs valgrind (apt-get install valgrind)")
        return
    jobs = ["plant", *CONTROLLERS]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        taken = pool.map(lambda job: instructions(args.scenario, job), jobs)
        counts = dict(zip(jobs, taken, strict=True))
    plant, steps = counts["plant"]
    plant_per_step = plant / (steps - 1)  # the plant alone holds no torque after the last step
    print(f"scenario {args.scenario}, {steps} control steps, instructions per step (callgrind);")
    print(f"{core_build()}, the plant interpreted:")
    print(f"  {'plant alone (RK4, 1 ms)':<24} {plant_per_step:9,.0f}")
    for job in jobs[1:]:
        whole, _ = counts[job]
        per_step = whole / steps
        rest = per_step - plant_per_step
        print(
            f"  {'whole run, ' + job:<24} {per_step:9,.0f}  not the plant {rest:7,.0f}"
            f"  plant's share {plant / whole:6.1%}"
        )


if __name__ == "__main__":
    main()
