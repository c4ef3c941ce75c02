"""A `pip install .` (not editable: the robot's) ships every package of the source tree."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
IMPORT_NAMES = {"afsmc_hil": "afsmc_hil", "sim_device": "sim_device", "tools": "afsmc_tools"}
IMPORT_NAMES["firmware_protocol"] = "firmware_protocol"


def test_every_package_folder_is_listed_in_pyproject() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(project["tool"]["setuptools"]["packages"])
    found = set()
    for folder, import_name in IMPORT_NAMES.items():
        for init in (REPO / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(REPO / folder).parts
            found.add(".".join((import_name, *parts)))
    assert found - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
