"""`afsmc-hil run --config FILE`: the control daemon, as systemd starts it on the robot.

The configuration is read and checked completely before the bus is opened, and so is the log
directory (created if need be): a bad file (one that names no scenario needs the robot,
controller and reference tables) or an unusable directory exits 2 having touched nothing. A
config or scenario file that every user can change is a warning, and as a systemd service, where
no one reads it, an error (exit 2).
SIGTERM, SIGINT and SIGHUP (a terminal that went away) start the safe stop (zero torque,
drivers disabled, log closed) and the exit code is 0; a FAULT exits 1 so that systemd's
Restart=on-failure acts. A run log that could not be finished (the log disk full, its writer
killed) is an error line, and the run still ends with its own summary line, `--json` record and
exit code: a run that stopped in order is not restarted for its log. Under `nohup`, which starts
the daemon with SIGHUP ignored, the run outlives the terminal.
State changes go to stderr, one line each (the journal, each line with its syslog priority:
`cli.reporting`), and to the run log; `-q` leaves the warnings and errors, `-v` adds debug lines.
The bus settings the file does not set come from python-can's own configuration, else the
defaults (`config.can_settings`): a line says where each came from when python-can's
configuration set any (with `-v` always). The last line's
compute p99 is wall-clock time, or with `--lockstep` the loop thread's own CPU time.

`--live` serves the run log's channels over the Foxglove WebSocket protocol on 127.0.0.1,
`--live-port` (default 8765), from the log's writer process: the loop hands it nothing more.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path
from typing import Any

from afsmc_hil.cli.reporting import Level, Reporter
from afsmc_hil.cli.stop_signals import stop_signals
from afsmc_hil.cli.support import add_debug_flag, usable_log_directory
from afsmc_hil.config.can_settings import daemon_bus
from afsmc_hil.config.daemon import DaemonConfig, check_describes_a_robot, load_config
from afsmc_hil.config.file_modes import open_to_everyone, under_service_manager
from afsmc_hil.config.scenario import scenario_file
from afsmc_hil.core.controllers import make_controller
from afsmc_hil.core.metrics import TrackingMetrics
from afsmc_hil.daemon.clock import Clock, LockstepClock, MonotonicClock
from afsmc_hil.daemon.loop import ControlDaemon, RunResult, metrics_from_trace
from afsmc_hil.daemon.sd_notify import Notifier
from afsmc_hil.errors import ConfigError
from afsmc_hil.runlog import DEFAULT_LIVE_PORT
from afsmc_hil.runlog.files import (
    compute_time_kind,
    open_run_log,
    run_log_path,
    summary_metadata,
)
from afsmc_hil.runlog.sink import LogSink, LogSinkError
from afsmc_hil.transport import open_transport

PROG = "afsmc-hil run"


def add_parser(commands: Any) -> None:
    parser: argparse.ArgumentParser = commands.add_parser(
        "run",
        description="Connect to both motor drivers, track the configured reference at a "
        "fixed rate and log the run to one MCAP file, until the duration ends or SIGTERM.",
    )
    parser.add_argument("--config", required=True, type=Path, metavar="FILE", help="TOML config")
    parser.add_argument(
        "--log-dir",
        type=Path,
        metavar="DIR",
        help="where the MCAP goes (default: $AFSMC_LOG_DIR, else the config's log.directory)",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="at the end print one JSON object: state, cause, message, timing, metrics, log",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="simulated time: each cycle waits for the replies (against `afsmc-sim --lockstep`)",
    )
    add_live_options(parser)
    add_debug_flag(parser)
    parser.set_defaults(handler=run)


def add_live_options(parser: argparse.ArgumentParser) -> None:
    """`--live` and `--live-port`, as `run` and `demo` have them."""
    parser.add_argument(
        "--live",
        action="store_true",
        help="serve the run log's channels live over the Foxglove WebSocket protocol, on "
        "127.0.0.1 only (docs/analysis.md)",
    )
    parser.add_argument(
        "--live-port",
        type=int,
        default=DEFAULT_LIVE_PORT,
        metavar="PORT",
        help=f"the live view's port (default {DEFAULT_LIVE_PORT}, Foxglove's; 0: any free port)",
    )


def live_port(args: argparse.Namespace) -> int | None:
    """The live view's port, if `--live` asked for one; a ConfigError for a bad `--live-port`."""
    if not 0 <= args.live_port <= 65535:
        raise ConfigError(f"--live-port: expected a TCP port from 0 to 65535, got {args.live_port}")
    return args.live_port if args.live else None


def _print_record(line: str) -> None:
    """The `--json` record on stdout. A terminal that went away (SIGHUP) refuses it: the run's
    own exit code stands, and the log's summary has the same. A pipe whose reader has gone is
    the CLI's to report (exit 141)."""
    try:
        print(line, flush=True)
    except BrokenPipeError:
        raise
    except OSError:
        # The line stays in stdout's buffer and would fail again at exit: let it go nowhere.
        with contextlib.suppress(OSError, ValueError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)


def _log_directory(args: argparse.Namespace, config: DaemonConfig) -> Path:
    """The run log's folder, created if need be, or a ConfigError naming where it was set."""
    env = os.environ.get("AFSMC_LOG_DIR")
    directory: Path
    if args.log_dir is not None:
        directory, origin = args.log_dir, "--log-dir"
    elif env:
        directory, origin = Path(env), "AFSMC_LOG_DIR"
    else:
        directory = Path(config.settings.log.directory)
        origin = f"{config.source}: key 'log.directory'"
    return usable_log_directory(directory, origin)


def _check_who_can_change(path: Path, config: DaemonConfig, reporter: Reporter) -> None:
    """A warning for a config file, or the scenario file it builds on, that every user of the
    machine can change; as a systemd service, where no one reads the warnings, a ConfigError
    (exit 2). A shipped scenario is the installation's, not looked at."""
    problems = [open_to_everyone(path, lets_anyone="change the torque limit and the watchdog")]
    name = config.settings.scenario
    base = scenario_file(name, relative_to=path.parent) if name else None
    if base is not None:
        problems.append(
            open_to_everyone(
                base,
                lets_anyone=f"change the robot, controller and reference that {path} builds on",
            )
        )
    for problem in filter(None, problems):
        if under_service_manager():
            raise ConfigError(f"{problem} (refused under systemd)")
        reporter.warning(problem)


def run(args: argparse.Namespace) -> int:
    """The `run` command's exit code: 0 after a safe stop, 1 after a FAULT."""
    # A terminal that went away (SIGHUP) refuses the reports: the run goes on to its safe
    # stop, and the run log has every line.
    reporter = Reporter.for_args("afsmc-hil", args)
    report = reporter.line
    config = load_config(args.config)  # ConfigError: reported by the CLI, exit 2
    check_describes_a_robot(config)
    _check_who_can_change(args.config, config, reporter)
    config, bus_choice = daemon_bus(config)  # python-can's configuration, where the file is silent
    reporter.debug(bus_choice.describe_python_can())
    log_settings = config.settings.log
    # Before the bus is opened: a directory that cannot take the log is a configuration error.
    log_dir = _log_directory(args, config) if log_settings.enabled else None
    port = live_port(args)
    if port is not None and log_dir is None:
        raise ConfigError(
            f"--live: the live view is served by the run log's writer, and {config.source} "
            "says log.enabled = false"
        )
    bus = config.settings.bus
    clock: Clock = LockstepClock() if args.lockstep else MonotonicClock()
    controller = make_controller(
        config.scenario.robot, config.scenario.controller, period_s=1.0 / config.rate_hz
    )
    reporter.say(Level.INFO if bus_choice.from_python_can else Level.DEBUG, bus_choice.describe())
    transport = open_transport(
        bus.interface, bus.channel, bitrate=bus.bitrate, serial_baud=bus.serial_baud
    )
    log: LogSink | None = None
    path: Path | None = None
    notifier: Notifier | None = None
    try:
        notifier = Notifier()  # the service manager's socket, when systemd runs this
        if log_dir is not None:
            path = run_log_path(log_dir, config.scenario.name, controller.name)
            log = open_run_log(
                config,
                path,
                clock=clock,
                controller=controller.name,
                internal_names=controller.internal_names,
                on_emulator=False,
                report=report,
                live_port=port,
            )
            report(f"logging to {path}")
        daemon = ControlDaemon(config, transport, clock, log=log, notifier=notifier, report=report)

        # Held until the log is closed: a SIGTERM that comes while the daemon is already
        # stopping (a fault, say) must not cut the summary off.
        with stop_signals(daemon):
            result = daemon.run()
            metrics = (
                metrics_from_trace(result.trace, config) if len(result.trace.t_s) >= 2 else None
            )
            if log is not None:
                # A log that failed (a full disk, its writer killed) costs the log, not the
                # run's outcome: its summary line, `--json` record and exit code follow.
                closing, log = log, None
                try:
                    closing.close(summary_metadata(result, metrics))
                except LogSinkError as exc:
                    report(f"error: the run log is incomplete: {exc}")
    finally:
        if log is not None:
            log.close({"state": "FAULT", "message": "the daemon failed before the run ended"})
        if notifier is not None:
            notifier.close()
        transport.close()
    _report_the_end(args, result, metrics, path, reporter, realtime=clock.realtime)
    return result.exit_code


def _report_the_end(
    args: argparse.Namespace,
    result: RunResult,
    metrics: TrackingMetrics | None,
    path: Path | None,
    reporter: Reporter,
    *,
    realtime: bool,
) -> None:
    """The run's last line on stderr, and with `--json` its record on stdout."""
    t = result.timing
    reporter.line(
        f"{result.state.value}: {t['cycles']} cycles, overruns {t['overruns']}, jitter p99 "
        f"{t['jitter_p99_us']:.0f} us, compute p99 {t['compute_p99_us']:.0f} us "
        f"({compute_time_kind(realtime)}), "
        f"encoder misses {t['encoder_misses']}, crc errors {t['crc_errors']}, "
        f"counter errors {t['counter_errors']}, log drops {result.log_drops}"
    )
    if args.json:
        record = {
            "state": result.state.value,
            "cause": result.cause.value if result.cause else None,
            "message": result.message,
            "timing": {**t, "log_drops": result.log_drops},
            "metrics": metrics.as_dict() if metrics is not None else None,
            "log": str(path) if path is not None else None,
        }
        _print_record(json.dumps(record))
