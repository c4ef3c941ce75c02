"""The compiled build of the control core's hot modules, and whether this install has it.

`make compiled` compiles `COMPILED_MODULES` with mypyc, each into an extension module next to
its source (`odometry.cpython-311-x86_64-linux-gnu.so` beside `odometry.py`); Python then
imports the extension instead of the source. Without a build (no C compiler, or never made)
the same source runs interpreted, with the same results bit for bit
(tests/core/test_compiled_core.py); `make clean-compiled` goes back to it. What the build
gains is in docs/performance.md, "The compiled core".

A build older than its source would run code that is no longer the source's: importing
afsmc_hil refuses it (`check_builds`, called from the package's `__init__`), naming the module
and what to run.
"""

from __future__ import annotations

import importlib.machinery
from pathlib import Path

from afsmc_hil.errors import AfsmcHilError

COMPILED_MODULES = (
    "afsmc_hil.core.fuzzy",
    "afsmc_hil.core.odometry",
    "afsmc_hil.core.controllers.terms",
)
"""The modules `make compiled` compiles: plain functions and classes of floats that run at
every control step (the fuzzy gain, odometry, the sliding-mode terms and the torque map)."""

_ROOT = Path(__file__).resolve().parent.parent


class StaleBuildError(AfsmcHilError, ImportError):
    """A compiled module is older than its source."""


def _source(module: str, root: Path) -> Path:
    return root.joinpath(*module.split(".")).with_suffix(".py")


def builds(module: str, root: Path = _ROOT) -> list[Path]:
    """The builds of `module` for this interpreter (its extension suffixes) beside the
    module's source under `root`."""
    source = _source(module, root)
    candidates = (source.with_suffix(suffix) for suffix in importlib.machinery.EXTENSION_SUFFIXES)
    return [path for path in candidates if path.exists()]


def stale_builds(root: Path = _ROOT, modules: tuple[str, ...] = COMPILED_MODULES) -> list[str]:
    """Each build under `root` of `modules` that is older than its source, as a line that
    names both."""
    stale = []
    for module in modules:
        source = _source(module, root)
        name = source.relative_to(root)
        for build in builds(module, root):
            if not source.exists():
                stale.append(f"{name} is gone but its build {build.name} is not")
            elif source.stat().st_mtime > build.stat().st_mtime:
                stale.append(f"{name} is newer than its build {build.name}")
    return stale


def check_builds(root: Path = _ROOT) -> None:
    """StaleBuildError when a compiled module is older than its source."""
    stale = stale_builds(root)
    if stale:
        raise StaleBuildError(
            "the compiled control core is out of date: "
            + "; ".join(stale)
            + ". Run `make compiled` again, or `make clean-compiled` to run the source"
        )


def compiled_modules(root: Path = _ROOT) -> list[str]:
    """The modules of `COMPILED_MODULES` that have a build beside their source under `root`,
    which Python imports instead of the source (found without importing them)."""
    return [module for module in COMPILED_MODULES if builds(module, root)]


def core_build() -> str:
    """One line for a report: which of the hot modules run compiled."""
    compiled = compiled_modules()
    if not compiled:
        return "control core interpreted (make compiled builds it with mypyc)"
    names = ", ".join(module.rsplit(".", 1)[-1] for module in compiled)
    if len(compiled) == len(COMPILED_MODULES):
        return f"control core compiled with mypyc ({names})"
    return f"control core partly compiled with mypyc ({names} of {len(COMPILED_MODULES)})"
