from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tests.analyze.conftest import analyze


def test_a_truncated_log_is_read_up_to_its_last_chunk_and_the_loss_reported(
    short_afsmc: dict[str, Any], tmp_path: Path
) -> None:
    data = Path(short_afsmc["log"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    code, out, err = analyze("report", str(cut), "--out", str(tmp_path / "r"), "--json")
    assert code == 0
    assert "incomplete file" in err and "bytes lost" in err and " s of messages" in err
    record = json.loads(out)
    assert record["complete"] is False
    assert 0 < record["timing"]["cycles"] < short_afsmc["timing"]["cycles"]


def test_a_file_that_is_not_mcap_is_refused_in_one_line_with_exit_2(tmp_path: Path) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("not a log\n")
    code, _, err = analyze("info", str(path))
    assert code == 2 and err.count("\n") == 1 and "not an MCAP file" in err


def test_an_mcap_file_from_another_project_is_refused_with_exit_2(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="other")
        w.finish()  # type: ignore[no-untyped-call]
    code, _, err = analyze("info", str(path))
    assert code == 2 and "not an afsmc-hil run log" in err


def test_a_missing_file_is_refused_with_exit_2(tmp_path: Path) -> None:
    code, _, err = analyze("info", str(tmp_path / "absent.mcap"))
    assert code == 2 and "absent.mcap" in err
