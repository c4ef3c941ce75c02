"""Parameter fields that carry their own schema: unit, range and one line of meaning.

Pure computation, no I/O, no clock, no globals. A parameter class is a frozen dataclass whose
fields are declared with `param(...)` (a value) or with `section(...)` metadata (a nested
parameter class) and
whose `__post_init__` calls `check_params`. The scenario loader validates a file against the
same metadata (`from_table`) and the schema document is rendered from it (`schema_rows`), so
each key's type, unit, default, range and meaning are written down exactly once.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import operator
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

from afsmc_hil.errors import ConfigError

T = TypeVar("T")

_SPEC_KEY = "afsmc_hil.param"


@dataclass(frozen=True)
class ParamSpec:
    """What a parameter means: its unit, one line of description, and its allowed range."""

    unit: str
    description: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[object, ...] = ()

    def violation(self, value: object) -> str | None:
        """Why `value` (already of the right type) is out of range, or None when it is not."""
        if self.choices and value not in self.choices:
            return f"one of {self.range_text()}"
        if isinstance(value, tuple):
            return None if _all_finite(value) else "finite numbers"
        if isinstance(value, bool) or not isinstance(value, int | float):
            return None
        if isinstance(value, float) and not math.isfinite(value):
            return "a finite number"
        return None if self._within_bounds(value) else f"a number {self.range_text()}"

    def _within_bounds(self, value: float) -> bool:
        """Whether `value` passes every bound that is set."""
        bounds = (
            (self.gt, operator.gt),
            (self.ge, operator.ge),
            (self.lt, operator.lt),
            (self.le, operator.le),
        )
        return all(bound is None or compare(value, bound) for bound, compare in bounds)

    def range_text(self) -> str:
        """The allowed range in words, e.g. `> 0` or `[0, 1]`; empty when anything goes."""
        if self.choices:
            return ", ".join(_toml_text(c) for c in self.choices)
        low = f"> {_num(self.gt)}" if self.gt is not None else None
        low = f">= {_num(self.ge)}" if self.ge is not None else low
        high = f"< {_num(self.lt)}" if self.lt is not None else None
        high = f"<= {_num(self.le)}" if self.le is not None else high
        if self.ge is not None and self.le is not None:
            return f"[{_num(self.ge)}, {_num(self.le)}]"
        return ", ".join(part for part in (low, high) if part)


def _all_finite(values: tuple[object, ...]) -> bool:
    """Whether no float in `values` (an array, perhaps of arrays) is NaN or infinite."""
    return all(
        _all_finite(v) if isinstance(v, tuple) else not isinstance(v, float) or math.isfinite(v)
        for v in values
    )


def param(
    default: T,
    unit: str,
    description: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: tuple[object, ...] = (),
) -> T:
    """A dataclass field with a default value and its schema."""
    spec = ParamSpec(unit, description, gt=gt, ge=ge, lt=lt, le=le, choices=choices)
    return field(default=default, metadata={_SPEC_KEY: spec})


def required(unit: str, description: str) -> Any:
    """A dataclass field without a default: the key must be given."""
    return field(metadata={_SPEC_KEY: ParamSpec(unit, description)})


def section(description: str) -> dict[str, object]:
    """Field metadata for a nested parameter class (a TOML table):
    `field(default_factory=Gains, metadata=section("what these gains are for"))`."""
    return {_SPEC_KEY: ParamSpec("", description)}


def spec_of(f: dataclasses.Field[Any]) -> ParamSpec | None:
    """The schema of a field declared with `param`, `required` or `section`."""
    spec = f.metadata.get(_SPEC_KEY)
    return spec if isinstance(spec, ParamSpec) else None


def check_params(obj: object) -> None:
    """Raise ConfigError if a field of the parameter dataclass `obj` is out of its range."""
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        spec = spec_of(f)
        if spec is None:
            continue
        value = getattr(obj, f.name)
        problem = spec.violation(value)
        if problem is not None:
            raise ConfigError(f"{type(obj).__name__}.{f.name}: expected {problem}, got {value!r}")


def from_table(
    cls: type[T],
    table: Mapping[str, object],
    *,
    source: str,
    keypath: str,
    defaults: Mapping[str, object] | None = None,
    error: type[ConfigError] = ConfigError,
) -> T:
    """Build the parameter dataclass `cls` from a parsed TOML table, validating every key.

    `source` names the file and `keypath` the table (e.g. `controller.sliding`) in messages.
    `defaults` replaces the dataclass defaults of some fields. Unknown keys, missing required
    keys, wrong types and out-of-range values raise `error` naming the file and the key.
    """
    known = {f.name: f for f in dataclasses.fields(cls) if f.init and spec_of(f)}  # type: ignore[arg-type]
    for key in table:
        if key not in known:
            raise error(unknown_key_message(source, keypath, key, tuple(known)))
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, object] = dict(defaults or {})
    for name, f in known.items():
        key = _join(keypath, name)
        if name in table:
            kwargs[name] = _checked_value(
                f, hints[name], table[name], source=source, key=key, error=error
            )
        elif name not in kwargs and not _has_default(f):
            raise error(
                f"{source}: missing key '{key}': {_spec(f).description} ({_type_text(hints[name])})"
            )
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # Cross-field checks in __post_init__ know the field but not the file.
        raise error(f"{source}: table '{keypath or '(top level)'}': {exc}") from None


def _spec(f: dataclasses.Field[Any]) -> ParamSpec:
    """The schema of a field known to have one."""
    spec = spec_of(f)
    assert spec is not None
    return spec


def _has_default(f: dataclasses.Field[Any]) -> bool:
    """Whether the dataclass field `f` has a default value or a default factory."""
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _checked_value(
    f: dataclasses.Field[Any],
    hint: object,
    raw: object,
    *,
    source: str,
    key: str,
    error: type[ConfigError],
) -> object:
    """The TOML value `raw` of field `f` converted to `hint` and checked against its range."""
    value = _convert(hint, raw, source=source, key=key, error=error)
    problem = _spec(f).violation(value)
    if problem is not None:
        raise error(f"{source}: key '{key}': expected {problem}, got {_toml_text(value)}")
    return value


def unknown_key_message(source: str, keypath: str, key: str, known: tuple[str, ...]) -> str:
    """The error of a key not among `known` in table `keypath`: the file, the key, the known
    key it is most likely a misspelling of, if any, and all of them."""
    near = difflib.get_close_matches(key, known, n=1)
    hint = f" (did you mean '{_join(keypath, near[0])}'?)" if near else ""
    return (
        f"{source}: unknown key '{_join(keypath, key)}'{hint}; expected one of: {', '.join(known)}"
    )


@dataclass(frozen=True)
class SchemaRow:
    """One key of a schema, ready to be printed as a table row."""

    key: str
    type_text: str
    unit: str
    default_text: str
    range_text: str
    description: str


def schema_rows(cls: type[object], keypath: str = "") -> Iterator[SchemaRow]:
    """The keys of the parameter dataclass `cls`, nested tables flattened as `table.key`."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        spec = spec_of(f)
        if spec is None or not f.init:
            continue
        key = _join(keypath, f.name)
        hint = hints[f.name]
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            yield from schema_rows(hint, key)
            continue
        if f.default is not dataclasses.MISSING:
            default_text = _toml_text(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            default_text = _toml_text(f.default_factory())
        else:
            default_text = "required"
        yield SchemaRow(
            key, _type_text(hint), spec.unit, default_text, spec.range_text(), spec.description
        )
        item = _table_array_item(hint)
        if item is not None:
            yield from schema_rows(item, f"{key}[]")


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_integer(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_boolean(value: object) -> bool:
    return isinstance(value, bool)


def _is_string(value: object) -> bool:
    return isinstance(value, str)


# What a TOML value must be to stand for a field of each scalar type.
_SCALAR_CHECKS: dict[object, Callable[[object], bool]] = {
    float: _is_number,
    int: _is_integer,
    bool: _is_boolean,
    str: _is_string,
}


def _convert(
    hint: object, value: object, *, source: str, key: str, error: type[ConfigError]
) -> object:
    """`value` as the Python value of type `hint`, or `error` saying what was expected."""
    accepts = _SCALAR_CHECKS.get(hint)
    if accepts is not None:
        if not accepts(value):
            raise _wrong_type(hint, value, source=source, key=key, error=error)
        return float(value) if hint is float else value  # type: ignore[arg-type]
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise _wrong_type(hint, value, source=source, key=key, error=error)
        return from_table(hint, value, source=source, keypath=key, error=error)
    if typing.get_origin(hint) is tuple:
        return _convert_array(hint, value, source=source, key=key, error=error)
    raise TypeError(f"no TOML conversion for the field type {hint!r} of '{key}'")


def _convert_array(
    hint: object, value: object, *, source: str, key: str, error: type[ConfigError]
) -> tuple[object, ...]:
    """`value` as a tuple of type `hint` (`tuple[X, ...]` or `tuple[X, Y]`), item by item."""
    args = typing.get_args(hint)
    if not isinstance(value, list):
        raise _wrong_type(hint, value, source=source, key=key, error=error)
    if len(args) == 2 and args[1] is Ellipsis:
        item_types = [args[0]] * len(value)
    elif len(value) == len(args):
        item_types = list(args)
    else:
        raise _wrong_type(hint, value, source=source, key=key, error=error)
    return tuple(
        _convert(t, item, source=source, key=f"{key}[{i}]", error=error)
        for i, (t, item) in enumerate(zip(item_types, value, strict=True))
    )


def _wrong_type(
    hint: object, value: object, *, source: str, key: str, error: type[ConfigError]
) -> ConfigError:
    """The error of a TOML value that is not of the field's type."""
    return error(f"{source}: key '{key}': expected {_type_text(hint)}, got {_toml_text(value)}")


def _table_array_item(hint: object) -> type[object] | None:
    """The item class of an array-of-tables field type `tuple[Item, ...]`, else None."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and len(args) == 2 and args[1] is Ellipsis:
        item = args[0]
        if isinstance(item, type) and dataclasses.is_dataclass(item):
            return item
    return None


def _type_text(hint: object) -> str:
    if hint is float:
        return "number"
    if hint is int:
        return "integer"
    if hint is bool:
        return "boolean"
    if hint is str:
        return "string"
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return "table"
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            inner = args[0]
            if isinstance(inner, type) and dataclasses.is_dataclass(inner):
                return "array of tables"
            return f"array of {_type_text(inner)}"
        return f"array of {len(args)} {_type_text(args[0])}s"
    if isinstance(hint, types.UnionType):
        return " or ".join(_type_text(a) for a in typing.get_args(hint))
    return str(hint)


def _toml_text(value: object) -> str:
    """A value as it would be written in TOML, for messages and the schema document."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return _num(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_text(v) for v in value) + "]"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        inner = ", ".join(
            f"{f.name} = {_toml_text(getattr(value, f.name))}"
            for f in dataclasses.fields(value)
            if f.init
        )
        return "{" + inner + "}"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_text(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _num(value: float) -> str:
    return repr(float(value)) if isinstance(value, float) else str(value)


def _join(keypath: str, key: str) -> str:
    return f"{keypath}.{key}" if keypath else key
