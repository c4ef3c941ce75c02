"""`afsmc-hil demo`: run a scenario in lockstep and print its figures of merit.

    afsmc-hil demo [--scenario NAME_OR_PATH] [--controller afsmc|smc|kanayama] [--json] [--compare]

The scenario is a shipped name (`paper-circle`, the default) or the path of a TOML file;
`--controller` overrides the scenario's `controller.type`. `--json` prints one JSON object
`{"scenario", "controller", "metrics"}`; with `--compare`, all controllers run and the text
output is one table with a column per controller (with `--json`, one object per line).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from afsmc_hil.controllers import CONTROLLERS
from afsmc_hil.metrics import TrackingMetrics
from afsmc_hil.scenario import Scenario, load_scenario
from afsmc_hil.simulation import run_scenario

DEFAULT_SCENARIO = "paper-circle"

# (metrics field, label, unit shown, scale from SI to the unit shown)
_ROWS: tuple[tuple[str, str, str, float], ...] = (
    ("settle_time_s", "settling time", "s", 1.0),
    ("iae_m_s", "IAE", "mm s", 1e3),
    ("rmse_m", "RMSE", "mm", 1e3),
    ("steady_rmse_m", "steady RMSE", "mm", 1e3),
    ("steady_max_error_m", "steady max error", "mm", 1e3),
    ("steady_max_heading_error_rad", "steady max heading error", "mrad", 1e3),
    ("torque_tv_per_s", "torque variation (chattering)", "N m/s", 1.0),
    ("effort_n2m2s", "effort", "N^2 m^2 s", 1.0),
    ("peak_torque_nm", "peak torque", "N m", 1.0),
    ("saturation_fraction", "samples at the torque limit", "%", 100.0),
)


def add_parser(commands: Any) -> None:
    """Add the `demo` subcommand to the subparsers `commands`."""
    parser: argparse.ArgumentParser = commands.add_parser(
        "demo",
        help="run a scenario in lockstep against the emulated robot and print its metrics",
        description="Run a scenario in lockstep (controller and emulated robot in one process, "
        "through encoder counts and odometry) and print its figures of merit, taken on the "
        "true pose.",
    )
    parser.add_argument(
        "--scenario",
        default=DEFAULT_SCENARIO,
        metavar="NAME_OR_PATH",
        help=f"a shipped scenario name or a .toml file (default: {DEFAULT_SCENARIO})",
    )
    parser.add_argument(
        "--controller",
        choices=tuple(CONTROLLERS),
        help="the controller to run (default: the scenario's controller.type, afsmc)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    parser.add_argument(
        "--compare", action="store_true", help="run every controller and show them side by side"
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the full traceback when the command fails",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """The `demo` command: 0 on success; errors propagate as AfsmcHilError."""
    scenario = load_scenario(args.scenario)
    names = list(CONTROLLERS) if args.compare else [args.controller or scenario.controller.type]
    results = {name: run_scenario(scenario, name).metrics() for name in names}
    if args.json:
        for name, metrics in results.items():
            print(json.dumps(json_record(scenario, name, metrics)))
    else:
        print(format_table(scenario, results))
    return 0


def json_record(scenario: Scenario, controller: str, metrics: TrackingMetrics) -> dict[str, Any]:
    """The JSON object the demo prints for one run."""
    return {"scenario": scenario.name, "controller": controller, "metrics": metrics.as_dict()}


def format_table(scenario: Scenario, results: dict[str, TrackingMetrics]) -> str:
    """A plain-text table: one row per figure of merit, one column per controller."""
    header = (
        f"scenario {scenario.name}: {scenario.description}\n"
        f"{scenario.duration_s:g} s at {scenario.control_rate_hz:g} Hz with encoder odometry; "
        "metrics on the true pose\n"
        f"(settling band {scenario.metrics.settle_band_m * 1e3:g} mm, "
        f"steady window from t = {scenario.metrics.steady_start_s:g} s)"
    )
    labels = [f"{label} [{unit}]" for _, label, unit, _ in _ROWS]
    width = max(len(text) for text in labels)
    columns = list(results)
    cell = max(10, *(len(name) for name in columns))
    lines = [header, "", " " * width + "".join(f"  {name:>{cell}}" for name in columns)]
    for (key, _, _, scale), text in zip(_ROWS, labels, strict=True):
        values = [getattr(results[name], key) for name in columns]
        lines.append(f"{text:<{width}}" + "".join(f"  {_cell(v, scale):>{cell}}" for v in values))
    return "\n".join(lines)


def _cell(value: float | None, scale: float) -> str:
    if value is None:
        return "never"
    if math.isnan(value):
        return "n/a"
    return f"{value * scale:.4g}"
