"""`afsmc-hil run`, the daemon on a robot, imports nothing of the emulator (`sim_device`)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

_RUN_AND_LIST_MODULES = """
import json, sys
from afsmc_hil.cli import main
code = main(["run", "--config", sys.argv[1]])
print(json.dumps(sorted(sys.modules)))
sys.exit(code)
"""


def _run(config: Path) -> tuple[int, list[str], str]:
    """`afsmc-hil run --config CONFIG` in a fresh interpreter: its exit code, the modules it
    had imported by the end, and its stderr."""
    out = subprocess.run(
        [sys.executable, "-c", _RUN_AND_LIST_MODULES, str(config)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=config.parent,
    )
    modules: list[str] = json.loads(out.stdout.splitlines()[-1])
    return out.returncode, modules, out.stderr


def _emulator_modules(modules: list[str]) -> list[str]:
    return [name for name in modules if name.split(".", 1)[0] == "sim_device"]


def test_a_run_refused_for_its_configuration_imports_no_emulator(tmp_path: Path) -> None:
    code, modules, stderr = _run(tmp_path / "missing.toml")
    assert code == 2, stderr
    assert "missing.toml" in stderr
    assert "afsmc_hil.cli.run" in modules
    assert _emulator_modules(modules) == []


def test_a_run_that_opens_the_bus_and_finds_no_drivers_imports_no_emulator(
    tmp_path: Path,
) -> None:
    config = tmp_path / "robot.toml"
    config.write_text(
        'scenario = "paper-circle"\n'
        '[bus]\ninterface = "virtual"\nchannel = "no-drivers-here"\n'
        "[log]\nenabled = false\n"
        "[safety]\nconnect_timeout_s = 0.05\n",
        encoding="utf-8",
    )
    code, modules, stderr = _run(config)
    assert code == 1, stderr
    assert "driver not found" in stderr
    assert "can.interfaces.virtual" in modules
    assert _emulator_modules(modules) == []
