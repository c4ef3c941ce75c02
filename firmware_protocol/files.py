"""Where the protocol's data files sit in the installed package (paths only, nothing is read)."""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
DBC_PATH = PACKAGE_DIR / "afsmc_drive.dbc"
"""The frame layouts, the source of truth."""
SPEC_PATH = PACKAGE_DIR / "PROTOCOL.md"
"""The specification."""
VECTORS_DIR = PACKAGE_DIR / "vectors"
"""The golden vectors, ``*.json``."""
C_DIR = PACKAGE_DIR / "c"
"""C for firmware: generated codec, E2E and serial framing, vector harness."""
