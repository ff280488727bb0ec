"""The soak's table (``soak.md``, ``stewart-hil soak --table``): cells from soak.json only."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.cli import main
from hil.errors import EXIT_OK, EXIT_USAGE
from lab.soak import report as soakreport

PART = {"part": "wall-follow", "backend": "can", "clock": "wall", "rate_hz": 50.0, "ticks": 100,
        "duration_s": 2.0, "late_p50_ms": 0.02, "late_p99_ms": 0.3, "late_max_ms": 7.0,
        "overruns": 1, "limit_violations": 0, "exit_code": 0, "max_err_mm": 1.234,
        "rss_start_mb": 200.0, "rss_end_mb": 200.5, "rss_peak_mb": 201.0,
        "wire": {"ticks": 100, "matched": 100, "lost": 0, "duplicated": 0, "wrong": 0, "ok": True},
        "host_stops": [{"after_s": 1.2, "host_stall_ms": 40.0, "fault": "x"}], "segments": 2}


def test_a_row_says_what_the_part_measured() -> None:
    text = soakreport.table([PART])
    head, rule, row = text.splitlines()
    assert head.count("|") == rule.count("|") == row.count("|") == 12
    assert "| wall-follow | can, wall clock, 50 Hz, MAVLink feed" in row
    assert "| 100 | 2 s | 0.020 / 0.300 / 7.0 ms | 1 | 0 | 100/100 found once, lost 0" in row
    assert "200.0 → 200.5 (peak 201.0)" in row and "1.23 mm" in row
    assert row.endswith("| passed; quick stop after 1 s in a 40 ms host stall, went on |")
    lost = {**PART, "wire": {**PART["wire"], "matched": 99, "lost": 1, "ok": False}}
    assert soakreport.row(lost).split(" | ")[-1].startswith("FAILED")


def test_table_of_several_runs_and_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"ok": True, "parts": [PART]}))
    twin_alone = {k: v for k, v in PART.items() if k != "wire"} | {"part": "sim-twin"}
    b.write_text(json.dumps({"ok": True, "parts": [twin_alone]}))
    assert main(["soak", "--table", str(a), str(b)]) == EXIT_OK
    rows = capsys.readouterr().out.splitlines()[2:]
    assert [r.split(" | ")[0] for r in rows] == ["| wall-follow", "| sim-twin"]
    assert "| — |" in rows[1]
    for bad in ("[1, 2]", "{\"parts\": [3]}", "not json",
                json.dumps({"parts": [{**PART, "ticks": "many"}]}),
                json.dumps({"parts": [{**PART, "wire": {"ok": True}}]}),
                json.dumps({"parts": [{**PART, "host_stops": [{}]}]})):
        a.write_text(bad)
        assert main(["soak", "--table", str(a)]) == EXIT_USAGE
        err = capsys.readouterr().err.strip()
        assert ("not a soak.json" in err or "not as soak.json writes it" in err) and "\n" not in err
