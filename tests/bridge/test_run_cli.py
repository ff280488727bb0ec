import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.cli import main
from hil.errors import EXIT_BACKEND, EXIT_INTERRUPTED, EXIT_OK, EXIT_UNREACHABLE, EXIT_USAGE

CLI = [sys.executable, "-m", "hil.cli"]


def test_run_test1_refused_by_preflight(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "test1", "--clock", "sim", "--out", str(tmp_path)]) == EXIT_UNREACHABLE
    err = capsys.readouterr().err.strip()
    assert "leg 3" in err and "stroke_max" in err and "t = " in err
    assert "\n" not in err
    assert not (tmp_path / "telemetry.csv").exists()  # nothing ran


@pytest.mark.parametrize("argv", [["run", "nope"], ["run", "test2", "--rate", "5000"],
                                  ["run", "test2", "--backend", "bogus"]])
def test_run_bad_input(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*argv, "--clock", "sim"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err


def test_a_backend_that_cannot_come_up_is_one_line_exit_5(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # An adapter whose driver this machine lacks: no table of zeros, the reason on stderr,
    # the details still in summary.json.
    argv = ["run", "test2", "--backend", "can", "--interface", "pcan", "--channel", "PCAN_USBBUS1",
            "--drives", "inprocess", "--clock", "sim", "--out", str(tmp_path)]
    assert main(argv) == EXIT_BACKEND
    out, err = capsys.readouterr()
    assert out == ""
    ours = [line for line in err.splitlines() if line.startswith("stewart-hil run:")]
    assert len(ours) == 1 and "cannot open pcan:PCAN_USBBUS1" in ours[0]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["ticks"] == 0 and "cannot open pcan" in s["faults"][0]


@pytest.mark.parametrize("argv", [["run", "test2", "--clock", "sim", "--out", "OUT"], ["check", "test2"],
                                  ["demo", "--clock", "sim", "--out", "OUT"],
                                  ["follow", "udpin:127.0.0.1:9", "--duration", "1", "--out", "OUT"]])
@pytest.mark.parametrize("rate", ["0", "-50", "1001", "nan"])
def test_a_bad_rate_is_refused_not_replaced_by_the_default(
        argv: list[str], rate: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # "--rate 0" once ran at the configured 50 Hz: 0 is falsy, and "rate or default" took it.
    argv = [str(tmp_path) if a == "OUT" else a for a in argv]
    assert main([*argv, "--rate", rate]) == EXIT_USAGE
    assert capsys.readouterr().err.strip().endswith(f"rate {float(rate)!r} Hz: must be in [1, 1000] Hz")
    assert list(tmp_path.iterdir()) == []


def test_run_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "test2", "--clock", "sim", "--rate", "100", "--out", str(tmp_path)]) == EXIT_OK
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["rate_hz"] == 100.0 and s["trajectory"] == "test2" and s["clock"] == "sim"
    assert main(["plot", str(tmp_path)]) == EXIT_OK
    for name in ("pose", "legs", "error", "lateness", "pwm"):
        png = tmp_path / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _start(tmp_path: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([*CLI, "run", "test2", "--clock", "wall", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_for_ticks(tmp_path: Path, proc: subprocess.Popen[str], seconds: float) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        f = tmp_path / "telemetry.csv"
        if f.exists() and f.stat().st_size > 0:
            break
        time.sleep(0.05)
    time.sleep(seconds)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_run_returns_home(tmp_path: Path, sig: signal.Signals) -> None:
    proc = _start(tmp_path)
    _wait_for_ticks(tmp_path, proc, 3.0)
    proc.send_signal(sig)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_INTERRUPTED, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["stopped_by"] == sig.name
    assert f"{sig.name}: controlled return home" in s["events"]
    # About 3 s in, inside the window where the return once held the last pose instead.
    assert "return: jerk-limited brake to rest, then home, within the limits" in s["events"]
    assert not any("holding" in e for e in s["events"]), s["events"]
    rows = list(csv.DictReader((tmp_path / "telemetry.csv").open()))
    assert rows[-1]["phase"] == "return"
    assert max(abs(float(rows[-1][f"cmd_stroke{i}_m"])) for i in range(1, 7)) < 1e-9
    assert s["limit_violations"] == 0


def test_second_signal_disables_at_once(tmp_path: Path) -> None:
    proc = _start(tmp_path)
    _wait_for_ticks(tmp_path, proc, 3.0)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode == EXIT_INTERRUPTED
    s = json.loads((tmp_path / "summary.json").read_text())
    assert any("immediate disable" in e for e in s["events"])
    rows = list(csv.DictReader((tmp_path / "telemetry.csv").open()))
    assert max(abs(float(rows[-1][f"cmd_stroke{i}_m"])) for i in range(1, 7)) > 1e-3  # not home


def test_limits_scale_runs_the_same_path_slower(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # A first run on new hardware: the planner's limits x 0.25, test2's segments stretched by 4.
    full, slow = tmp_path / "full", tmp_path / "slow"
    assert main(["run", "test2", "--clock", "sim", "--out", str(full), "--quiet"]) == EXIT_OK
    assert main(["run", "test2", "--clock", "sim", "--out", str(slow), "--quiet", "--limits-scale",
                 "0.25"]) == EXIT_OK
    a = json.loads((full / "summary.json").read_text())
    b = json.loads((slow / "summary.json").read_text())
    assert b["peak_leg_speed_m_s"] <= 0.25 * 0.09 + 1e-9 < a["peak_leg_speed_m_s"]
    assert b["duration_s"] > 3 * a["duration_s"]
    assert b["limit_violations"] == 0
    capsys.readouterr()
    for bad in ("0", "1.5", "-0.25", "nan"):
        assert main(["run", "test2", "--clock", "sim", "--limits-scale", bad]) == EXIT_USAGE
        err = capsys.readouterr().err
        assert "--limits-scale" in err and "must be in (0, 1]" in err and err.count("\n") == 1
