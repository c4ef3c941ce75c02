"""The daemon's configuration: a scenario (robot, controller, reference) plus bus, loop, safety.

A config file is a scenario document (see scenarios/SCHEMA.md) with four more tables, `[bus]`,
`[loop]`, `[safety]` and `[log]`, and an optional top-level `scenario = "NAME_OR_PATH"`: when
given, that scenario is the base and the file's own `[robot]`, `[controller]`, `[reference]`, ...
tables override it key by key. Every key is declared once, with unit, default and range, on the
dataclasses below (and on the scenario's); `config_schema_markdown()` renders them. An unknown
key, a wrong type or an out-of-range value is a `ConfigError` naming the file and the key, raised
before anything touches the bus. Parsing is pure; `load_config` reads the file.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from afsmc_hil.errors import ConfigError
from afsmc_hil.params import check_params, from_table, param, schema_rows, section
from afsmc_hil.scenario import Scenario, parse_scenario, read_scenario_table


@dataclass(frozen=True)
class BusConfig:
    """How the daemon reaches the two motor drivers."""

    interface: str = param(
        "socketcan",
        "",
        'python-can interface (socketcan, virtual, pcan, ...), or "serial" for the serial framing',
    )
    channel: str = param("can0", "", "CAN channel (can0, vcan0, ...) or the serial device path")
    bitrate: int = param(
        1_000_000, "bit/s", "CAN bit rate, for interfaces that set it", ge=10_000, le=1_000_000
    )
    serial_baud: int = param(1_000_000, "baud", "serial link speed", ge=9600)
    left_node_id: int = param(1, "", "node id of the left wheel's driver", ge=1, le=31)
    right_node_id: int = param(2, "", "node id of the right wheel's driver", ge=1, le=31)

    def __post_init__(self) -> None:
        check_params(self)
        if self.left_node_id == self.right_node_id:
            raise ConfigError(
                f"left_node_id and right_node_id must differ, both are {self.left_node_id}"
            )


@dataclass(frozen=True)
class RealtimeConfig:
    """Optional real-time settings; each one that cannot be applied is a warning, not an error."""

    fifo_priority: int = param(
        0, "", "SCHED_FIFO priority of the daemon; 0 keeps the default scheduler", ge=0, le=99
    )
    cpu_affinity: tuple[int, ...] = param((), "", "CPUs the daemon may run on; empty: any")
    lock_memory: bool = param(False, "", "lock all memory (mlockall) against page faults")
    gc: str = param(
        "freeze",
        "",
        "the garbage collector during the loop: normal, freeze (gc.freeze at start) or disable",
        choices=("normal", "freeze", "disable"),
    )
    spin: float = param(
        0.0,
        "of T",
        "wake this long before each deadline and busy-wait to it, as a fraction of the period: "
        "less wake-up lateness for that fraction of one CPU; 0 sleeps to the deadline",
        ge=0.0,
        le=0.5,
    )

    def __post_init__(self) -> None:
        check_params(self)
        if any(cpu < 0 for cpu in self.cpu_affinity):
            raise ConfigError(f"cpu_affinity: CPU numbers are >= 0, got {list(self.cpu_affinity)}")


RECEIVE_WINDOW_MAX = 0.9
"""The receive window never ends later than this fraction of the period after the deadline:
a cycle that woke late keeps the rest for the controller and its TORQUE."""


@dataclass(frozen=True)
class LoopConfig:
    """The fixed-rate control loop."""

    rate_hz: float = param(
        0.0, "Hz", "control rate; 0 takes the scenario's control_rate_hz", ge=0.0, le=2000.0
    )
    receive_window: float = param(
        0.6,
        "of T",
        "how long after SYNC to wait for both ENCODER replies, as a fraction of the period "
        f"(never past {RECEIVE_WINDOW_MAX} of the period after the deadline)",
        ge=0.05,
        le=RECEIVE_WINDOW_MAX,
    )
    miss_limit: int = param(
        3, "cycles", "consecutive misses of one driver's ENCODER that are a fault", ge=1, le=1000
    )
    duration_s: float = param(
        0.0, "s", "time in RUNNING before the safe stop; 0 takes the scenario's duration_s", ge=0.0
    )
    forever: bool = param(False, "", "run until SIGTERM, whatever the durations say")
    lockstep_reply_timeout_s: float = param(
        2.0,
        "s",
        "lockstep only: wall time to wait for a peer that runs in another thread",
        gt=0.0,
        le=60.0,
    )
    realtime: RealtimeConfig = field(
        default_factory=RealtimeConfig, metadata=section("optional real-time settings")
    )

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True)
class SafetyConfig:
    """Limits and timeouts; crossing one ends the run in FAULT with zero torque."""

    torque_limit_nm: float = param(
        0.5,
        "N m",
        "largest torque ever sent to a wheel; also written to the drivers' torque limit",
        gt=0.0,
        le=30.0,
    )
    heartbeat_timeout_s: float = param(
        0.35, "s", "a driver whose last HEARTBEAT is older than this is stale", gt=0.0, le=10.0
    )
    connect_timeout_s: float = param(
        3.0, "s", "time for both drivers' HEARTBEATs and parameter answers", gt=0.0, le=600.0
    )
    arm_timeout_s: float = param(
        1.0, "s", "time for both drivers to report ENABLED after ENABLE", gt=0.0, le=60.0
    )
    driver_watchdog_ms: int = param(
        25, "ms", "watchdog timeout written to the drivers", ge=2, le=1000
    )
    max_position_error_m: float = param(
        0.5, "m", "a distance to the reference beyond this in RUNNING is a runaway", gt=0.0
    )
    stop_timeout_s: float = param(
        0.5, "s", "time for the drivers to report IDLE after DISABLE in the safe stop", gt=0.0
    )

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True)
class LogConfig:
    """The MCAP run log, one file per run."""

    enabled: bool = param(True, "", "write a run log")
    directory: str = param(
        "runs", "", "folder of the run logs; the environment's AFSMC_LOG_DIR overrides it"
    )
    chunk_size_bytes: int = param(
        262_144, "bytes", "largest uncompressed MCAP chunk", ge=4096, le=64 * 1024 * 1024
    )
    flush_interval_s: float = param(
        0.25, "s", "a chunk is closed at least this often: what a SIGKILL may lose", gt=0.0, le=1.0
    )

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True)
class DaemonSettings:
    """The daemon's own tables of a config file."""

    scenario: str = param("", "", "a scenario name or path to build on; empty: this file alone")
    bus: BusConfig = field(default_factory=BusConfig, metadata=section("the bus"))
    loop: LoopConfig = field(default_factory=LoopConfig, metadata=section("the loop"))
    safety: SafetyConfig = field(default_factory=SafetyConfig, metadata=section("safety"))
    log: LogConfig = field(default_factory=LogConfig, metadata=section("the run log"))

    def __post_init__(self) -> None:
        check_params(self)


DAEMON_KEYS = frozenset(f.name for f in dataclasses.fields(DaemonSettings))


@dataclass(frozen=True)
class DaemonConfig:
    """A checked configuration: what to track and how to run."""

    settings: DaemonSettings
    scenario: Scenario
    source: str
    document: Mapping[str, Any]
    """The merged document as read, for the run log's metadata."""

    @property
    def rate_hz(self) -> float:
        return self.settings.loop.rate_hz or self.scenario.control_rate_hz

    @property
    def duration_s(self) -> float | None:
        """Time in RUNNING, or None to run until stopped."""
        loop = self.settings.loop
        if loop.forever:
            return None
        return loop.duration_s or self.scenario.duration_s


def _merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def parse_config(document: Mapping[str, Any], *, source: str) -> DaemonConfig:
    """A `DaemonConfig` from a parsed TOML document; every error names `source` and the key."""
    own = {k: v for k, v in document.items() if k in DAEMON_KEYS}
    rest = {k: v for k, v in document.items() if k not in DAEMON_KEYS}
    settings = from_table(DaemonSettings, own, source=source, keypath="")
    name = Path(source).stem
    if settings.scenario:
        base, base_source, name = read_scenario_table(settings.scenario)
        parse_scenario(base, source=base_source, name=name)  # its own errors name its own file
        rest = _merge(base, rest)
    scenario = parse_scenario(rest, source=source, name=name)
    if scenario.robot.torque_limit_nm > settings.safety.torque_limit_nm:
        raise ConfigError(
            f"{source}: key 'robot.torque_limit_nm': the controller's limit "
            f"{scenario.robot.torque_limit_nm} N m is above safety.torque_limit_nm "
            f"{settings.safety.torque_limit_nm} N m"
        )
    return DaemonConfig(settings, scenario, source, {**rest, **own})


def load_config(path: str | Path) -> DaemonConfig:
    """Read and check a config file."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read the configuration: {exc.strerror}") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    return parse_config(document, source=source)


def config_for_scenario(scenario_name_or_path: str, **tables: Mapping[str, Any]) -> DaemonConfig:
    """The config of a demo run: a scenario plus daemon tables given as dicts."""
    return parse_config({"scenario": scenario_name_or_path, **tables}, source="<demo>")


def config_schema_markdown() -> str:
    """The daemon's own keys as a Markdown table (the scenario keys are in scenarios/SCHEMA.md)."""
    lines = [
        "| key | type | unit | default | range | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for row in schema_rows(DaemonSettings):
        cells = (
            f"`{row.key}`",
            row.type_text,
            row.unit,
            row.default_text,
            row.range_text,
            row.description,
        )
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)
