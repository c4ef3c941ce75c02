"""The compiled control core (`make compiled`, afsmc_hil/compiled.py): the same results as the
source bit for bit, built where `make test-compiled` says it is, and never run older than its
source."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import math
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

import afsmc_hil
from afsmc_hil.compiled import (
    COMPILED_MODULES,
    StaleBuildError,
    check_builds,
    compiled_modules,
    stale_builds,
)
from afsmc_hil.core import fuzzy, odometry
from afsmc_hil.core.controllers import terms
from afsmc_hil.core.references import ReferenceSample
from afsmc_hil.core.robot import RobotParams, RobotState

ROOT = Path(afsmc_hil.__file__).resolve().parent.parent
SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]


def needs_build(module: str) -> pytest.MarkDecorator:
    """Skip unless `module` has a build (`make compiled`): else there is nothing to compare."""
    return pytest.mark.skipif(
        module not in compiled_modules(), reason=f"{module} is not compiled (make compiled)"
    )


def _source_module(name: str) -> ModuleType:
    """`name` loaded from its .py source under a name of its own, beside a compiled build."""
    path = ROOT.joinpath(*name.split(".")).with_suffix(".py")
    loader = importlib.machinery.SourceFileLoader(f"source_of_{name.replace('.', '_')}", str(path))
    spec = importlib.util.spec_from_loader(loader.name, loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def bits(values: tuple[float | bool, ...]) -> tuple[bytes | bool, ...]:
    """Each float's IEEE bits (so that -0.0 and 0.0 differ, and NaN equals NaN)."""
    return tuple(v if isinstance(v, bool) else struct.pack("<d", v) for v in values)


def test_make_test_compiled_runs_the_compiled_core() -> None:
    if os.environ.get("AFSMC_EXPECT_COMPILED") != "1":
        pytest.skip("run by make test-compiled, which builds the core first")
    assert compiled_modules() == list(COMPILED_MODULES)
    for module in (fuzzy, odometry, terms):
        assert module.__file__ is not None and module.__file__.endswith(SUFFIX), module.__file__


finite = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)
unit = st.floats(allow_nan=False, allow_infinity=False, min_value=-3.0, max_value=3.0)


@needs_build("afsmc_hil.core.fuzzy")
@given(unit, unit)
@example(-0.0, -0.0)
@example(0.5, -0.5)
def test_the_compiled_fuzzy_gain_is_the_sources(error: float, error_rate: float) -> None:
    source = _source_module("afsmc_hil.core.fuzzy")
    assert bits((fuzzy.fuzzy_gain(error, error_rate),)) == bits(
        (source.fuzzy_gain(error, error_rate),)
    )


@needs_build("afsmc_hil.core.controllers.terms")
@given(st.tuples(*[finite] * 5), st.tuples(*[finite] * 7), finite, finite)
def test_the_compiled_surfaces_and_torques_are_the_sources(
    state: tuple[float, ...], reference: tuple[float, ...], dv: float, dw: float
) -> None:
    source = _source_module("afsmc_hil.core.controllers.terms")
    s, r = RobotState(*state), ReferenceSample(*reference)
    assert bits(terms.surfaces(0.02, 6.0, s, r)) == bits(source.surfaces(0.02, 6.0, s, r))
    robot = RobotParams()
    compiled_map, source_map = terms.TorqueMap(robot), source.TorqueMap(robot)
    v, w = state[3], state[4]
    assert bits(compiled_map.torques(dv, dw, v, w)) == bits(source_map.torques(dv, dw, v, w))


@needs_build("afsmc_hil.core.odometry")
@given(
    st.lists(
        st.tuples(
            st.integers(-(2**31), 2**31 - 1),
            st.integers(-(2**31), 2**31 - 1),
            st.floats(min_value=-40.0, max_value=40.0),
            st.floats(min_value=-40.0, max_value=40.0),
        ),
        min_size=1,
        max_size=20,
    )
)
@example([(0, 0, 0.0, 0.0), (2**31 - 1, -(2**31), 32.767, -32.767), (5, -5, 1.0, -1.0)])
def test_compiled_odometry_is_the_sources(samples: list[tuple[int, int, float, float]]) -> None:
    source = _source_module("afsmc_hil.core.odometry")
    robot = RobotParams()
    compiled_odometry = odometry.Odometry(robot, 0.2, 0.1, 0.0)
    source_odometry = source.Odometry(robot, 0.2, 0.1, 0.0)
    for right, left, speed_right, speed_left in samples:
        got = compiled_odometry.update(right, left, 0.005, speed_right, speed_left)
        want = source_odometry.update(right, left, 0.005, speed_right, speed_left)
        assert bits(got) == bits(want)
    assert math.isfinite(sum(compiled_odometry.state))


def _tree_with_build(root: Path, build_first: bool) -> Path:
    """A copy of odometry.py under `root` with a (dummy) build beside it, the build written
    before the source when `build_first`, else after."""
    core = root / "afsmc_hil" / "core"
    core.mkdir(parents=True)
    source, build = core / "odometry.py", core / f"odometry{SUFFIX}"
    first, second = (build, source) if build_first else (source, build)
    first.write_bytes(b"")
    os.utime(first, (1_000_000_000, 1_000_000_000))
    second.write_bytes(b"")
    return build


def test_a_build_older_than_its_source_is_found_and_refused(tmp_path: Path) -> None:
    build = _tree_with_build(tmp_path, build_first=True)
    stale = stale_builds(tmp_path)
    assert stale == [f"afsmc_hil/core/odometry.py is newer than its build {build.name}"]
    with pytest.raises(StaleBuildError, match=r"odometry\.py is newer.*make compiled"):
        check_builds(tmp_path)


def test_a_build_newer_than_its_source_is_taken(tmp_path: Path) -> None:
    _tree_with_build(tmp_path, build_first=False)
    assert stale_builds(tmp_path) == []
    check_builds(tmp_path)


def test_importing_afsmc_hil_refuses_a_stale_build(tmp_path: Path) -> None:
    """The package's own import refuses it, before any of the stale code can run. The copy
    is all there is (-S: no site-packages, so not the editable install's finder either)."""
    package = tmp_path / "afsmc_hil"
    _tree_with_build(tmp_path, build_first=True)
    for name in ("__init__.py", "compiled.py", "errors.py"):
        shutil.copy2(ROOT / "afsmc_hil" / name, package / name)
    done = subprocess.run(
        [sys.executable, "-S", "-c", "import afsmc_hil"],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode != 0
    assert "StaleBuildError: the compiled control core is out of date" in done.stderr
    assert "afsmc_hil/core/odometry.py is newer than its build" in done.stderr


def test_the_makefile_compiles_the_modules_afsmc_hil_checks() -> None:
    """`make compiled` builds what afsmc_hil.compiled lists, checks for staleness and reports:
    the two lists are one."""
    line = next(
        line
        for line in (ROOT / "Makefile").read_text().splitlines()
        if line.startswith("COMPILED :=")
    )
    built = [path.removesuffix(".py").replace("/", ".") for path in line.split(":=")[1].split()]
    assert built == list(COMPILED_MODULES)
