"""Time `afsmc-analyze report` on a one-hour 1 kHz run log (goal: <= 30 s).

    .venv/bin/python benchmarks/bench_analyze.py [--minutes 60] [--rate-hz 1000] [--regenerate]

The log is synthetic, written with `afsmc_hil.runlog.RunLogWriter` directly (no daemon, no
emulator): per cycle the four cycle messages (estimate, reference, controller state with the
AFSMC's ten internals, timing), a true pose, the SYNC and TORQUE frames sent and the two
ENCODER frames and TRUE_POSE frame received, all real codec frames with valid CRCs. The robot
follows a 0.15 m circle with a decaying error and noise; lateness and compute time are drawn
from plausible distributions. That is the message mix and the number formats of a real run at
1 kHz, about ten messages per cycle. Writing it takes a while, so it is cached under /tmp (the
file name carries the log format's version) and its generation time is reported apart from the
analysis time.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import random
import subprocess
import sys
import time
from pathlib import Path

from afsmc_hil.core.controllers.sliding_mode import SlidingModeInternals
from afsmc_hil.runlog import CanRecord, CycleRecord, RunLogWriter, TruePoseRecord
from firmware_protocol import Encoder, Sync, Torque, TruePose


def generate(path: Path, minutes: float, rate_hz: float) -> None:
    cycles = round(minutes * 60 * rate_hz)
    period_ns = round(1e9 / rate_hz)
    rng = random.Random(1)
    run_info = {
        "controller": "afsmc",
        "scenario": "paper-circle",
        "rate_hz": repr(rate_hz),
        "clock": "realtime",
        "on_emulator": "true",
        "torque_limit_nm": "0.5",
        "settle_band_m": "0.005",
        "steady_start_s": "10.0",
        "config_source": "<benchmark>",
    }
    tmp = path.with_suffix(".partial")
    writer = RunLogWriter(
        tmp,
        epoch_offset_ns=1_700_000_000_000_000_000,
        run_info=run_info,
        config={"bus": {"left_node_id": 1, "right_node_id": 2}, "control_rate_hz": rate_hz},
        internal_names=SlidingModeInternals._fields,
    )
    radius_m, w_rad_s = 0.15, 0.5
    for k in range(cycles):
        t_s = k / rate_hz
        deadline = k * period_ns
        phase = w_rad_s * t_s
        decay = 0.05 * math.exp(-t_s)
        ref = (radius_m * math.cos(phase), radius_m * math.sin(phase), phase + math.pi / 2)
        noise = 1e-5 * rng.gauss(0.0, 1.0)
        est = (ref[0] + decay + noise, ref[1] - decay + noise, ref[2] + 10 * noise)
        true = (est[0] + 2e-6, est[1] - 2e-6, est[2] + 1e-5)
        tau_r = 0.2 + 0.01 * math.sin(7 * phase) + noise * 100
        tau_l = 0.15 - 0.01 * math.sin(5 * phase) - noise * 100
        internals = tuple(rng.uniform(-1.0, 1.0) for _ in SlidingModeInternals._fields)
        lateness = int(abs(rng.gauss(0.0, 20_000.0)))
        compute = int(rng.lognormvariate(math.log(80_000.0), 0.3))
        wake = deadline + lateness
        writer.write(CanRecord(wake, True, *Sync(k & 0xFF).encode()))
        for node in (1, 2):
            frame = Encoder(node, k & 0x0F, k * 3 * node, 0.5).encode()
            writer.write(CanRecord(wake + 100_000, False, *frame))
        wrapped_rad = math.remainder(true[2], 2 * math.pi)
        pose = TruePose(k & 0x0F, true[0], true[1], wrapped_rad).encode()
        writer.write(CanRecord(wake + 120_000, False, *pose))
        writer.write(CanRecord(wake + compute, True, *Torque(k & 0x0F, tau_l, tau_r).encode()))
        writer.write(TruePoseRecord(deadline, *true))
        writer.write_cycle(
            CycleRecord(
                k,
                t_s,
                deadline,
                lateness,
                compute,
                compute // 3,
                False,
                0,
                *est,
                0.075,
                0.5,
                *ref,
                0.075,
                0.5,
                tau_r,
                tau_l,
                *true,
                internals,
            )
        )
    writer.close({"state": "DONE", "cause": "", "message": "", "timing": "{}"})
    tmp.rename(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--regenerate", action="store_true")
    args = parser.parse_args()
    path = Path(f"/tmp/afsmc-bench-analyze-v2-{args.minutes:g}min-{args.rate_hz:g}hz.mcap")
    print(f"{platform.python_implementation()} {platform.python_version()}, {platform.machine()}")
    if args.regenerate or not path.exists():
        start = time.perf_counter()
        generate(path, args.minutes, args.rate_hz)
        print(f"generated {path} in {time.perf_counter() - start:.1f} s")
    else:
        print(f"using the cached {path}")
    print(f"log: {path.stat().st_size / 1e6:.0f} MB, {args.minutes:g} min at {args.rate_hz:g} Hz")
    out = Path("/tmp/afsmc-bench-analyze-report")
    start = time.perf_counter()
    # The installed console script, as a user runs it: start-up and imports are included.
    tool = Path(sys.executable).parent / "afsmc-analyze"
    done = subprocess.run(
        [str(tool), "report", str(path), "--out", str(out), "--json"],
        check=True,
        capture_output=True,
        text=True,
    )
    elapsed = time.perf_counter() - start
    cycles = json.loads(done.stdout)["timing"]["cycles"]
    print(f"report: {cycles} cycles in {elapsed:.1f} s (goal <= 30 s)")


if __name__ == "__main__":
    main()
