"""The analysis tool's errors, by what the command line does with them."""

from __future__ import annotations


class AnalysisError(Exception):
    """An operation on a readable log failed (exit 1)."""


class UnreadableLog(AnalysisError):
    """The input is not an MCAP file, or not one written by afsmc-hil (exit 2)."""
