"""The report's figures: each line on an axis labelled with its unit."""

from __future__ import annotations

from pathlib import Path

import pytest
from matplotlib.figure import Figure

from afsmc_hil.runlog import TOPIC_CONTROLLER
from tests.analyze.conftest import demo
from tools.analyze import plots
from tools.analyze.run_log import read_run_log


def test_the_kanayama_internals_are_drawn_on_the_axes_of_their_units(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    record = demo(tmp_path, "kanayama", 0.5)
    drawn: list[Figure] = []

    def keep(fig: Figure, path: Path) -> Path:
        drawn.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    plots.internals(read_run_log(Path(record["log"]), topics=(TOPIC_CONTROLLER,)), tmp_path)
    axis_of = {line.get_label(): ax.get_ylabel() for ax in drawn[0].axes for line in ax.get_lines()}
    assert axis_of == {
        "x_e_m": "[m]",
        "y_e_m": "[m]",
        "theta_e_rad": "[rad]",
        "v_c_m_s": "[m/s]",
        "w_c_rad_s": "[rad/s]",
    }
