"""``follow`` against vehicles that behave as the autopilot simulators ship: two processes
over loopback, ``feed-sim --like ardupilot`` (TCP, streams only what is asked) and
``feed-sim --like px4`` (UDP, its own message set), each rebooting mid-run, and a vehicle
that only heartbeats. On the mirror backend, on the wall clock."""

from __future__ import annotations

import csv
import json
import math
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

from hil.errors import EXIT_OK
from hil.mavlink.feed import FORCE_PRIORITY

ROOT = Path(__file__).resolve().parents[2]
FOLLOW_S = 16.0
REBOOT_AT_S = 7.0  # feed-sim's time: within the follow phase


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "hil.cli", *args]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start_ardupilot(*extra: str) -> tuple[subprocess.Popen[str], str]:
    """feed-sim as ArduPilot SITL on a free TCP port; (process, the port's connection)."""
    sim = subprocess.Popen(_cli("feed-sim", "tcpin:127.0.0.1:0", "--like", "ardupilot",
                                "--profile", "turns", "--duration", "60", *extra),
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert sim.stdout is not None
    first = sim.stdout.readline()  # "feed-sim turns as ardupilot: listening on tcpin:H:P"
    assert "listening on tcpin:127.0.0.1:" in first, (first, sim.stderr.read() if sim.stderr else "")
    port = first.strip().rsplit(":", 1)[1]
    return sim, f"tcp:127.0.0.1:{port}"


def _follow(connection: str, out: Path, duration_s: float = FOLLOW_S,
            sim: subprocess.Popen[str] | None = None) -> tuple[int, dict[str, Any], str]:
    follow = subprocess.Popen(_cli("follow", connection, "--backend", "mirror", "--duration",
                                   f"{duration_s:g}", "--out", str(out), "--quiet"),
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return _finish(follow, out, sim)


def _finish(follow: subprocess.Popen[str], out: Path,
            sim: subprocess.Popen[str] | None) -> tuple[int, dict[str, Any], str]:
    try:
        _, err = follow.communicate(timeout=120)
    finally:
        if sim is not None:
            sim.terminate()
            sim.communicate(timeout=20)
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return follow.returncode, summary, err


def _swing_deg(out: Path) -> tuple[float, float]:
    """How far the platform's commanded roll and pitch ranged while following."""
    with (out / "telemetry.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["phase"] == "follow"]
    assert rows, "no follow phase in the telemetry"
    roll = [float(r["cmd_roll_rad"]) for r in rows]
    pitch = [float(r["cmd_pitch_rad"]) for r in rows]
    return math.degrees(max(roll) - min(roll)), math.degrees(max(pitch) - min(pitch))


def _check_followed(code: int, s: dict[str, Any], err: str, out: Path) -> dict[str, Any]:
    assert code == EXIT_OK, err[-2000:]
    assert s["limit_violations"] == 0 and s["guard_refusals"] == 0, s["events"]
    assert s["follow"]["ticks_over_actuator_speed"] == 0
    feed = s["feed"]
    # The force came from a message, by the stated priority, and the summary says which.
    assert feed["force_source"] in FORCE_PRIORITY, feed
    # The platform moved with the flight: turns bank it, throttle pulses tilt it.
    roll_deg, pitch_deg = _swing_deg(out)
    assert roll_deg > 1.0 and pitch_deg > 0.3, (roll_deg, pitch_deg)
    # The vehicle rebooted: the streams were asked for again and came back.
    streams = feed["streams"]
    assert streams["enabled"] and len(streams["reasks"]) >= 1, streams
    assert feed["recoveries"] >= 1, feed["events"]
    result: dict[str, Any] = feed
    return result


def test_follows_an_ardupilot_like_vehicle_over_tcp_through_its_reboot(tmp_path: Path) -> None:
    sim, connection = _start_ardupilot("--reboot-at", f"{REBOOT_AT_S:g}")
    code, s, err = _follow(connection, tmp_path / "run", sim=sim)
    feed = _check_followed(code, s, err, tmp_path / "run")
    # ArduPilot closes the TCP link when it reboots: the feed came back on a new one.
    assert feed["link_drops"] >= 1 and feed["reconnects"] >= 1, feed["events"]
    assert "ATTITUDE" in feed["accepted"], feed["accepted"]


def test_follows_a_px4_like_vehicle_over_udp_through_its_reboot(tmp_path: Path) -> None:
    port = _free_udp_port()
    out = tmp_path / "run"
    # follow binds first; feed-sim sends to it (what comes before it listens is lost).
    follow = subprocess.Popen(_cli("follow", f"udpin:127.0.0.1:{port}", "--backend", "mirror",
                                   "--duration", f"{FOLLOW_S:g}", "--out", str(out), "--quiet"),
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sim = subprocess.Popen(_cli("feed-sim", f"udpout:127.0.0.1:{port}", "--like", "px4",
                                "--profile", "turns", "--duration", "60",
                                "--reboot-at", f"{REBOOT_AT_S:g}"),
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    code, s, err = _finish(follow, out, sim)
    feed = _check_followed(code, s, err, out)
    # PX4 streams no IMU of its own: the feed asked for one, and used it.
    assert "HIGHRES_IMU" in feed["force_sources_seen"], feed["force_sources_seen"]
    assert "ATTITUDE" in feed["accepted"] or "ATTITUDE_QUATERNION" in feed["accepted"]


def test_a_vehicle_that_only_heartbeats_is_named(tmp_path: Path) -> None:
    sim, connection = _start_ardupilot("--silent")
    code, s, err = _follow(connection, tmp_path / "run", duration_s=6.0, sim=sim)
    assert code == EXIT_OK, err[-2000:]
    notes = s["feed"]["silence_notes"]
    # One line, on stderr as it happened and in the summary: what was asked, what came.
    assert notes and "HEARTBEAT only" in notes[0] and "asked" in notes[0], notes
    assert "came: HEARTBEAT" in notes[0], notes
    assert notes[0] in err
    assert s["limit_violations"] == 0
    assert s["follow"]["samples"] == 0  # nothing was followed: the platform held neutral
