from __future__ import annotations

from typing import Any

import pytest

from tests.helpers.analyze_cli import analyze
from tools.analyze_cli import main


def test_check_passes_when_every_bound_holds(short_afsmc: dict[str, Any]) -> None:
    rmse = short_afsmc["metrics"]["rmse_m"]
    code, out, _ = analyze(
        "check", short_afsmc["log"], "--max-rmse-m", str(rmse * 1.01), "--max-jitter-p99-us", "1"
    )
    assert code == 0
    assert out.count("\n") == 2 and "FAIL" not in out


def test_check_fails_on_the_bound_that_does_not_hold(short_afsmc: dict[str, Any]) -> None:
    rmse = short_afsmc["metrics"]["rmse_m"]
    code, out, _ = analyze(
        "check", short_afsmc["log"], "--max-rmse-m", str(rmse * 0.99), "--max-jitter-p99-us", "1"
    )
    assert code == 1
    lines = out.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("FAIL rmse_m") and lines[1].startswith("ok")


def test_check_fails_a_settling_bound_on_a_run_too_short_to_settle(
    short_afsmc: dict[str, Any],
) -> None:
    code, out, _ = analyze("check", short_afsmc["log"], "--max-steady-error-m", "1")
    assert code == 1 and "steady_max_error_m = none" in out


def test_check_without_a_bound_is_a_usage_error(short_afsmc: dict[str, Any]) -> None:
    code, _, err = analyze("check", short_afsmc["log"])
    assert code == 2 and "bound" in err


@pytest.mark.parametrize(
    ("value", "says"),
    [
        ("nan", "argument --max-rmse-m: nan is not a number: no figure is below it"),
        ("-0.1", "argument --max-rmse-m: -0.1 is below 0, where no figure can be"),
        ("abc", "argument --max-rmse-m: 'abc' is not a number"),
    ],
)
def test_a_bound_no_figure_can_meet_is_a_usage_error(
    short_afsmc: dict[str, Any], value: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["check", short_afsmc["log"], "--max-rmse-m", value])
    assert exit_.value.code == 2
    assert says in capsys.readouterr().err
