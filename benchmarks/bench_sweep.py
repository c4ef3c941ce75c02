"""Sweep throughput: a 200-run sweep of the paper circle, in one process and in a local pool.

    python benchmarks/bench_sweep.py [--runs 200] [--jobs N]

Each run is a full 20 s lockstep run of the daemon against the emulator (frames over an
in-process pipe). Printed: runs per second in one process and in a pool of N workers (default:
every core), the speed-up and the efficiency (speed-up per core).
"""

from __future__ import annotations

import argparse
import os
import time

from afsmc_hil.sweep.runner import PoolExecutor, SerialExecutor, run_sweep
from afsmc_hil.sweep.spec import parse_sweep_spec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    spec = parse_sweep_spec(
        {
            "base_scenario": "paper-circle",
            "controllers": ["afsmc"],
            "runs": args.runs,
            "seed": 1,
            "vary": [
                {"key": "plant.chassis_mass_kg", "distribution": "uniform", "low": 0.8, "high": 1.4}
            ],
        },
        source="<bench>",
    )
    results = {}
    for name, executor in (
        ("one process", SerialExecutor()),
        (f"pool of {args.jobs}", PoolExecutor(args.jobs)),
    ):
        start = time.perf_counter()
        rows = run_sweep(spec, executor)
        elapsed = time.perf_counter() - start
        failed = sum(bool(r["failed"]) for r in rows)
        results[name] = len(rows) / elapsed
        print(
            f"{name:>12}: {len(rows)} runs in {elapsed:6.1f} s = "
            f"{len(rows) / elapsed:5.2f} runs/s ({failed} failed)"
        )
    serial, pooled = results.values()
    speedup = pooled / serial
    print(
        f"speed-up {speedup:.2f} on {args.jobs} workers, "
        f"efficiency {speedup / args.jobs:.0%} per core"
    )


if __name__ == "__main__":
    main()
