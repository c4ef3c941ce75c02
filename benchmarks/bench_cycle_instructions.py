"""The cost of one lockstep cycle in CPU instructions: a figure that a noisy machine does not move.

    .venv/bin/python benchmarks/bench_cycle_instructions.py [--seconds 20] [--scenario NAME]

Runs the lockstep demo (daemon, emulator and plant in one process, on python-can's virtual bus)
under `valgrind --tool=callgrind` twice: once for `--seconds` of the scenario and once for 0.01 s
(start-up, imports and connect only), and prints the instructions of the difference per cycle.
callgrind counts instructions, not time: the same code and inputs give the same count whatever
else the machine is doing, so two versions of the code can be compared on a shared VM (run
this on each, e.g. in a `git worktree` with PYTHONPATH pointing at it). Needs valgrind
(Debian's package of that name); takes about a minute.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from afsmc_hil.compiled import core_build

RUN = """
import sys
try:
    from afsmc_hil.config.daemon import config_for_scenario
    from afsmc_hil.emulation.harness import run_on_emulator
except ImportError:  # a version from before the package layout
    from afsmc_hil.config import config_for_scenario
    from afsmc_hil.harness import run_on_emulator
config = config_for_scenario(sys.argv[1], bus={"interface": "virtual"},
                             loop={"duration_s": float(sys.argv[2])})
print(run_on_emulator(config).result.timing["cycles"])
"""


def callgrind(
    script: str,
    *args: str,
    options: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
) -> tuple[int, int]:
    """(instructions counted, the integer the script printed last) of `python -c script args`
    under valgrind's callgrind with its `options`."""
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "callgrind.out"
        valgrind = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *options]
        done = subprocess.run(
            [*valgrind, sys.executable, "-c", script, *args],
            capture_output=True,
            text=True,
            check=True,
            env=env,
        )
    collected = re.search(r"Collected : (\d+)", done.stderr)
    if collected is None:
        raise SystemExit(f"valgrind printed no instruction count:\n{done.stderr[-2000:]}")
    return int(collected.group(1)), int(done.stdout.strip().splitlines()[-1])


def instructions(scenario: str, seconds: float) -> tuple[int, int]:
    """(instructions, cycles) of one lockstep run of `seconds` under callgrind."""
    return callgrind(RUN, scenario, str(seconds))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of the run")
    parser.add_argument("--scenario", default="paper-circle", help="a shipped scenario")
    args = parser.parse_args()
    if shutil.which("valgrind") is None:
        print("bench_cycle_instructions: skipped, needs valgrind (apt-get install valgrind)")
        return
    start, _ = instructions(args.scenario, 0.01)
    whole, cycles = instructions(args.scenario, args.seconds)
    per_cycle = (whole - start) / max(1, cycles)
    print(f"scenario {args.scenario}, {args.seconds:g} s, {cycles} cycles in lockstep")
    print(core_build())
    print(f"start-up (0.01 s run): {start / 1e6:.0f} M instructions")
    print(f"whole run: {whole / 1e6:.0f} M instructions")
    print(f"per cycle (daemon, emulator and plant): {per_cycle:,.0f} instructions")


if __name__ == "__main__":
    main()
