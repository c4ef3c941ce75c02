"""Sweep specifications: which scenario, which controllers, which parameters vary, and how.

A sweep spec is a TOML file; every key is optional, the defaults are `base_scenario =
"paper-circle"`, `controllers = ["afsmc"]`, `runs = 1`, `seed = 0`, `duration_s = 0.0`, no
bounds and nothing varied. An example:

    base_scenario = "paper-circle"        # shipped name or path
    controllers = ["afsmc", "smc", "kanayama"]
    runs = 200                            # random draws (per grid point, when there are grids)
    seed = 1                              # an integer >= 0
    duration_s = 0.0                      # 0: the scenario's

    [bounds]                              # a run that breaks one is a failure
    settle_time_s = 2.0                   # any metric key of the demo's "metrics"; a run that
    steady_max_error_m = 0.002            #   does not settle breaks a settle_time_s bound

    [[vary]]
    key = "plant.chassis_mass_kg"         # a dotted scenario key; list items by index:
    distribution = "uniform"              #   "disturbance.force_n.sines.0.amplitude"
    low = 0.8
    high = 1.5

    [[vary]]
    key = "plant.wheel_radius_m"
    distribution = "normal"
    mean = 1.0
    std = 0.01
    relative = true                       # multiply the base scenario's value

    [[vary]]
    key = "controller.sliding.min_switching_gain_m_s2"
    distribution = "grid"
    values = [0.04, 0.1, 0.2]

Distributions: uniform (low, high), normal (mean, std), choice (values: one drawn per run) and
grid (values: the sweep runs every combination of the grids, `runs` draws at each); `relative`
defaults to false. The key must be a number of the base scenario (defaults count); an integer
key (`seed`, `plant.encoder_cpr`) takes choice or grid values that are whole numbers. Draw n of a
sweep uses a generator seeded with `(seed, n)`, so the parameter sets are the same whatever the
executor and the order runs finish in. Every controller runs on the same parameter sets.
Unless the spec varies `seed`, each draw also sets the scenario's `seed` (encoder noise, random
faults) from `(seed, n)`: the runs of a draw share one noise realisation, the draws do not.
Pure computation, no I/O except `load_sweep_spec`.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from afsmc_hil.config.scenario import Scenario
from afsmc_hil.config.toml_file import read_toml
from afsmc_hil.core.controllers import CONTROLLERS
from afsmc_hil.core.metrics import TrackingMetrics
from afsmc_hil.errors import ConfigError

DISTRIBUTIONS = ("uniform", "normal", "choice", "grid")
METRIC_KEYS = tuple(TrackingMetrics.__dataclass_fields__)


class SweepSpecError(ConfigError):
    """A sweep spec that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Vary:
    """One varied scenario key and its distribution."""

    key: str
    distribution: str
    low: float = 0.0
    high: float = 0.0
    mean: float = 0.0
    std: float = 0.0
    values: tuple[float, ...] = ()
    relative: bool = False

    def draw(self, rng: np.random.Generator) -> float:
        if self.distribution == "uniform":
            return float(rng.uniform(self.low, self.high))
        if self.distribution == "normal":
            return float(rng.normal(self.mean, self.std))
        return float(self.values[int(rng.integers(len(self.values)))])


@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep spec."""

    base_scenario: str
    controllers: tuple[str, ...]
    runs: int
    seed: int
    vary: tuple[Vary, ...]
    bounds: Mapping[str, float] = field(default_factory=dict)
    duration_s: float = 0.0
    source: str = ""
    tune: Mapping[str, Any] = field(default_factory=dict)

    @property
    def grids(self) -> tuple[Vary, ...]:
        return tuple(v for v in self.vary if v.distribution == "grid")

    def parameter_sets(self) -> Iterator[tuple[int, dict[str, float]]]:
        """(draw number, {key: value}) of every run, in a fixed order."""
        grids = self.grids
        randoms = [v for v in self.vary if v.distribution != "grid"]
        points = itertools.product(*(g.values for g in grids))  # one at a time: no grid is too big
        n = 0
        for point in points:
            for _ in range(self.runs):
                rng = np.random.default_rng([self.seed, n])
                values = {g.key: float(x) for g, x in zip(grids, point, strict=True)}
                for v in randoms:
                    values[v.key] = v.draw(rng)
                yield n, values
                n += 1

    @property
    def total_runs(self) -> int:
        points = math.prod(len(g.values) for g in self.grids) if self.grids else 1
        return points * self.runs * len(self.controllers)


_TOP_KEYS = {"base_scenario", "controllers", "runs", "seed", "duration_s", "bounds", "vary", "tune"}
_VARY_KEYS = {"key", "distribution", "low", "high", "mean", "std", "values", "relative"}


def _number(source: str, key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SweepSpecError(f"{source}: key '{key}': expected a finite number, got {value!r}")
    return float(value)


def parse_sweep_spec(doc: Mapping[str, Any], *, source: str) -> SweepSpec:
    """A `SweepSpec` from a parsed TOML document."""
    _reject_unknown_keys(source, doc, _TOP_KEYS, prefix="")
    base = _base_scenario(source, doc)
    controllers = _controllers(source, doc)
    runs = _integer_at_least(source, "runs", doc.get("runs", 1), 1)
    seed = _integer_at_least(source, "seed", doc.get("seed", 0), 0)
    duration = _number(source, "duration_s", doc.get("duration_s", 0.0))
    if duration < 0:
        raise SweepSpecError(f"{source}: key 'duration_s': expected >= 0, got {duration}")
    bounds = _bounds(source, doc)
    vary = _vary(source, doc)
    tune = doc.get("tune", {})
    if not isinstance(tune, dict):
        raise SweepSpecError(f"{source}: key 'tune': expected a table")
    return SweepSpec(base, controllers, runs, seed, vary, bounds, duration, source, dict(tune))


def _reject_unknown_keys(
    source: str, doc: Mapping[str, Any], known: set[str], *, prefix: str
) -> None:
    """A `SweepSpecError` for the first key of `doc` not in `known`; `prefix` is its table's."""
    for key in doc:
        if key not in known:
            raise SweepSpecError(
                f"{source}: unknown key '{prefix}{key}'; expected one of: "
                f"{', '.join(sorted(known))}"
            )


def _base_scenario(source: str, doc: Mapping[str, Any]) -> str:
    base = doc.get("base_scenario", "paper-circle")
    if not isinstance(base, str) or not base:
        raise SweepSpecError(f"{source}: key 'base_scenario': expected a scenario name or path")
    return base


def _controllers(source: str, doc: Mapping[str, Any]) -> tuple[str, ...]:
    controllers = doc.get("controllers", ["afsmc"])
    if not isinstance(controllers, list) or not controllers:
        raise SweepSpecError(f"{source}: key 'controllers': expected a list of controller names")
    for name in controllers:
        if not isinstance(name, str) or name not in CONTROLLERS:
            raise SweepSpecError(
                f"{source}: key 'controllers': unknown controller {name!r}; expected one of: "
                f"{', '.join(CONTROLLERS)}"
            )
    if len(set(controllers)) != len(controllers):
        raise SweepSpecError(f"{source}: key 'controllers': a controller is named twice")
    return tuple(controllers)


def _integer_at_least(source: str, key: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise SweepSpecError(
            f"{source}: key '{key}': expected an integer >= {minimum}, got {value!r}"
        )
    return value


def _bounds(source: str, doc: Mapping[str, Any]) -> dict[str, float]:
    bounds_doc = doc.get("bounds", {})
    if not isinstance(bounds_doc, dict):
        raise SweepSpecError(f"{source}: key 'bounds': expected a table")
    bounds: dict[str, float] = {}
    for key, value in bounds_doc.items():
        if key not in METRIC_KEYS:
            raise SweepSpecError(
                f"{source}: key 'bounds.{key}': not a metric; expected one of: "
                f"{', '.join(METRIC_KEYS)}"
            )
        bounds[key] = _number(source, f"bounds.{key}", value)
    return bounds


def _vary(source: str, doc: Mapping[str, Any]) -> tuple[Vary, ...]:
    vary_doc = doc.get("vary", [])
    if not isinstance(vary_doc, list):
        raise SweepSpecError(f"{source}: key 'vary': expected an array of tables ([[vary]])")
    vary = tuple(_parse_vary(source, i, v) for i, v in enumerate(vary_doc))
    keys = [v.key for v in vary]
    if len(set(keys)) != len(keys):
        raise SweepSpecError(f"{source}: key 'vary': a key is varied twice: {keys}")
    return vary


def _parse_vary(source: str, index: int, doc: object) -> Vary:
    where = f"vary[{index}]"
    if not isinstance(doc, dict):
        raise SweepSpecError(f"{source}: key '{where}': expected a table")
    _reject_unknown_keys(source, doc, _VARY_KEYS, prefix=f"{where}.")
    key = doc.get("key")
    if not isinstance(key, str) or not key:
        raise SweepSpecError(f"{source}: key '{where}.key': expected a dotted scenario key")
    dist = doc.get("distribution")
    if dist not in DISTRIBUTIONS:
        raise SweepSpecError(
            f"{source}: key '{where}.distribution': expected one of {', '.join(DISTRIBUTIONS)}, "
            f"got {dist!r}"
        )
    n = {
        k: _number(source, f"{where}.{k}", doc[k])
        for k in ("low", "high", "mean", "std")
        if k in doc
    }
    values = doc.get("values", [])
    if not isinstance(values, list):
        raise SweepSpecError(f"{source}: key '{where}.values': expected a list of numbers")
    vals = tuple(_number(source, f"{where}.values[{i}]", v) for i, v in enumerate(values))
    relative = doc.get("relative", False)
    if not isinstance(relative, bool):
        raise SweepSpecError(f"{source}: key '{where}.relative': expected true or false")
    _DISTRIBUTION_CHECKS[str(dist)](source, where, str(dist), n, vals)
    return Vary(key, str(dist), values=vals, relative=relative, **n)


def _require(source: str, where: str, dist: str, n: Mapping[str, float], *keys: str) -> None:
    for k in keys:
        if k not in n:
            raise SweepSpecError(f"{source}: key '{where}.{k}': missing for {dist}")


def _check_uniform(
    source: str, where: str, dist: str, n: Mapping[str, float], vals: tuple[float, ...]
) -> None:
    _require(source, where, dist, n, "low", "high")
    if n["low"] > n["high"]:
        raise SweepSpecError(f"{source}: key '{where}': low {n['low']} is above high {n['high']}")
    if not math.isfinite(n["high"] - n["low"]):
        # numpy cannot draw over a range wider than a float holds: every draw would fail
        raise SweepSpecError(
            f"{source}: key '{where}': low {n['low']:g} and high {n['high']:g} are too far "
            "apart to draw between"
        )


def _check_normal(
    source: str, where: str, dist: str, n: Mapping[str, float], vals: tuple[float, ...]
) -> None:
    _require(source, where, dist, n, "mean", "std")
    if n["std"] < 0:
        raise SweepSpecError(f"{source}: key '{where}.std': expected >= 0, got {n['std']}")


def _check_values(
    source: str, where: str, dist: str, n: Mapping[str, float], vals: tuple[float, ...]
) -> None:
    if not vals:
        raise SweepSpecError(f"{source}: key '{where}.values': {dist} needs at least one value")


# What each distribution needs of a [[vary]] table: (source, where, distribution, its
# numbers by name, its values).
_DISTRIBUTION_CHECKS: dict[
    str, Callable[[str, str, str, Mapping[str, float], tuple[float, ...]], None]
] = {
    "uniform": _check_uniform,
    "normal": _check_normal,
    "choice": _check_values,
    "grid": _check_values,
}


def load_sweep_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec file."""
    doc = read_toml(Path(path), what="the sweep spec", error=SweepSpecError)
    return parse_sweep_spec(doc, source=str(path))


def effective_value(scenario: Scenario, key: str, *, where: str) -> float:
    """The value a dotted key has in a parsed scenario (defaults included), for `relative`;
    a `SweepSpecError` starting with `where` when the scenario has no number there."""
    return float(scenario_number(scenario, key, where=where))


def scenario_number(scenario: Scenario, key: str, *, where: str) -> int | float:
    """The number (an int for an integer key) at a dotted key of a parsed scenario. Only the
    keys a scenario file has count: a figure derived from them (`robot.mass_kg`) cannot be set,
    and would fail every run."""
    node: Any = scenario
    for part in key.split("."):
        if part.isdigit() and isinstance(node, tuple | list) and int(part) < len(node):
            node = node[int(part)]
        elif dataclasses.is_dataclass(node) and part in _file_keys(node):
            node = getattr(node, part)
        else:
            if dataclasses.is_dataclass(node) and isinstance(
                getattr(type(node), part, None), property | functools.cached_property
            ):
                raise SweepSpecError(
                    f"{where}: {key} is derived from other keys of the scenario "
                    f"{scenario.name}, not one of them: vary those it is made of"
                )
            node = None
            break
    if isinstance(node, bool) or not isinstance(node, int | float):
        raise SweepSpecError(f"{where}: {key} is not a number of the scenario {scenario.name}")
    return node


def _file_keys(node: Any) -> set[str]:
    """The fields of a parsed scenario's table that its file sets (not those computed)."""
    return {f.name for f in dataclasses.fields(node) if f.init}


def set_dotted(doc: dict[str, Any], key: str, value: float, *, source: str) -> None:
    """Set `key` (dotted, list items by index) in a scenario document, in place."""
    parts = key.split(".")
    node: Any = doc
    for part in parts[:-1]:
        if isinstance(node, list):
            node = node[_index(node, part, key, source)]
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, dict | list):
                raise SweepSpecError(f"{source}: vary key '{key}': '{part}' is not a table")
    last = parts[-1]
    if isinstance(node, list):
        node[_index(node, last, key, source)] = value
    else:
        node[last] = value


def _index(node: list[Any], part: str, key: str, source: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise SweepSpecError(f"{source}: vary key '{key}': no item {part} in a list of {len(node)}")
    return int(part)
