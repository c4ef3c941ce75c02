"""Configuration as a schema: each key with type, unit, default, range and meaning, in one place.

A schema is a tree of `Section`s holding `Key`s. `validate` checks a parsed TOML document against
it and returns plain values with the defaults filled in; any unknown key, wrong type, value out
of range or missing required key raises `ConfigError` naming the file, the dotted key, what was
expected and what was found. `markdown_table` renders the same schema as documentation, so the
documented keys and the checked keys cannot drift apart. Pure computation, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

_REQUIRED = object()


class ConfigError(ValueError):
    """A configuration or scenario file that cannot be used, with the place that is wrong."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True, slots=True)
class Key:
    """One configuration key.

    `kind` is one of: "float", "int", "bool", "str", "float_list", "int_list".
    A float key accepts a TOML integer too. `choices` restricts a str key.
    """

    name: str
    kind: str
    default: Any = _REQUIRED
    unit: str = ""
    description: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple[str, ...] = ()
    nullable: bool = False

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED


@dataclass(frozen=True, slots=True)
class Section:
    """A TOML table: keys and nested tables. `open_keys` allows any further float keys."""

    name: str
    description: str = ""
    keys: tuple[Key, ...] = ()
    sections: tuple[Section, ...] = ()
    required: bool = False
    open_keys: bool = False
    open_key_description: str = field(default="")


_KIND_NAMES = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "float_list": "a list of numbers",
    "int_list": "a list of integers",
}


def _describe(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text[:60]}"


def _check_number(source: str, dotted: str, key: Key, value: float) -> None:
    if not math.isfinite(value):
        raise ConfigError(source, dotted, f"expected a finite number, found {value!r}")
    if key.minimum is not None:
        if key.exclusive_minimum and value <= key.minimum:
            raise ConfigError(
                source, dotted, f"expected a value > {key.minimum} {key.unit}, found {value!r}"
            )
        if value < key.minimum:
            raise ConfigError(
                source, dotted, f"expected a value >= {key.minimum} {key.unit}, found {value!r}"
            )
    if key.maximum is not None and value > key.maximum:
        raise ConfigError(
            source, dotted, f"expected a value <= {key.maximum} {key.unit}, found {value!r}"
        )


def _coerce(source: str, dotted: str, key: Key, value: Any) -> Any:
    expected = _KIND_NAMES[key.kind]
    if value is None and key.nullable:
        return None
    if key.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(source, dotted, f"expected {expected}, found {_describe(value)}")
        return value
    if key.kind == "str":
        if not isinstance(value, str):
            raise ConfigError(source, dotted, f"expected {expected}, found {_describe(value)}")
        if key.choices and value not in key.choices:
            raise ConfigError(
                source, dotted, f"expected one of {', '.join(key.choices)}, found {value!r}"
            )
        return value
    if key.kind in ("float", "int"):
        return _coerce_number(source, dotted, key, value)
    if not isinstance(value, list):
        raise ConfigError(source, dotted, f"expected {expected}, found {_describe(value)}")
    element = Key(
        key.name,
        key.kind.removesuffix("_list"),
        unit=key.unit,
        minimum=key.minimum,
        maximum=key.maximum,
        exclusive_minimum=key.exclusive_minimum,
    )
    return [_coerce_number(source, f"{dotted}[{i}]", element, v) for i, v in enumerate(value)]


def _coerce_number(source: str, dotted: str, key: Key, value: Any) -> float | int:
    expected = _KIND_NAMES[key.kind]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(source, dotted, f"expected {expected}, found {_describe(value)}")
    if key.kind == "int" and not isinstance(value, int):
        raise ConfigError(source, dotted, f"expected {expected}, found {_describe(value)}")
    number: float | int = float(value) if key.kind == "float" else value
    _check_number(source, dotted, key, float(number))
    return number


def validate(
    document: Mapping[str, Any], schema: Section, source: str, prefix: str = ""
) -> dict[str, Any]:
    """Check `document` against `schema`; return it with defaults filled in."""
    out: dict[str, Any] = {}
    keys = {k.name: k for k in schema.keys}
    sections = {s.name: s for s in schema.sections}
    for name, value in document.items():
        dotted = f"{prefix}{name}"
        if name in keys:
            out[name] = _coerce(source, dotted, keys[name], value)
        elif name in sections:
            if not isinstance(value, Mapping):
                raise ConfigError(source, dotted, f"expected a table, found {_describe(value)}")
            out[name] = validate(value, sections[name], source, f"{dotted}.")
        elif schema.open_keys:
            out[name] = _coerce(source, dotted, Key(name, "float"), value)
        else:
            known = sorted([*keys, *sections])
            raise ConfigError(
                source,
                dotted,
                f"unknown key (known keys here: {', '.join(known) if known else 'none'})",
            )
    for name, key in keys.items():
        if name not in out:
            if key.required:
                raise ConfigError(
                    source, f"{prefix}{name}", f"missing; expected {_KIND_NAMES[key.kind]}"
                )
            out[name] = list(key.default) if isinstance(key.default, tuple) else key.default
    for name, sub in sections.items():
        if name not in out:
            if sub.required:
                raise ConfigError(source, f"{prefix}{name}", "missing table")
            out[name] = validate({}, sub, source, f"{prefix}{name}.")
    return out


def _range_text(key: Key) -> str:
    if key.choices:
        return " / ".join(key.choices)
    low = (
        ""
        if key.minimum is None
        else (f"> {key.minimum:g}" if key.exclusive_minimum else f">= {key.minimum:g}")
    )
    high = "" if key.maximum is None else f"<= {key.maximum:g}"
    return ", ".join(part for part in (low, high) if part)


def _default_text(key: Key) -> str:
    if key.required:
        return "required"
    if key.default is None:
        return "none"
    if isinstance(key.default, bool):
        return "true" if key.default else "false"
    if isinstance(key.default, str):
        return f'"{key.default}"'
    return f"{key.default}"


def markdown_table(schema: Section, prefix: str = "") -> str:
    """Every key of the schema as a Markdown table: key, type, unit, default, range, meaning."""
    rows = ["| key | type | unit | default | range | meaning |", "|---|---|---|---|---|---|"]
    rows.extend(_rows(schema, prefix))
    return "\n".join(rows)


def _rows(schema: Section, prefix: str) -> Sequence[str]:
    out: list[str] = []
    for key in schema.keys:
        out.append(
            f"| `{prefix}{key.name}` | {key.kind} | {key.unit} | {_default_text(key)} | "
            f"{_range_text(key)} | {key.description} |"
        )
    if schema.open_keys:
        out.append(f"| `{prefix}*` | float | | | | {schema.open_key_description} |")
    for sub in schema.sections:
        out.extend(_rows(sub, f"{prefix}{sub.name}."))
    return out
