"""Fixtures shared by the protocol tests: the DBC loaded by cantools and the golden vectors."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import cantools
import pytest

from firmware_protocol.files import DBC_PATH, VECTORS_DIR
from firmware_protocol.ids import NODE_BASES


@pytest.fixture(scope="session")
def dbc() -> Any:
    """The DBC as cantools reads it (strict: overlapping signals would fail to load)."""
    return cantools.database.load_file(str(DBC_PATH), strict=True)


@pytest.fixture(scope="session")
def dbc_message(dbc: Any) -> Callable[[str], Any]:
    """Protocol name -> the DBC message with its layout (node 1's for per-driver messages)."""

    def lookup(name: str) -> Any:
        return dbc.get_message_by_name(f"{name}_1" if name in NODE_BASES else name)

    return lookup


@pytest.fixture(scope="session")
def vectors() -> list[dict[str, Any]]:
    """Every golden vector of every vectors/*.json file."""
    entries: list[dict[str, Any]] = []
    for path in sorted(VECTORS_DIR.glob("*.json")):
        entries += json.loads(path.read_text(encoding="utf-8"))
    assert entries, f"no vectors in {VECTORS_DIR}"
    return entries
