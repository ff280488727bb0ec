"""``stewart-hil run test2 --backend can``: in lockstep and in real time against six
virtual drives, the twin as their plant, and every tick counted in the CAN log."""

from __future__ import annotations

import bisect
import csv
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.cli import main
from hil.config import Config
from hil.errors import EXIT_BACKEND, EXIT_OK, EXIT_USAGE
from hil.testing.runs import host_held_ms
from tests.can.conftest import count_cycles, read_log

# The keys every backend's summary.json carries (the mirror's run test checks the same).
SUMMARY_KEYS = ("ticks", "rate_hz", "duration_s", "overruns", "late_p50_ms", "late_p99_ms",
                "late_max_ms", "max_err_mm", "max_err_deg", "limit_violations",
                "peak_leg_speed_m_s", "peak_leg_force_n", "faults", "backend", "backend_summary",
                "tracking_latency_s", "exit_code", "trajectory", "clock")


def _run(tmp_path: Path, channel: str, *extra: str,
         log: str | None = "can.log") -> tuple[dict[str, Any], Path]:
    out = tmp_path / "run"
    log_args = ["--can-log", str(out / log)] if log else []
    for _ in range(3):
        code = main(["run", "test2", "--backend", "can", "--channel", channel, "--out", str(out),
                     *log_args, "--quiet", *extra])
        s = json.loads((out / "summary.json").read_text())
        # On the wall clock the shared host now and then holds the whole process past the
        # TPDO deadline (the master's own tick late by as much): the quick stop is right,
        # but the run has not shown the chain. Such a run, and only such, goes again.
        if code == EXIT_OK or host_held_ms(s) is None:
            break
    assert code == EXIT_OK, s["faults"]
    return s, out


def _legs(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per tick: when its setpoint went out (the deadline plus how late it was sent; on
    the wall clock the host may hold the process inside a tick), commanded and measured
    legs."""
    with (out / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t_s"]) + float(r["sent_late_ms"]) / 1000.0 for r in rows])
    cmd = np.array([[float(r[f"cmd_leg{i}_m"]) for i in range(1, 7)] for r in rows])
    meas = np.array([[float(r[f"meas_leg{i}_m"]) for i in range(1, 7)] for r in rows])
    return t, cmd, meas


def _check_tracking(s: dict[str, Any], out: Path) -> float:
    """Measured legs within one tick of the command: against the command one latency
    before the measurement was taken (its SYNC), every leg is closer than the largest
    distance a leg moves in one tick."""
    t, cmd, meas = _legs(out)
    one_tick = float(np.abs(np.diff(cmd, axis=0)).max())
    lat = s["tracking_latency_s"]
    worst = 0.0
    for k in range(len(t)):
        tq = t[k] - lat
        if tq < t[0]:
            continue
        j = bisect.bisect_right(list(t), tq) - 1
        w = 0.0 if j + 1 >= len(t) else (tq - t[j]) / (t[j + 1] - t[j])
        ref = cmd[j] if j + 1 >= len(t) else cmd[j] + w * (cmd[j + 1] - cmd[j])
        worst = max(worst, float(np.abs(meas[k] - ref).max()))
    assert 0.0 < worst < one_tick, (worst, one_tick)
    return worst


def _check_log(s: dict[str, Any], out: Path, name: str) -> None:
    msgs = read_log(out / name)
    syncs, per_sync = count_cycles(msgs)
    b = s["backend_summary"]
    # Every cycle (enable, ramp-in, the run's ticks, disable) is six RPDOs, then one SYNC.
    assert syncs == b["syncs_sent"] == b["cycles"]
    assert per_sync == [6] * syncs
    assert s["ticks"] <= syncs <= s["ticks"] + 3 + 5 + 10
    tpdos = sum(1 for m in msgs if 0x181 <= m.arbitration_id <= 0x186)
    assert tpdos == b["tpdos_received"] == 6 * syncs
    assert b["can_log_frames"] == len(msgs) == b["frames_sent"] + b["frames_received"]
    # Stamps never go back (two threads log; an earlier stamp turns absolute in ASC and BLF,
    # which stalls can.player), and lockstep stamps stepped time: the log spans the cycles.
    stamps = [m.timestamp for m in msgs]
    assert all(b2 >= b1 for b1, b2 in itertools.pairwise(stamps))
    if b["lockstep"]:
        # (the bring-up steps a few periods without a SYNC: boot-up, the NMT start)
        assert stamps[-1] - stamps[0] == pytest.approx(syncs / s["rate_hz"], abs=10 / s["rate_hz"])


def test_run_test2_lockstep(tmp_path: Path, channel: str) -> None:
    # No --can-log: a run with --out records its traffic in DIR/can.log all the same.
    s, out = _run(tmp_path, channel, "--clock", "sim", log=None)
    for key in SUMMARY_KEYS:
        assert key in s
    assert s["backend"] == "can" and s["clock"] == "sim" and s["faults"] == []
    assert s["ticks"] == 627 and s["overruns"] == 0 and s["limit_violations"] == 0
    b = s["backend_summary"]
    assert b["lockstep"] is True and b["fault"] is None and b["tpdo_missing"] == 0
    assert b["bus_budget"]["worst_case_load"] == pytest.approx(0.0763)
    _check_log(s, out, "can.log")
    worst = _check_tracking(s, out)
    assert s["max_err_mm"] < 1.0 and s["max_err_deg"] < 0.3
    # Lockstep is deterministic: a second run gives the same telemetry.
    again, out2 = _run(tmp_path / "again", channel, "--clock", "sim", "--can-log", "none",
                       log=None)
    assert (out2 / "telemetry.csv").read_text() == (out / "telemetry.csv").read_text()
    assert again["backend_summary"]["can_log"] is None and not (out2 / "can.log").exists()
    assert again["max_err_mm"] == s["max_err_mm"] and worst > 0


def test_run_test2_wall_clock(tmp_path: Path, channel: str) -> None:
    s, out = _run(tmp_path, channel, "--clock", "wall", log="can.asc")
    b = s["backend_summary"]
    assert s["clock"] == "wall" and b["lockstep"] is False and s["faults"] == []
    # A loaded machine may make the scheduler skip a late tick; each tick run is one cycle.
    # After a stall the motion resumes along a ramp and ends later by its delay (issue 15):
    # those ticks come on top.
    extra = math.ceil(s["motion_delay_s"] * s["rate_hz"]) + 1
    assert 600 <= s["ticks"] <= 627 + extra, (s["ticks"], s["motion_delay_s"], s["resumes"])
    assert b["tpdo_missing"] == 0
    _check_log(s, out, "can.asc")
    _check_tracking(s, out)
    assert s["max_err_mm"] < 1.5
    # The log replays with python-can's player (to a virtual bus; -v prints each frame).
    r = subprocess.run([sys.executable, "-m", "can.player", "-v", "-i", "virtual", "-c", "replay",
                        "--ignore-timestamps", "-g", "0", str(out / "can.asc")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert sum(1 for line in r.stdout.splitlines() if "ID:" in line) == len(read_log(out / "can.asc"))


def _png(path: Path) -> tuple[int, int, np.ndarray]:
    """Width, height and pixels of a PNG, decoded by Pillow (not by the project's encoder)."""
    from PIL import Image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as img:
        img.verify()
    with Image.open(path) as img:
        return img.width, img.height, np.asarray(img.convert("RGB"))


def test_run_with_the_twin_as_plant(tmp_path: Path, channel: str, config: Config) -> None:
    # What the demo runs when drives and twin are both present: can + twin, lockstep, snapshots.
    s, out = _run(tmp_path, channel, "--clock", "sim", "--twin", "--snapshot", log="can.blf")
    b = s["backend_summary"]
    assert b["twin"] is True and s["faults"] == []
    _check_log(s, out, "can.blf")
    _check_tracking(s, out)
    # The twin's pictures, at enable and at disable, in the run's folder.
    assert b["snapshots"] == [str(out / "twin_start.png"), str(out / "twin_end.png")]
    for name in ("twin_start.png", "twin_end.png"):
        w, h, pixels = _png(out / name)
        assert (w, h) == (config.sim.snapshot_width_px, config.sim.snapshot_height_px)
        assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 10  # something drawn
    # The twin's loads come back: the legs carry the platform (34 kg), unsaturated, and
    # moving smoothly their forces are the rigid-body model's and the sim backend's.
    assert s["force_saturated_ticks"] == 0
    assert b["saturated"] is False and b["saturation_steps"] == [0] * 6 and b["stall_steps"] == [0] * 6
    assert b["servo_input"] == "demand"
    assert b["servo_time_constant_s"] == config.actuator.time_constant_s  # the config's, not a default
    model = s["peak_leg_force_model_n"]
    assert abs(s["peak_leg_force_n"] - model) < 0.03 * model
    # ... at every physics step too, not only where the drives sample at SYNC.
    assert abs(b["peak_force_n"] - model) < 0.03 * model
    assert main(["run", "test2", "--backend", "sim", "--clock", "sim", "--out", str(tmp_path / "sim"),
                 "--quiet"]) == EXIT_OK
    sim = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert abs(s["peak_leg_force_n"] - sim["peak_leg_force_n"]) < 0.03 * sim["peak_leg_force_n"]
    # Each drive read its leg's load: the largest of them is the twin's largest motor force.
    assert max(b["drive_peak_load_n"].values()) == pytest.approx(b["peak_force_n"], rel=0.2)
    assert b["max_constraint_gap_m"] < 1e-3
    with (out / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    # The body's own pose (the twin's) agrees with the pose FK finds from the TPDO lengths.
    worst = max(abs(float(r["body_x_m"]) - float(r["meas_x_m"])) for r in rows[10:])
    assert worst < 1e-3
    # Home is within a millimetre of the retracted stop: loads there are unknown.
    assert all(rows[0][f"force{i}_n"] == "" for i in range(1, 7))


def test_twin_window_needs_a_display(tmp_path: Path, channel: str, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    args = ["run", "test2", "--clock", "sim", "--gui", "--quiet"]
    out = tmp_path / "gui"
    assert main([*args, "--out", str(out), "--backend", "can", "--channel", channel,
                 "--twin"]) == EXIT_BACKEND
    can_line = capsys.readouterr().err.strip().splitlines()
    assert main([*args, "--backend", "sim"]) == EXIT_BACKEND
    sim_line = capsys.readouterr().err.strip().splitlines()
    # One line, the same as the sim backend's, and nothing moved.
    assert can_line == sim_line and len(can_line) == 1 and "needs a display" in can_line[0]
    assert json.loads((out / "summary.json").read_text())["ticks"] == 0
    # Without the twin there is no window to open: refused as bad input.
    assert main([*args, "--backend", "can", "--channel", channel]) == EXIT_USAGE
    assert "--twin" in capsys.readouterr().err
