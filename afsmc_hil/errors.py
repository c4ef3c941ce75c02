"""The base of afsmc_hil's errors, and the errors that many of its modules raise.

Every error class of afsmc_hil and of the emulator (sim_device) derives from `AfsmcHilError`, so
a command line maps them in two clauses: a `ConfigError` (exit 2, found before anything touches
the bus) and any other `AfsmcHilError` (exit 1). The rule for where a class lives: here
when several modules raise it (configuration, scenario, non-finite input); otherwise in the
module whose work raises it, derived from `AfsmcHilError` (`transport.TransportError`,
`log_sink.LogSinkError`, `sweep.SweepBroken`, ...). Each also keeps the built-in base that its
callers catch: a bad value is a `ValueError`, a failed bus or link an `OSError`, a run log that
could not be finished a `RuntimeError`. Each message names the file, key or input it is about
and what was expected. An interrupt (a `KeyboardInterrupt` subclass) is not an error.
"""

from __future__ import annotations


class AfsmcHilError(Exception):
    """Base class of the errors raised by afsmc_hil."""


class ConfigError(AfsmcHilError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


class ScenarioError(ConfigError):
    """A scenario cannot be found or its file does not match the scenario schema."""


class NonFiniteInputError(AfsmcHilError, ValueError):
    """A computation was given NaN or infinity; the message names the input."""
