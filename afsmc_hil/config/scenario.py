"""Scenarios: what a lockstep run simulates, read from TOML files and validated against a schema.

`parse_scenario` is pure (a parsed TOML table in, a `Scenario` out); `load_scenario` reads the
file, from a path or by the name of a scenario shipped in the `afsmc_hil.scenarios` package. Every
key's type, unit, default, range and meaning is declared once, on the parameter dataclasses
(`afsmc_hil.config.schema`); `schema_markdown` renders them as the table of `scenarios/SCHEMA.md`. A
missing, unknown, mistyped or out-of-range key is a `ScenarioError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from afsmc_hil.config.emulation import Disturbance, Faults, NoiseParams, PlantParams
from afsmc_hil.config.schema import SchemaRow, check_params, from_table, param, schema_rows, section
from afsmc_hil.config.toml_file import parse_toml, read_toml
from afsmc_hil.core.controllers import ControllerConfig, controller_config_from_table
from afsmc_hil.core.references import REFERENCES, CircleReference, Reference
from afsmc_hil.core.robot import RobotParams
from afsmc_hil.errors import ConfigError, ScenarioError

LONGEST_DURATION_S = 1e9
"""The longest run a duration may ask for (32 years): a loop counts its cycles as integers; for a
run until stopped there is `loop.forever`."""

SHIPPED_PACKAGE = "afsmc_hil.scenarios"

MISS_LIMIT_PERIODS = 3
"""The default miss limit: two ENCODERs lost in a row (at 200 Hz, 10 ms) are ridden through on
the last good sample, a third is a fault."""

MISS_LIMIT_MAX_PERIODS = 1000
"""The highest miss limit, a scenario's or a daemon config's: 5 s at 200 Hz."""


@dataclass(frozen=True)
class InitialPose:
    """Where the robot starts, at rest."""

    x_m: float = param(0.0, "m", "x of the axle midpoint A at t = 0")
    y_m: float = param(0.0, "m", "y of A at t = 0")
    theta_rad: float = param(0.0, "rad", "heading at t = 0")

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True)
class MetricsParams:
    """How the figures of merit are taken (control.md section 6)."""

    settle_band_m: float = param(0.005, "m", "the error band of the settling time", gt=0)
    steady_start_s: float = param(10.0, "s", "start of the steady-state window", ge=0)

    def __post_init__(self) -> None:
        check_params(self)


@dataclass(frozen=True)
class Scenario:
    """One run: reference, start, duration, rate, robot, plant, controller, noise, faults."""

    description: str = param("", "", "one line saying what the scenario shows")
    duration_s: float = param(
        20.0,
        "s",
        "simulated duration of the run; at least one control period, at most 1e9 s (32 years)",
        gt=0,
        le=LONGEST_DURATION_S,
    )
    control_rate_hz: float = param(200.0, "Hz", "control rate", gt=0, le=10000)
    miss_limit_periods: int = param(
        MISS_LIMIT_PERIODS,
        "periods",
        "consecutive control periods without a good ENCODER from one driver that end the run "
        "in FAULT; a daemon config's loop.miss_limit, when not 0, takes its place",
        ge=1,
        le=MISS_LIMIT_MAX_PERIODS,
    )
    seed: int = param(
        0, "", "seed of the noise generator (numpy default_rng) and of the random faults", ge=0
    )
    initial_pose: InitialPose = field(
        default_factory=InitialPose, metadata=section("start pose of the robot, at rest")
    )
    reference: Reference = field(
        default_factory=CircleReference,
        metadata=section("the reference trajectory; `type` picks it, other keys are its own"),
    )
    robot: RobotParams = field(
        default_factory=RobotParams, metadata=section("the robot model the controller uses")
    )
    plant: PlantParams = field(
        default_factory=PlantParams,
        metadata=section("the emulated robot; each shared key defaults to the [robot] value"),
    )
    controller: ControllerConfig = field(
        default_factory=ControllerConfig, metadata=section("controller choice and gains")
    )
    disturbance: Disturbance = field(
        default_factory=Disturbance, metadata=section("force and torque disturbances")
    )
    noise: NoiseParams = field(
        default_factory=NoiseParams, metadata=section("measurement noise of the drivers")
    )
    metrics: MetricsParams = field(
        default_factory=MetricsParams, metadata=section("figures of merit")
    )
    faults: Faults = field(
        default_factory=Faults,
        metadata=section("faults the emulator (afsmc-sim) injects; all off by default"),
    )
    name: str = ""
    """The scenario's name: the file name without `.toml`."""
    source: str = ""
    """Where the scenario was read from, for messages."""

    def __post_init__(self) -> None:
        check_params(self)
        # Shorter, a run has no control step after the first sample: nothing to measure.
        if self.duration_s * self.control_rate_hz < 1.0:
            raise ConfigError(
                "Scenario.duration_s: expected at least one control period "
                f"(1 / control_rate_hz = {1.0 / self.control_rate_hz:g} s), got {self.duration_s!r}"
            )


def parse_scenario(table: Mapping[str, object], *, source: str, name: str) -> Scenario:
    """A `Scenario` from a parsed TOML document; errors name `source` and the key."""
    rest = dict(table)
    reference_table = _table(rest.pop("reference", {}), "reference", source)
    plant_table = _table(rest.pop("plant", {}), "plant", source)
    controller_table = rest.pop("controller", {})
    scenario = from_table(Scenario, rest, source=source, keypath="", error=ScenarioError)

    kind = reference_table.pop("type", CircleReference.name)
    if kind not in REFERENCES:
        raise ScenarioError(
            f"{source}: key 'reference.type': expected one of "
            f"{REFERENCES.choices_text()}, got {kind!r}"
        )
    reference = from_table(
        REFERENCES[str(kind)],
        reference_table,
        source=source,
        keypath="reference",
        error=ScenarioError,
    )
    plant = from_table(
        PlantParams,
        plant_table,
        source=source,
        keypath="plant",
        defaults=_plant_defaults(scenario.robot),
        error=ScenarioError,
    )
    controller = controller_config_from_table(controller_table, source=source, error=ScenarioError)
    return dataclasses.replace(
        scenario, reference=reference, plant=plant, controller=controller, name=name, source=source
    )


def load_scenario(name_or_path: str) -> Scenario:
    """The scenario in a TOML file, or the shipped scenario of that name (e.g. `paper-circle`).

    The argument is a path when it ends in `.toml`, contains a path separator or names an
    existing file; otherwise it names a shipped scenario.
    """
    table, source, name = read_scenario_table(name_or_path)
    return parse_scenario(table, source=source, name=name)


def read_scenario_table(
    name_or_path: str, *, relative_to: Path | None = None
) -> tuple[dict[str, object], str, str]:
    """The parsed TOML of a scenario file or shipped scenario, with its source and name.

    As in `load_scenario`, a path is told from a name by its `.toml` ending, a path separator
    or an existing file. A relative path is taken from the folder `relative_to` (the file that
    names the scenario), or from the working directory when None.
    """
    path = scenario_file(name_or_path, relative_to=relative_to)
    if path is not None:
        return read_toml(path, what="the scenario", error=ScenarioError), str(path), path.stem
    resource = resources.files(SHIPPED_PACKAGE) / f"{name_or_path}.toml"
    if not resource.is_file():
        raise ScenarioError(
            f"unknown scenario {name_or_path!r}; shipped scenarios: "
            f"{', '.join(shipped_scenarios())}; or give the path of a .toml file"
        )
    text = resource.read_text(encoding="utf-8")
    source = str(resource)
    return parse_toml(text, source=source, error=ScenarioError), source, name_or_path


def scenario_file(name_or_path: str, *, relative_to: Path | None = None) -> Path | None:
    """The file `read_scenario_table` reads for `name_or_path`, or None for a shipped scenario's
    name (a path ends in `.toml`, has a `/` or names an existing file)."""
    path = Path(name_or_path)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    if path.suffix == ".toml" or "/" in name_or_path or path.is_file():
        return path
    return None


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with the package, sorted."""
    return sorted(
        entry.name.removesuffix(".toml")
        for entry in resources.files(SHIPPED_PACKAGE).iterdir()
        if entry.name.endswith(".toml")
    )


def schema_markdown() -> str:
    """The scenario schema as a Markdown document: one table row per key."""
    lines = [
        "# Scenario files",
        "",
        "A scenario is a TOML file run by `afsmc-hil demo --scenario NAME_OR_PATH`. Every key is",
        "optional unless its default says `required`; an unknown key, a wrong type or a value out",
        "of range is an error naming the file and the key. Units are SI. This file is generated",
        "from the parameter classes by `afsmc_hil.config.scenario.schema_markdown()`; the tests",
        "check that it is up to date.",
        "",
        "| key | type | unit | default | range | meaning |",
        "|---|---|---|---|---|---|",
    ]
    lines += [_row_text(row) for row in _scenario_rows()]
    lines += [
        "",
        "`miss_limit_periods` is the daemon's: the demo and every sweep run use it, and a sweep",
        "can vary it (`choice` or `grid`) to study frame loss (`faults.drop_probability`) against",
        "it. A daemon config (config/SCHEMA.md) builds on a scenario: its `loop.miss_limit`, when",
        "not 0, takes the place of the scenario's; 0, its default, keeps the scenario's.",
        "",
        "`[plant]` is the emulated robot; `[robot]` is the model the controller and the odometry",
        "use. A plant key that is not given takes the `[robot]` value, so a scenario describes a",
        "parameter mismatch by listing only the plant values that differ. A minimal scenario:",
        "",
        "```toml",
        "duration_s = 30.0",
        "",
        "[initial_pose]",
        "x_m = -0.05",
        "",
        "[reference]",
        'type = "figure-eight"',
        "half_width_m = 0.4",
        "",
        "[plant]",
        "chassis_mass_kg = 1.2  # 20 % heavier than the controller believes",
        "",
        "[disturbance.force_n]",
        "constant = 0.05",
        "sines = [{ amplitude = 0.15, frequency_rad_s = 3.0 }]",
        "```",
        "",
    ]
    return "\n".join(lines)


def _scenario_rows() -> Iterator[SchemaRow]:
    """The rows of every key, in the order of the `Scenario` fields."""
    rows = list(schema_rows(Scenario))
    special = {
        "reference": _reference_rows,
        "plant": _plant_rows,
        "disturbance": _disturbance_rows,
    }
    for f in dataclasses.fields(Scenario):
        if f.name in special:
            yield from special[f.name](rows)
        else:
            yield from (r for r in rows if r.key.split(".", 1)[0] == f.name)


def _reference_rows(rows: list[SchemaRow]) -> Iterator[SchemaRow]:
    """`reference.type`, then the keys of every built-in reference marked with its type."""
    yield SchemaRow(
        "reference.type",
        "string",
        "",
        f'"{CircleReference.name}"',
        ", ".join(f'"{k}"' for k in REFERENCES.builtins),
        "which reference trajectory (or an installed plugin's: docs/plugins.md); the keys "
        "below marked (type) belong to that type",
    )
    for kind, cls in REFERENCES.builtins.items():
        for row in schema_rows(cls, "reference"):
            yield dataclasses.replace(row, description=f"({kind}) {row.description}")


def _plant_rows(rows: list[SchemaRow]) -> Iterator[SchemaRow]:
    """The plant's keys; those it shares with [robot] default to the robot's value."""
    shared = {f.name for f in dataclasses.fields(RobotParams)}
    for row in schema_rows(PlantParams, "plant"):
        if row.key.removeprefix("plant.") in shared:
            row = dataclasses.replace(row, default_text="the [robot] value")
        yield row


def _disturbance_rows(rows: list[SchemaRow]) -> Iterator[SchemaRow]:
    """The disturbance keys, each with the unit of its own table."""
    # The profile class serves both: its values are in N under force_n, N m under torque_nm.
    for row in rows:
        if row.key.startswith("disturbance.force_n."):
            yield dataclasses.replace(row, unit=row.unit.replace("N or N m", "N"))
        elif row.key.startswith("disturbance.torque_nm."):
            yield dataclasses.replace(row, unit=row.unit.replace("N or N m", "N m"))


def _row_text(row: SchemaRow) -> str:
    cells = (
        f"`{row.key}`",
        row.type_text,
        row.unit,
        row.default_text.replace("|", "\\|"),
        row.range_text,
        row.description.replace("|", "\\|"),
    )
    return "| " + " | ".join(cells) + " |"


def _table(value: object, key: str, source: str) -> dict[str, object]:
    if not isinstance(value, dict):
        raise ScenarioError(f"{source}: key '{key}': expected a table, got {value!r}")
    return dict(value)


def _plant_defaults(robot: RobotParams) -> dict[str, object]:
    """The plant's physical keys default to the controller's model: no mismatch unless asked."""
    shared = {f.name for f in dataclasses.fields(RobotParams)}
    return {
        f.name: getattr(robot, f.name) for f in dataclasses.fields(PlantParams) if f.name in shared
    }
