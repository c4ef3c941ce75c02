"""Reading TOML: a file or a text parsed, or one error naming the file and what is wrong.

The one place the config files and the scenario files are read as TOML (`afsmc-hil run
--config`, `afsmc-hil demo --scenario`, `afsmc-sim --scenario` all come here), so that a file
that cannot be read is the same one-line `ConfigError` (or the subclass the caller names)
whichever program reads it.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from afsmc_hil.errors import ConfigError


def read_toml(path: Path, *, what: str, error: type[ConfigError] = ConfigError) -> dict[str, Any]:
    """The parsed TOML of the file `path`, `what` the file is for (the words "the scenario",
    say) in the message of the `error` raised when it cannot be read or parsed."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise error(
            f"{path}: not UTF-8 text, as TOML must be (byte {exc.start}: {exc.reason})"
        ) from None
    return parse_toml(text, source=str(path), error=error)


def parse_toml(text: str, *, source: str, error: type[ConfigError] = ConfigError) -> dict[str, Any]:
    """The parsed TOML `text` read from `source`, or an `error` naming `source`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        # tomllib reads nested arrays and inline tables by recursion: past a few hundred levels
        # (`a = [[[[...`) it runs out of stack. No config or scenario nests more than three.
        raise error(
            f"{source}: nested too deeply to read: arrays or inline tables inside one another, "
            "beyond the few hundred levels the TOML reader takes"
        ) from None
