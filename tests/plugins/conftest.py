"""Plugin distributions for the tests, found by importlib.metadata without installing anything.

`plugins.install(name, entry_points)` writes `NAME-VERSION.dist-info` (METADATA and
entry_points.txt) into a folder of the test's own and puts it on sys.path with the folders
that hold the plugins' code, for the test's duration: importlib.metadata then finds the
distribution as if pip had installed it. The registries read the installed plugins again at
their next use after each install and after the test, which forgets the plugin modules it
imported.
"""

from __future__ import annotations

import sys
import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path

import pytest

from afsmc_hil.core.controllers import CONTROLLERS
from afsmc_hil.core.references import REFERENCES
from afsmc_hil.drives import PROTOCOLS

HERE = Path(__file__).resolve().parent
EXAMPLE_DIST = HERE / "example_dist"
"""The example plugin distribution: its pyproject.toml and its package."""
ODD_DIST = HERE / "odd_dist"
"""Plugin objects that are wrong on purpose, and a drive-like class."""
PLUGIN_MODULES = ("afsmc_example_plugins", "afsmc_odd_plugins")
EXAMPLE = "afsmc-example-plugins"
EXAMPLE_VERSION = "0.1.0"


def example_entry_points() -> dict[str, dict[str, str]]:
    """The entry points the example distribution's pyproject.toml declares."""
    project = tomllib.loads((EXAMPLE_DIST / "pyproject.toml").read_text(encoding="utf-8"))
    entry_points: dict[str, dict[str, str]] = project["project"]["entry-points"]
    return entry_points


def forget_plugins() -> None:
    CONTROLLERS.forget_plugins()
    REFERENCES.forget_plugins()
    PROTOCOLS.forget_plugins()
    for module in list(sys.modules):
        if module.partition(".")[0] in PLUGIN_MODULES:
            del sys.modules[module]


class Plugins:
    """Installs plugin distributions for one test."""

    def __init__(self, root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
        self.root = root
        self.monkeypatch = monkeypatch
        self.paths = [str(EXAMPLE_DIST), str(ODD_DIST)]
        for path in self.paths:
            monkeypatch.syspath_prepend(path)

    def install(
        self, name: str, entry_points: Mapping[str, Mapping[str, str]], version: str = "0.1.0"
    ) -> None:
        """A distribution `name` declaring `entry_points` ({group: {name: "module:attr"}})."""
        # A folder per distribution: importlib.metadata caches a folder's listing by its mtime.
        folder = self.root / name
        info = folder / f"{name.replace('-', '_')}-{version}.dist-info"
        info.mkdir(parents=True)
        (info / "METADATA").write_text(
            f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n", encoding="utf-8"
        )
        sections = [
            f"[{group}]\n" + "".join(f"{key} = {value}\n" for key, value in points.items())
            for group, points in entry_points.items()
        ]
        (info / "entry_points.txt").write_text("\n".join(sections), encoding="utf-8")
        self.monkeypatch.syspath_prepend(str(folder))
        self.paths.insert(0, str(folder))
        forget_plugins()

    def install_example(self) -> None:
        self.install(EXAMPLE, example_entry_points(), EXAMPLE_VERSION)

    def pythonpath(self) -> str:
        """PYTHONPATH for a subprocess that is to find the same distributions."""
        return ":".join(self.paths)


@pytest.fixture
def plugins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Plugins]:
    forget_plugins()
    yield Plugins(tmp_path / "site-packages", monkeypatch)
    forget_plugins()
