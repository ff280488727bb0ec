from __future__ import annotations

from pathlib import Path

import pytest

from hil.cli import main


def test_check_test1_exits_3_with_the_first_violation(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "test1"]) == 3
    err = capsys.readouterr().err
    assert "leg 3 stroke_max" in err and "over by" in err and "t = 8." in err


def test_check_test2_exits_0_with_margins(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "test2"]) == 0
    out = capsys.readouterr().out
    assert "test2: ok" in out and "stroke_max" in out and "leg_speed" in out


def test_check_unknown_and_malformed_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["check", "test9"]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("[[segment]]\nrotation = [0, 0]\nfastest = true\n")
    assert main(["check", str(bad)]) == 2
    assert "segment 1: key 'rotation'" in capsys.readouterr().err


def test_check_limits_prints_leg_speeds(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "--limits"]) == 0
    out = capsys.readouterr().out
    assert "leg speed" in out and "peak leg speed on test2" in out
