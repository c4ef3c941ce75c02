"""The bring-up tool's errors: a failed operation (exit 1), bad usage (exit 2), a silent driver."""

from __future__ import annotations


class BringupError(Exception):
    """An operation failed: the message is the one line the tool prints."""


class UsageError(BringupError):
    """The command line asks for something invalid (a value out of range, a missing --yes)."""


class DriverTimeout(BringupError):
    """A driver did not answer in time; the message names the node and what was asked."""

    def __init__(self, node_id: int, what: str, timeout_s: float) -> None:
        self.node_id = node_id
        self.what = what
        self.timeout_s = timeout_s
        super().__init__(f"node {node_id} did not answer {what} within {timeout_s:g} s")
