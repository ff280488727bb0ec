"""Where a command writes: refused up front when it cannot (before anything runs or
moves), and ``plot`` on telemetry that lacks what a figure needs."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.cli import main
from hil.errors import EXIT_OK, EXIT_USAGE


@pytest.fixture
def blocked(tmp_path: Path) -> Path:
    """A path whose parent is a plain file: no directory can be made there."""
    (tmp_path / "file").write_text("x")
    return tmp_path / "file" / "out"


@pytest.mark.parametrize("argv", [
    ["run", "test2", "--clock", "sim", "--out", "BLOCKED"],
    ["demo", "--clock", "sim", "--out", "BLOCKED"],
    ["follow", "udpin:127.0.0.1:9", "--duration", "1", "--out", "BLOCKED"],
    ["faults", "--only", "emcy", "--out", "BLOCKED"],
    ["soak", "--only", "sim-can", "--out", "BLOCKED"],
    ["bench", "--only", "gc", "--json", "BLOCKED/b.json"],
    ["servos", "--interface", "virtual", "--duration", "1", "--report", "BLOCKED/r.json"],
])
def test_an_output_that_cannot_be_made_is_refused_before_anything_runs(
        argv: list[str], blocked: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [a.replace("BLOCKED", str(blocked)) for a in argv]
    assert main(argv) == EXIT_USAGE
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert "\n" not in err and str(blocked) in err and "cannot create the directory" in err, err
    assert cap.out == ""  # nothing started: no header, no progress


def test_servos_refuses_bad_numbers_before_opening_a_bus(capsys: pytest.CaptureFixture[str]) -> None:
    # socketcan cannot open on this kernel: each refusal comes before the bus is tried.
    for extra, want in ((["--duration", "-1"], "--duration -1.0: must be a finite number of seconds > 0"),
                        (["--bitrate", "5"], "CAN bitrate 5 bit/s outside 10000..1000000 (classic CAN)")):
        assert main(["servos", "--interface", "socketcan", *extra]) == EXIT_USAGE
        assert capsys.readouterr().err.strip() == f"stewart-hil servos: {want}"


def test_plot_of_slim_telemetry_draws_what_it_can(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "slim"
    argv = ["run", "test2", "--clock", "sim", "--telemetry", "slim", "--out", str(out), "--quiet"]
    assert main(argv) == EXIT_OK
    capsys.readouterr()
    assert main(["plot", str(out)]) == EXIT_OK
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"wrote {out / 'lateness.png'}"
    assert [ln.split(":")[0] for ln in lines[1:]] == [
        "skipped pose.png", "skipped legs.png", "skipped error.png", "skipped pwm.png"]
    assert sorted(p.name for p in out.glob("*.png")) == ["lateness.png"]


def test_plot_of_a_foreign_csv_is_a_one_line_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "telemetry.csv").write_text("t_s,foo\n0,1\n1,2\n")
    assert main(["plot", str(tmp_path)]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith("not a stewart-hil telemetry file")
    assert not list(tmp_path.glob("*.png"))


def test_saturation_is_never_silent_in_the_summary_table() -> None:
    from hil.commands.runcli import format_summary

    base = {"ticks": 10, "faults": [], "events": [], "force_limit_n": 250.0}
    assert not any("SATURATED" in line for line in format_summary({**base, "force_saturated_ticks": 0}))
    lines = format_summary({**base, "force_saturated_ticks": 7})
    assert any("SATURATED" in line and "7 ticks at the 250 N" in line for line in lines)
