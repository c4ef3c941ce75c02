"""The drivers' non-volatile memory: their writable parameters, one JSON file per driver.

A driver reads its flash at boot and writes it on SAVE_PARAMETERS. `FileFlash` keeps the
parameters in `<flash_dir>/<name>.json`, written to a temporary file of its own, synced to disk
and renamed over the old one (the folder synced after), so a save cut short, by a crash or a
power loss, leaves the previous parameters intact or the new ones whole, and two emulators saving
to one flash at once leave one whole file (the last renamed); `MemoryFlash` keeps them for the
life of the emulator only (no flash directory given). The file holds parameter names and values:

    {"format": "afsmc-sim driver flash 1", "parameters": {"node_id": 1, "torque_limit_nm": 0.5}}

`decode_flash` checks what was read: UTF-8 JSON, an object of exactly these two keys, and every
parameter a writable one whose value passes the parameter table of firmware_protocol. Whatever
else a file holds (other bytes, other types, unknown keys, numbers out of range or too large for
a float) is a FlashError, never another exception: a driver whose stored parameters do not pass
boots with its defaults and reports FAULT PARAMETERS.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Protocol

from afsmc_hil.errors import AfsmcHilError
from firmware_protocol import PARAMETERS, ParamId, RangeError

logger = logging.getLogger(__name__)

FLASH_FORMAT = "afsmc-sim driver flash 1"

ParamValues = dict[ParamId, int | float]
"""Writable parameters by id, as a driver holds them."""

_WRITABLE = {spec.name: spec for spec in PARAMETERS.values() if not spec.read_only}
_DOCUMENT_KEYS = frozenset({"format", "parameters"})


class FlashError(AfsmcHilError, ValueError):
    """Stored parameters that cannot be used; the message names the file and the key."""


class Flash(Protocol):
    """Where one driver keeps its parameters across reboots."""

    def load(self) -> ParamValues | None:
        """The stored parameters; None when nothing was ever saved. FlashError if invalid."""
        ...

    def save(self, values: Mapping[ParamId, int | float]) -> None:
        """Store `values`; OSError when the memory cannot be written."""
        ...


class MemoryFlash:
    """Parameters kept in memory: they survive a REBOOT, not a restart of the emulator."""

    def __init__(self) -> None:
        self._values: ParamValues | None = None

    def load(self) -> ParamValues | None:
        return None if self._values is None else dict(self._values)

    def save(self, values: Mapping[ParamId, int | float]) -> None:
        self._values = dict(values)


class FileFlash:
    """Parameters kept in a JSON file, so they survive a restart of the emulator."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def load(self) -> ParamValues | None:
        try:
            content = self.path.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise FlashError(f"{self.path}: cannot read the flash: {exc.strerror}") from None
        return decode_flash(content, source=str(self.path))

    def save(self, values: Mapping[ParamId, int | float]) -> None:
        document = {"format": FLASH_FORMAT, "parameters": encode_parameters(values)}
        text = json.dumps(document, indent=2) + "\n"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # A temporary file of this save's own: two emulators saving to one flash at once
        # would otherwise write into the same one and rename each other's half-written file.
        partial = self.path.with_name(f"{self.path.name}.{uuid.uuid4().hex}.partial")
        try:
            with partial.open("x", encoding="utf-8") as file:
                file.write(text)
                # On disk before the rename: after a power loss the renamed file could be
                # empty (ext4, XFS), the old parameters gone and the new ones never there.
                file.flush()
                os.fsync(file.fileno())
            os.replace(partial, self.path)
            _sync_directory(self.path.parent)  # the rename itself, so the save is durable
        except BaseException as exc:
            with contextlib.suppress(OSError):
                partial.unlink()
            if isinstance(exc, OSError):
                # The driver answers with FAULT PARAMETERS only: say here which file and why.
                logger.warning(
                    "afsmc-sim: warning: %s: cannot save the parameters (%s); the driver goes to "
                    "FAULT PARAMETERS and keeps them in RAM",
                    self.path,
                    exc.strerror or exc,
                )
            raise


def _sync_directory(folder: Path) -> None:
    descriptor = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def encode_parameters(values: Mapping[ParamId, int | float]) -> dict[str, int | float]:
    """Parameter name -> value, in id order, for the flash file."""
    return {PARAMETERS[param_id].name: values[param_id] for param_id in sorted(values)}


def decode_flash(content: bytes, *, source: str) -> ParamValues:
    """The writable parameters a flash file's bytes hold; FlashError naming `source` if invalid."""
    try:
        document = json.loads(content.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise FlashError(f"{source}: not UTF-8 text (byte {exc.start})") from None
    except RecursionError:
        raise FlashError(f"{source}: not valid JSON: nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, or an integer of more digits than Python reads
        raise FlashError(f"{source}: not valid JSON: {exc}") from None
    if not isinstance(document, dict) or document.get("format") != FLASH_FORMAT:
        raise FlashError(f"{source}: not a flash file of format {FLASH_FORMAT!r}")
    unknown = sorted(set(document) - _DOCUMENT_KEYS)
    if unknown:
        raise FlashError(f"{source}: {unknown[0]!r} is not a key of a flash file")
    return decode_parameters(document.get("parameters"), source=source)


def decode_parameters(table: object, *, source: str) -> ParamValues:
    """The writable parameters of a flash file's `parameters` table, each checked.

    A parameter the table does not hold is left out (the driver keeps its default for it).
    """
    if not isinstance(table, dict):
        raise FlashError(f"{source}: 'parameters' is not a table")
    values: ParamValues = {}
    for name, value in table.items():
        spec = _WRITABLE.get(name)
        if spec is None:
            raise FlashError(f"{source}: '{name}' is not a writable parameter")
        try:
            values[spec.param_id] = spec.check(value)
        except RangeError as exc:
            raise FlashError(f"{source}: {exc}") from None
    return values
