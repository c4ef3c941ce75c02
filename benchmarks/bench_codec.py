"""Encode + decode time per frame of ENCODER and TORQUE: this project's codec against cantools.

Both sides do the same work on the same frames: encode the signals, compute the E2E Profile 2
CRC, decode, and check the CRC. Times are per frame: the best of several rounds (the code's own
cost; a slower round is the machine doing something else) and, in brackets, their median (what a
busy machine gives). The codec's and cantools' rounds alternate, so that both see the same
minutes of a machine whose speed changes. Prints figures; asserts nothing. Goal: at most 2 us
per frame and at least 10 times faster than cantools, on the best rounds.

    .venv/bin/python benchmarks/bench_codec.py [--rounds 25]
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import statistics
import time
from collections.abc import Callable
from typing import Any

import cantools
from cantools.autosar.end_to_end import apply_profile2_crc, check_profile2_crc

from firmware_protocol import Encoder, EncoderStatus, Torque, decode
from firmware_protocol.e2e import data_id
from firmware_protocol.files import DBC_PATH

FRAMES = 2000
ROUNDS = 25
GOAL_US = 2.0
GOAL_RATIO = 10.0


def _encoders(rng: random.Random) -> list[Encoder]:
    return [
        Encoder(
            rng.choice((1, 2)),
            index % 16,
            rng.randrange(-(2**31), 2**31),
            rng.randrange(-32768, 32768) * 0.001,
            EncoderStatus(rng.randrange(16)),
        )
        for index in range(FRAMES)
    ]


def _torques(rng: random.Random) -> list[Torque]:
    return [
        Torque(
            index % 16, rng.randrange(-32768, 32768) * 0.001, rng.randrange(-32768, 32768) * 0.001
        )
        for index in range(FRAMES)
    ]


def _per_frame_us(run: Callable[[], None], rounds: int) -> tuple[float, float]:
    """The best and the median time per frame over `rounds` runs of `run`, in microseconds."""
    return _interleaved_per_frame_us([run], rounds)[0]


def _interleaved_per_frame_us(
    runs: list[Callable[[], None]], rounds: int
) -> list[tuple[float, float]]:
    """`_per_frame_us` of each of `runs`, their rounds taken in turn: one round of each, then
    the next. A machine whose speed changes from minute to minute then gives each the same
    minutes, and a ratio of two of them compares like with like."""
    times: list[list[float]] = [[] for _ in runs]
    for _ in range(rounds):
        for run, samples in zip(runs, times, strict=True):
            start = time.perf_counter()
            run()
            samples.append((time.perf_counter() - start) / FRAMES * 1e6)
    return [(min(samples), statistics.median(samples)) for samples in times]


def _codec_run(messages: list[Encoder] | list[Torque]) -> Callable[[], None]:
    def run() -> None:
        for message in messages:
            decode(message.encode())

    return run


def _codec_encode_run(messages: list[Encoder] | list[Torque]) -> Callable[[], None]:
    def run() -> None:
        for message in messages:
            message.encode()

    return run


def _codec_decode_run(messages: list[Encoder] | list[Torque]) -> Callable[[], None]:
    frames = [message.encode() for message in messages]

    def run() -> None:
        for frame in frames:
            decode(frame)

    return run


def _noop_call_ns() -> float:
    """The cost of one no-op Python call here, to compare this machine with another."""

    def noop() -> None:
        pass

    def run() -> None:
        for _ in range(FRAMES):
            noop()

    return _per_frame_us(run, ROUNDS)[0] * 1000


def _cantools_run(db: Any, messages: list[Encoder] | list[Torque]) -> Callable[[], None]:
    cases = []
    for message in messages:
        frame = message.encode()
        dbc_message = db.get_message_by_frame_id(0x041 if isinstance(message, Encoder) else 0x002)
        signals = {"crc": 0, **message.signals()}
        cases.append((dbc_message, signals, data_id(frame.arbitration_id, message.counter)))

    def run() -> None:
        for dbc_message, signals, ident in cases:
            data = apply_profile2_crc(dbc_message.encode(signals), ident)
            if data is None or not check_profile2_crc(bytes(data), ident):
                raise AssertionError("cantools rejected its own CRC")
            dbc_message.decode(data, decode_choices=False)

    return run


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _cpu_ticks() -> tuple[int, int] | None:
    """(stolen, total) CPU ticks of the whole machine so far, from /proc/stat; None elsewhere."""
    try:
        with open("/proc/stat", encoding="utf-8") as stat:
            fields = [int(field) for field in stat.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    return fields[7], sum(fields)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=ROUNDS, help=f"rounds (default {ROUNDS})")
    args = parser.parse_args()
    rounds = max(1, args.rounds)
    rng = random.Random(1)
    db = cantools.database.load_file(str(DBC_PATH))
    print(
        f"machine: {_cpu_model()}, {os.cpu_count()} CPUs, {platform.python_implementation()} "
        f"{platform.python_version()}, cantools {cantools.__version__}"
    )
    print(f"calibration: a loop step calling a no-op function takes {_noop_call_ns():.0f} ns here")
    print(
        f"{FRAMES} frames, best (median) of {rounds} rounds; encode + E2E CRC + decode + CRC check"
    )
    print("message     codec us  (median)  encode  decode  cantools us  (median)   ratio")
    ticks_before = _cpu_ticks()
    met = True
    for name, messages in (("ENCODER", _encoders(rng)), ("TORQUE", _torques(rng))):
        for message in messages:  # the two sides must agree on every frame before timing
            assert decode(message.encode()) == message
        (codec_us, codec_median_us), (cantools_us, cantools_median_us) = _interleaved_per_frame_us(
            [_codec_run(messages), _cantools_run(db, messages)], rounds
        )
        (encode_us, _), (decode_us, _) = _interleaved_per_frame_us(
            [_codec_encode_run(messages), _codec_decode_run(messages)], rounds
        )
        ratio = cantools_us / codec_us
        met = met and codec_us <= GOAL_US and ratio >= GOAL_RATIO
        print(
            f"{name:<10}{codec_us:>10.2f}{codec_median_us:>10.2f}{encode_us:>8.2f}"
            f"{decode_us:>8.2f}{cantools_us:>13.2f}{cantools_median_us:>10.2f}{ratio:>7.1f}x"
        )
    ticks_after = _cpu_ticks()
    if ticks_before is not None and ticks_after is not None:
        stolen = ticks_after[0] - ticks_before[0]
        total = ticks_after[1] - ticks_before[1]
        print(
            f"CPU time the hypervisor took from this machine during the timing: "
            f"{100 * stolen / max(total, 1):.0f} % (/proc/stat steal)"
        )
    print(
        f"goal (<= {GOAL_US} us per frame, >= {GOAL_RATIO:.0f}x cantools, best rounds): "
        f"{'met' if met else 'NOT met'}"
    )


if __name__ == "__main__":
    main()
