"""The errors of afsmc_hil, by phase: configuration, and computation on invalid input.

Every error is also a `ValueError`, so callers that only care about "bad value" can catch that;
each message names the file, key or input it is about and what was expected.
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
