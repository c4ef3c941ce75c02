"""Plugins: controllers, references and drive protocols that other distributions install.

A distribution extends afsmc-hil the way python-can's `can.interface` group does: it declares an
entry point in one of the groups below. The entry point's name is the name a scenario, a daemon
config or a CLI selects the class by; its object is the class.

    afsmc_hil.controllers   a `Controller` subclass     `controller.type`, `--controller`
    afsmc_hil.references    a `Reference` subclass      `reference.type`
    afsmc_hil.drives        a `DrivePair` class         `drives.protocol`

`PluginRegistry` is the name-to-class table of one group: the built-in classes, then the
plugins. It reads the installed distributions' metadata once, on its first use (a few
milliseconds: no plugin is imported then), which is when a plugin that takes a built-in's name,
or the name of another distribution's plugin, is refused. It imports a plugin on the first
lookup of its name and checks what it finds. Anything wrong with a plugin is a `PluginError`: a
`ConfigError` naming the distribution, the entry point and what is wrong, never a traceback of
the plugin's (the CLIs print it as one line and exit 2).

This module is the only one that reads distributions' metadata or imports their modules; the
classes it hands out are pure (their own docs say what each must do).
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import typing
from collections.abc import Callable, Iterator, Mapping
from importlib.metadata import EntryPoint, entry_points
from types import MappingProxyType
from typing import Any, Generic, Protocol, TypeVar

from afsmc_hil.config.schema import spec_of
from afsmc_hil.errors import ConfigError

T = TypeVar("T")

CONTROLLER_GROUP = "afsmc_hil.controllers"
REFERENCE_GROUP = "afsmc_hil.references"
DRIVE_GROUP = "afsmc_hil.drives"

NAME_PATTERN = re.compile(r"[a-z][a-z0-9_-]*")
"""What a plugin's name may be: a bare TOML key and one word on a command line (lower case)."""

Check = Callable[[type[Any]], str | None]
"""A group's own check of a plugin class: what is wrong with it, or None."""


class PluginError(ConfigError):
    """An installed plugin cannot be used: its name, its import or its class is wrong."""


class PluginRegistry(Mapping[str, type[T]], Generic[T]):
    """The classes of one kind by name: the built-ins, then those of the entry-point group.

    A lookup of a built-in name imports no plugin; iterating gives the built-in names, then
    the plugins' (from their metadata, without importing them). `forget_plugins` makes the
    next use read the metadata again (a test that installs a plugin for its own duration).
    """

    def __init__(
        self,
        group: str,
        builtins: Mapping[str, type[T]],
        base_class: type,
        *,
        what: str,
        name_attribute: str = "name",
        check: Check | None = None,
    ) -> None:
        """`base_class` is the class every plugin must subclass, or a `typing.Protocol` whose
        methods and class variables it must have; `what` names the kind in messages
        ("controller"); each plugin class's `name_attribute` must equal its entry point's name;
        `check` is the group's own check of a class."""
        self.group = group
        self.builtins: Mapping[str, type[T]] = MappingProxyType(dict(builtins))
        self.base_class = base_class
        self.what = what
        self.name_attribute = name_attribute
        self.check = check
        self._entry_points: dict[str, EntryPoint] | None = None
        self._loaded: dict[str, type[T]] = {}

    def plugin_names(self) -> tuple[str, ...]:
        """The names the installed plugins register, in the order the metadata lists them."""
        return tuple(self._plugins())

    def origin(self, name: str) -> str:
        """Where the class of `name` comes from, for messages: "built in" or the distribution."""
        if name in self.builtins:
            return "built in"
        return _distribution_text(self._plugins()[name])

    def choices_text(self, quote: Callable[[str], str] = repr) -> str:
        """The names, for a message about one that is not among them: the built-ins, then
        each plugin with the distribution it comes from."""
        builtins = ", ".join(quote(name) for name in self.builtins)
        plugins = [f"{quote(name)} (from {self.origin(name)})" for name in self._plugins()]
        if not plugins:
            return builtins
        return f"{builtins} (built in), {', '.join(plugins)}"

    def forget_plugins(self) -> None:
        """Read the installed plugins again at the next use."""
        self._entry_points = None
        self._loaded = {}

    def __getitem__(self, name: str) -> type[T]:
        plugins = self._plugins()
        builtin = self.builtins.get(name)
        if builtin is not None:
            return builtin
        loaded = self._loaded.get(name)
        if loaded is None:
            loaded = _load(plugins[name], self)
            self._loaded[name] = loaded
        return loaded

    def __contains__(self, name: object) -> bool:
        plugins = self._plugins()
        return isinstance(name, str) and (name in self.builtins or name in plugins)

    def __iter__(self) -> Iterator[str]:
        plugins = self._plugins()
        yield from self.builtins
        yield from plugins

    def __len__(self) -> int:
        return len(self.builtins) + len(self._plugins())

    def __repr__(self) -> str:
        return f"PluginRegistry({self.group!r}, builtins={list(self.builtins)!r})"

    def _plugins(self) -> dict[str, EntryPoint]:
        if self._entry_points is None:
            self._entry_points = _scan(self)
        return self._entry_points


def load_entry_points(
    group: str,
    table: Mapping[str, type[T]],
    base_class: type,
    *,
    what: str = "plugin",
    name_attribute: str = "name",
    check: Check | None = None,
) -> dict[str, type[T]]:
    """Every class the installed distributions register in `group`, by name, imported and
    checked now: the eager form of `PluginRegistry(group, table, ...)`, for a caller that keeps
    a plain dict. A name in `table` (the built-ins) is refused, as anything wrong with a plugin
    is: a `PluginError` naming the distribution, the entry point and what is wrong."""
    registry: PluginRegistry[T] = PluginRegistry(
        group, table, base_class, what=what, name_attribute=name_attribute, check=check
    )
    return {name: registry[name] for name in registry.plugin_names()}


def _scan(registry: PluginRegistry[Any]) -> dict[str, EntryPoint]:
    """The entry points of the registry's group by name, their names checked."""
    found: dict[str, EntryPoint] = {}
    try:
        listed = list(entry_points(group=registry.group))
    except Exception as exc:  # a distribution's metadata that cannot be parsed
        raise PluginError(
            f"cannot read the entry points of group {registry.group}: {type(exc).__name__}: {exc}"
        ) from exc
    for ep in listed:
        where = _where(ep)
        if not NAME_PATTERN.fullmatch(ep.name):
            raise PluginError(
                f"{where}: the name {ep.name!r} is not one a scenario can give: expected lower-"
                "case letters, digits, '-' and '_', starting with a letter"
            )
        builtin = registry.builtins.get(ep.name)
        if builtin is not None:
            raise PluginError(
                f"{where}: {ep.name!r} is the name of the built-in {registry.what} "
                f"{_qualified(builtin)}; a plugin cannot replace a built-in: give it another name"
            )
        other = found.get(ep.name)
        if other is not None:
            raise PluginError(
                f"{where}: {ep.name!r} is also the {registry.what} of {_where(other)}; "
                "one of them must take another name"
            )
        found[ep.name] = ep
    return found


def _load(ep: EntryPoint, registry: PluginRegistry[T]) -> type[T]:
    """The class of one entry point, imported and checked."""
    try:
        obj = ep.load()
    except Exception as exc:  # whatever the plugin's module raises on import
        raise PluginError(
            f"{_where(ep)}: cannot import {ep.value}: {type(exc).__name__}: {exc}"
        ) from exc
    problem = class_problem(obj, ep.name, registry.base_class, registry.name_attribute)
    if problem is None and registry.check is not None:
        problem = registry.check(obj)
    if problem is not None:
        raise PluginError(f"{_where(ep)}: {problem}")
    return typing.cast(type[T], obj)


def class_problem(obj: object, name: str, base_class: type, name_attribute: str) -> str | None:
    """What makes `obj` unfit to be the plugin `name` of a group of `base_class`, or None:
    it must be a class, a concrete subclass of `base_class` (or have the methods and class
    variables of a `typing.Protocol`) and have `name_attribute` equal to `name`."""
    if not isinstance(obj, type):
        return f"the entry point's object is a {type(obj).__name__}, not a class"
    what = _qualified(obj)
    if Protocol in base_class.__bases__:
        missing = [m for m in _protocol_members(base_class) if not hasattr(obj, m)]
        if missing:
            return f"{what} lacks {', '.join(missing)} of the protocol {_qualified(base_class)}"
    elif not issubclass(obj, base_class):
        return f"{what} is not a subclass of {_qualified(base_class)}"
    if inspect.isabstract(obj):
        abstract = sorted(getattr(obj, "__abstractmethods__", ()))
        return f"{what} does not implement the abstract {', '.join(abstract)}"
    declared = getattr(obj, name_attribute, None)
    if declared != name:
        return (
            f"{what}.{name_attribute} is {declared!r}; it must be the entry point's name, {name!r}"
        )
    return None


def parameter_class_problem(cls: object) -> str | None:
    """What keeps `cls` from being read from a TOML table as the built-in parameter classes
    are (`afsmc_hil.config.schema.from_table`), or None. It must be a dataclass whose every init
    field is declared with `param(...)`, `required(...)` or a `section(...)` and holds a number, an
    integer, a boolean, a string, an array of those or a nested parameter class."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        return f"{_shown(cls)} is not a dataclass"
    try:
        hints = typing.get_type_hints(cls)
    except Exception as exc:  # a name in an annotation that does not resolve
        return f"the field types of {_qualified(cls)} do not resolve: {type(exc).__name__}: {exc}"
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        where = f"field {_qualified(cls)}.{f.name}"
        if spec_of(f) is None:
            return f"{where} is not declared with param(...), required(...) or section(...)"
        problem = _type_problem(hints[f.name])
        if problem is not None:
            return f"{where}: {problem}"
    return None


def _type_problem(hint: object) -> str | None:
    if hint in (float, int, bool, str):
        return None
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return parameter_class_problem(hint)
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        items = args[:1] if len(args) == 2 and args[1] is Ellipsis else args
        for item in items:
            problem = _type_problem(item)
            if problem is not None:
                return problem
        return None
    return (
        f"the type {hint!r} is not one a TOML value is read as (float, int, bool, str, "
        "a tuple of them or a parameter dataclass)"
    )


def _protocol_members(protocol: type) -> list[str]:
    """The public methods and class variables a `typing.Protocol` declares, its bases' too."""
    members: dict[str, None] = {}
    for base in protocol.__mro__:
        if base in (object, Protocol, Generic):
            continue
        for name, annotation in vars(base).get("__annotations__", {}).items():
            if "ClassVar" in str(annotation) and not name.startswith("_"):
                members[name] = None
        for name, value in vars(base).items():
            if callable(value) and not name.startswith("_"):
                members[name] = None
    return list(members)


def _where(ep: EntryPoint) -> str:
    return (
        f"plugin {ep.name!r} of {_distribution_text(ep)} "
        f"(entry point {ep.name} = {ep.value} in group {ep.group})"
    )


def _distribution_text(ep: EntryPoint) -> str:
    dist = ep.dist
    if dist is None:
        return "an unknown distribution"
    return f"distribution {dist.name} {dist.version}"


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _shown(obj: object) -> str:
    return _qualified(obj) if isinstance(obj, type) else repr(obj)
