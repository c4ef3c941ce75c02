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
from pathlib import Path

import numpy as np

from afsmc_hil.cli_support import EXIT_USAGE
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


def candump_lines(run: RunLog, interface: str = "can0") -> list[str]:
    """Every logged CAN frame, received (R) and sent (T), in log time order; frames of the
    same log time (a lockstep cycle's) in the order they were written, which is the bus's."""
    rows: list[tuple[int, int, int, bytes, str]] = []
    for topic, direction in ((TOPIC_CAN_RX, "R"), (TOPIC_CAN_TX, "T")):
        cols = run.columns(topic)
        if not cols.get("log_time_ns", np.zeros(0)).size:
            continue
        if "id" not in cols or "dlc" not in cols or topic not in run.can_data:
            raise UnreadableLog(
                f"{run.path}: {topic} has no id, dlc and data fields: not the CAN frames "
                "afsmc-hil writes"
            )
        data = run.can_data[topic]
        order = run.file_order.get(topic, np.zeros(data.shape[0], dtype=np.int64))
        for t, place, ident, dlc, payload in zip(
            cols["log_time_ns"].tolist(),
            order.tolist(),
            cols["id"].astype(np.int64).tolist(),
            cols["dlc"].astype(np.int64).tolist(),
            data,
            strict=True,
        ):
            rows.append((t, place, ident, payload[:dlc].tobytes(), direction))
    rows.sort(key=lambda r: (r[0], r[1]))
    return [
        f"({t // 1_000_000_000}.{t % 1_000_000_000 // 1000:06d}) {interface} "
        f"{ident:03X}#{payload.hex().upper()} {direction}"
        for t, _, ident, payload, direction in rows
    ]


def run_command(args: argparse.Namespace) -> int:
    if args.csv is None and args.candump is None:
        print("afsmc-analyze export: give --csv DIR or --candump FILE (or both)", file=sys.stderr)
        return EXIT_USAGE
    topics = ALL_TOPICS if args.csv is not None else (TOPIC_CAN_RX, TOPIC_CAN_TX)
    run = open_run(args.run, topics=topics, exact=True, verify=True, file_order=True)
    if args.csv is not None:
        for path in write_csv(run, args.csv):
            print(f"wrote {path}")
    if args.candump is not None:
        args.candump.write_text("\n".join(candump_lines(run, args.interface)) + "\n")
        print(f"wrote {args.candump}")
    return 0
