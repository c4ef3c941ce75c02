"""`afsmc-analyze export`: one CSV per channel, or the raw CAN frames as a candump log.

CSV values are read with Python's own float parser, so they are exactly the logged numbers
(written with `repr`). The candump log has the lines of `candump -l -x`, `(sec.usec) can0
ID#DATA R` for a frame the daemon received and `... T` for one it sent, which canplayer,
python-can's `can.LogReader` and `cantools decode` read.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Collection, Iterator
from pathlib import Path

import numpy as np

from afsmc_hil.cli.support import EXIT_USAGE
from afsmc_hil.runlog import TOPIC_CAN_RX, TOPIC_CAN_TX, TOPIC_LOG

from .errors import UnreadableLog
from .loading import open_run
from .run_log import ALL_TOPICS, RunLog


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("export", help="CSV per channel, or the CAN frames for candump")
    p.add_argument("run", type=Path, help="run log (.mcap)")
    p.add_argument("--csv", type=Path, metavar="DIR", help="write one CSV per channel to DIR")
    p.add_argument("--candump", type=Path, metavar="FILE", help="write the CAN frames to FILE")
    p.add_argument("--interface", default="can0", help="interface name in the candump log")
    p.set_defaults(command=run_command)


def csv_name(topic: str) -> str:
    return topic.strip("/").replace("/", "_") + ".csv"


def _cell(value: float, integer: bool) -> str:
    if np.isnan(value):
        return ""
    return str(int(value)) if integer else repr(float(value))


def write_csv(run: RunLog, directory: Path) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for topic, cols in run.topics.items():
        path = directory / csv_name(topic)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            if topic == TOPIC_LOG:
                w.writerow(["log_time_ns", "level", "name", "message"])
                for line in run.log_lines:
                    w.writerow([line.t_ns, line.level, line.name, line.message])
            else:
                names = ["log_time_ns", *run.field_names.get(topic, [])]
                names = [n for n in names if n in cols]
                has_data = topic in run.can_data
                w.writerow(names + (["data"] if has_data else []))
                integer = [cols[n].dtype.kind == "i" or n in _INTEGER for n in names]
                for i in range(cols["log_time_ns"].size):
                    row = [_cell(cols[n][i], integer[j]) for j, n in enumerate(names)]
                    if has_data:
                        row.append(run.can_data[topic][i, : int(cols["dlc"][i])].tobytes().hex())
                    w.writerow(row)
        written.append(path)
    return written


_INTEGER = {
    "timestamp.sec",
    "timestamp.nsec",
    "cycle",
    "deadline_ns",
    "id",
    "dlc",
    "encoder_missed",
    "overrun",
}


# Lines are formatted and written this many at a time: an hour at 1 kHz is 18 million frames,
# which as Python strings would take gigabytes.
_CANDUMP_BATCH = 65536


def candump_lines(run: RunLog, interface: str = "can0") -> Iterator[str]:
    """Every logged CAN frame, received (R) and sent (T), in log time order; frames of the
    same log time (a lockstep cycle's) in the order they were written, which is the bus's."""
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]] = []
    for topic, sent in ((TOPIC_CAN_RX, False), (TOPIC_CAN_TX, True)):
        cols = run.columns(topic)
        if not cols.get("log_time_ns", np.zeros(0)).size:
            continue
        if "id" not in cols or "dlc" not in cols or topic not in run.can_data:
            raise UnreadableLog(
                f"{run.path}: {topic} has no id, dlc and data fields: not the CAN frames "
                "afsmc-hil writes"
            )
        times = cols["log_time_ns"]
        order = run.file_order.get(topic, np.zeros(times.size, dtype=np.int64))
        parts.append((times, order, cols["id"], cols["dlc"], run.can_data[topic], sent))
    if not parts:
        return
    times = np.concatenate([p[0] for p in parts])
    order = np.concatenate([p[1] for p in parts])
    idents = np.concatenate([p[2] for p in parts]).astype(np.int64)
    # Each payload is 8 bytes, zero-padded: a length past 8 is read as 8, not into the next.
    dlcs = np.minimum(np.concatenate([p[3] for p in parts]).astype(np.int64), 8)
    data = np.concatenate([p[4] for p in parts])
    directions = np.concatenate([np.full(p[0].size, "T" if p[5] else "R") for p in parts])
    del parts
    sequence = np.lexsort((order, times))
    for first in range(0, sequence.size, _CANDUMP_BATCH):
        rows = sequence[first : first + _CANDUMP_BATCH]
        payloads = data[rows].tobytes()
        for i, (t, ident, dlc, direction) in enumerate(
            zip(
                times[rows].tolist(),
                idents[rows].tolist(),
                dlcs[rows].tolist(),
                directions[rows].tolist(),
                strict=True,
            )
        ):
            payload = payloads[8 * i : 8 * i + dlc]
            yield (
                f"({t // 1_000_000_000}.{t % 1_000_000_000 // 1000:06d}) {interface} "
                f"{ident:03X}#{payload.hex().upper()} {direction}"
            )


def run_command(args: argparse.Namespace) -> int:
    if args.csv is None and args.candump is None:
        print("afsmc-analyze export: give --csv DIR or --candump FILE (or both)", file=sys.stderr)
        return EXIT_USAGE
    # The dump alone needs no more of each frame than its id, length and payload.
    topics = ALL_TOPICS if args.csv is not None else (TOPIC_CAN_RX, TOPIC_CAN_TX)
    wanted: dict[str, Collection[str]] | None = (
        None if args.csv is not None else {topic: ("id", "dlc") for topic in topics}
    )
    run = open_run(
        args.run,
        topics=topics,
        wanted=wanted,
        exact=True,
        verify=True,
        file_order=True,
        salvage=args.salvage,
    )
    if args.csv is not None:
        for path in write_csv(run, args.csv):
            print(f"wrote {path}")
    if args.candump is not None:
        with args.candump.open("w") as f:
            f.writelines(line + "\n" for line in candump_lines(run, args.interface))
        print(f"wrote {args.candump}")
    return 0
