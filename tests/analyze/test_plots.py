"""The report's figures: each line on an axis labelled with its unit, titles that fit."""

from __future__ import annotations

from pathlib import Path

import pytest
from matplotlib.figure import Figure

from afsmc_hil.runlog import TOPIC_CONTROLLER
from tests.helpers.demo_cli import demo
from tools.analyze import plots
from tools.analyze.run_log import read_run_log


def _kanayama_internals(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Figure:
    """The internals figure of a short Kanayama run, as drawn before it is saved."""
    record = demo(tmp_path, "kanayama", 0.5)
    drawn: list[Figure] = []

    def keep(fig: Figure, path: Path) -> Path:
        drawn.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    plots.internals(read_run_log(Path(record["log"]), topics=(TOPIC_CONTROLLER,)), tmp_path)
    return drawn[0]


def test_the_kanayama_internals_are_drawn_on_the_axes_of_their_units(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fig = _kanayama_internals(tmp_path, monkeypatch)
    axis_of = {line.get_label(): ax.get_ylabel() for ax in fig.axes for line in ax.get_lines()}
    assert axis_of == {
        "x_e_m": "[m]",
        "y_e_m": "[m]",
        "theta_e_rad": "[rad]",
        "v_c_m_s": "[m/s]",
        "w_c_rad_s": "[rad/s]",
    }


def test_the_kanayama_internals_are_not_titled_sliding_variables(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Its internals are tracking errors and velocity commands: it has no sliding surface.
    fig = _kanayama_internals(tmp_path, monkeypatch)
    assert fig.axes[0].get_title() == "kanayama internals"
