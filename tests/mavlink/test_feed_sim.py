"""``stewart-hil feed-sim``: its flights, checked by their properties, and the command end to
end: two real processes, the feed simulator and ``follow``, over UDP on 127.0.0.1.

The flights must be kinematically consistent (what the bridge decodes agrees with itself),
so the tests differentiate them numerically: the specific force against the NED velocity's
derivative less gravity, rotated into the body; the body rates against the attitude's.
"""

from __future__ import annotations

import csv
import json
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.cli import main
from hil.errors import EXIT_OK, EXIT_USAGE
from hil.geometry import Platform
from hil.mavlink.coords import G0_M_S2, ned_to_body
from hil.mavlink.feed import MavlinkFeed
from hil.mavlink.flights import GUSTS, Flight, MotionState, Phase, Setpoint
from hil.mavlink.mavconfig import MavlinkConfig
from hil.mavlink.profiles import PROFILES
from hil.mavlink.sender import FAULTS
from hil.workspace import evaluate

DT = 0.01
KEY = bytes(range(7, 39))
CLI = [sys.executable, "-m", "hil.cli"]
NEUTRAL = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
POSE = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")
# The reason the feed counts each fault kind under.
REASON = {f: ("other_source" if f == "other_system" else f) for f in FAULTS}


def fly(profile: str, seconds: float, *, seed: int = 3, turbulence: float = 1.0,
        dt: float = DT) -> tuple[list[MotionState], list[str]]:
    f = Flight(PROFILES[profile], seed=seed, turbulence_scale=turbulence)
    states, phases = [], []
    for k in range(round(seconds / dt)):
        states.append(f.advance(k * dt))
        phases.append(f.phase)
    return states, phases


def arrays(states: list[MotionState]) -> dict[str, np.ndarray]:
    return {
        "att": np.array([s.attitude_rad for s in states]),
        "rates": np.array([s.rates_rad_s for s in states]),
        "f": np.array([s.specific_force_m_s2 for s in states]),
        "v": np.array([s.velocity_ned_m_s for s in states]),
        "pos": np.array([s.position_ned_m for s in states]),
    }


def in_phase(phases: list[str], name: str) -> np.ndarray:
    return np.array([p == name for p in phases])


# --- the flights ------------------------------------------------------------------------


@pytest.mark.parametrize("profile", list(PROFILES))
def test_flights_are_deterministic_per_seed(profile: str) -> None:
    a, pa = fly(profile, 70.0, seed=5)
    b, pb = fly(profile, 70.0, seed=5)
    c, _ = fly(profile, 70.0, seed=6)
    assert a == b and pa == pb
    assert a != c  # the seed draws the turbulence


@pytest.mark.parametrize("profile", list(PROFILES))
def test_specific_force_is_the_velocity_derivative_less_gravity_in_the_body(profile: str) -> None:
    # Over the whole first pass and into the repeats: every phase and every boundary.
    p = PROFILES[profile]
    x = arrays(fly(profile, p.head_s + p.cycle_s + 10.0)[0])
    a = (x["v"][2:] - x["v"][:-2]) / (2 * DT)
    want = np.array([ned_to_body(tuple(att), (ai[0], ai[1], ai[2] - G0_M_S2))
                     for att, ai in zip(x["att"][1:-1], a, strict=True)])
    # Central differences are good to dt²·v'''/6, far below this.
    assert np.abs(want - x["f"][1:-1]).max() < 5e-3
    # And the position is the velocity's integral.
    assert np.abs((x["pos"][2:] - x["pos"][:-2]) / (2 * DT) - x["v"][1:-1]).max() < 1e-3


@pytest.mark.parametrize("profile", list(PROFILES))
def test_body_rates_are_the_attitude_derivative(profile: str) -> None:
    p = PROFILES[profile]
    x = arrays(fly(profile, p.head_s + p.cycle_s + 10.0)[0])
    att, rates = x["att"], x["rates"]
    euler = att.copy()
    euler[:, 2] = np.unwrap(att[:, 2])
    d = (euler[2:] - euler[:-2]) / (2 * DT)
    roll, pitch = att[1:-1, 0], att[1:-1, 1]
    body = np.stack([d[:, 0] - d[:, 2] * np.sin(pitch),
                     d[:, 1] * np.cos(roll) + d[:, 2] * np.sin(roll) * np.cos(pitch),
                     -d[:, 1] * np.sin(roll) + d[:, 2] * np.cos(roll) * np.cos(pitch)], axis=1)
    assert np.abs(body - rates[1:-1]).max() < 1e-4
    assert np.abs(rates).max() > 0.05  # it does turn


def test_circuit_stands_then_rolls_straight_with_forward_acceleration() -> None:
    states, phases = fly("circuit", 25.0)
    x = arrays(states)
    standing = in_phase(phases, "standing")
    assert standing.sum() > 100
    # At rest: the accelerometer reads the reaction to gravity only, nothing moves.
    assert np.all(x["f"][standing] == [0.0, 0.0, -G0_M_S2])
    assert np.all(x["rates"][standing] == 0.0) and np.all(x["v"][standing] == 0.0)
    roll = in_phase(phases, "take-off roll")
    assert roll.sum() > 500
    f, att = x["f"][roll], x["att"][roll]
    # Clear forward acceleration once the throttle is in, wings level, on the runway.
    assert f[len(f) // 4:, 0].min() > 2.0
    assert np.all(att == 0.0) and np.all(x["rates"][roll] == 0.0) and np.all(f[:, 1] == 0.0)
    assert np.all(x["v"][roll][:, 1:] == 0.0)
    speed = x["v"][roll][:, 0]
    assert np.all(np.diff(speed) > 0) and speed[-1] > 20.0
    assert np.all(x["pos"][roll][:, 2] == 0.0)  # still on the ground


def test_circuit_climbs_nose_up_then_levels_off() -> None:
    states, phases = fly("circuit", 60.0)
    x = arrays(states)
    climb = in_phase(phases, "climb")
    pitch = x["att"][climb][:, 1]
    assert pitch.min() > math.radians(5) and pitch.mean() > math.radians(7)
    climb_rate = -x["v"][climb][:, 2]
    assert climb_rate[len(climb_rate) // 4:].min() > 2.0
    alt = -x["pos"][:, 2]
    assert alt[climb][-1] > alt[climb][0] + 50.0
    level = in_phase(phases, "level-off")
    assert abs(x["att"][level][-1, 1] - math.radians(2)) < math.radians(1.5)
    assert abs(x["v"][level][-1, 2]) < 1.0


@pytest.mark.parametrize("profile", ["circuit", "turns"])
def test_turns_both_ways_are_coordinated(profile: str) -> None:
    p = PROFILES[profile]
    states, phases = fly(profile, p.head_s + p.cycle_s, turbulence=0.0)
    x = arrays(states)
    for name, sign in (("left turn", -1.0), ("right turn", 1.0)):
        turn = in_phase(phases, name)
        bank = x["att"][turn][:, 0]
        assert (sign * bank).min() >= 0 and np.abs(bank).max() > math.radians(24)
        # Coordinated: no side force, and the heading turns the way the wings bank.
        assert np.abs(x["f"][turn][:, 1]).max() < 1e-9
        assert np.all(sign * x["rates"][turn][:, 2] >= -1e-9)
        held = np.abs(bank) > math.radians(20)
        load = -x["f"][turn][held][:, 2] / G0_M_S2
        assert np.all(load > 1.0) and np.all(load < 1.0 / math.cos(math.radians(26)))
    # With no gust the side force is nil everywhere.
    assert np.abs(x["f"][:, 1]).max() < 1e-9


@pytest.mark.parametrize("profile", ["turbulence", "circuit"])
def test_turbulence_is_bounded_and_only_once_airborne(profile: str) -> None:
    p = PROFILES[profile]
    seconds = p.head_s + p.cycle_s
    rough, phases = fly(profile, seconds, seed=11)
    calm, _ = fly(profile, seconds, seed=11, turbulence=0.0)
    r, c = arrays(rough), arrays(calm)
    level = max(max(ph.target.turbulence for ph in p.phases), p.initial.turbulence)
    for axis, channel in ((0, "roll"), (1, "pitch")):
        bound = level * sum(a for a, _, _ in GUSTS[channel])
        dev = np.abs(r["att"][:, axis] - c["att"][:, axis])
        assert dev.max() <= bound + 1e-12
        assert dev.max() > 0.3 * bound  # and there is some
    # Gusts of at most (heave + sway amplitude) m/s², plus gravity leaning with the gust.
    assert np.abs(r["f"] - c["f"]).max() < 3.0 * level
    assert np.abs(r["f"]).max() < 2.0 * G0_M_S2
    ground = in_phase(phases, "standing") | in_phase(phases, "take-off roll")
    if ground.any():
        assert np.all(r["f"][ground] == c["f"][ground])


def test_phases_join_without_jumps_and_the_cycle_repeats() -> None:
    p = PROFILES["circuit"]
    f = Flight(p)
    edges = np.cumsum([ph.duration_s for ph in p.phases])
    edges = np.concatenate([edges, edges[-1] + np.cumsum([ph.duration_s
                                                          for ph in p.phases[p.repeat_from:]])])
    for t in edges:
        before, _ = f.setpoint(t - 1e-6)
        after, _ = f.setpoint(t + 1e-6)
        assert np.allclose(before, after, atol=1e-5), t
    t = p.head_s + 7.3
    assert p.locate(t)[:2] == pytest.approx(p.locate(t + 3 * p.cycle_s)[:2])
    assert [ph.name for ph in p.phases[:5]] == ["standing", "take-off roll", "rotation", "climb",
                                                "level-off"]


def test_bad_phases_and_setpoints_are_refused() -> None:
    with pytest.raises(ValueError, match="ease_s"):
        Phase("x", 1.0, Setpoint(), ease_s=2.0)
    with pytest.raises(ValueError, match="finite"):
        Setpoint(bank_deg=math.nan)
    with pytest.raises(ValueError, match="bank"):
        Setpoint(bank_deg=75.0)


# --- the command ------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def udp_bound(port: int) -> bool:
    """Whether some process has bound 127.0.0.1:port, read from the kernel's table: binding
    it ourselves to find out could take it away from the process under test."""
    want = f":{port:04X}"
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        if any(line.split()[1].endswith(want) for line in lines):
            return True
    return False


def wait_bound(port: int, proc: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while not udp_bound(port):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f"nothing bound UDP {port} within {timeout_s} s"
        time.sleep(0.02)


def feed_sim(port: int, *extra: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen([*CLI, "feed-sim", f"udpout:127.0.0.1:{port}", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def stop(proc: subprocess.Popen[bytes]) -> tuple[int, str]:
    """SIGTERM, the normal end of a feed that runs until stopped; its exit code and stdout."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    return proc.returncode, out.decode()


def listen(feed: MavlinkFeed, proc: subprocess.Popen[bytes]) -> None:
    end = time.monotonic() + 60.0
    while proc.poll() is None and time.monotonic() < end:
        feed.poll()
        time.sleep(0.005)
    feed.poll()


@pytest.mark.parametrize("extra", [[], ["--quaternion", "--no-imu", "--system-id", "7"]])
def test_feed_sim_publishes_as_a_vehicle(extra: list[str]) -> None:
    # What goes out, not the feed's health: beside busy loops this listener was once held
    # past the 0.5 s loss time-out (a loss event, no sample lost). 5 s here.
    cfg = MavlinkConfig(loss_timeout_s=5.0)
    with MavlinkFeed("udpin:127.0.0.1:0", cfg, clock=time.monotonic) as feed:
        addr = feed.local_address
        assert addr is not None
        proc = feed_sim(addr[1], "--profile", "turns", "--duration", "2", *extra)
        listen(feed, proc)
        out, err = proc.communicate(timeout=30)
        s = feed.summary()
    assert proc.returncode == 0, err
    text = out.decode()
    assert "feed-sim turns" in text and "100 samples" in text and "right turn" in text
    assert s["drops_total"] == 0 and s["loss_events"] == 0
    acc = s["accepted"]
    # 50 Hz attitude, 10 Hz position; the bridge heard the source's first HEARTBEAT first.
    if extra:
        assert s["source"] == [7, 1]
        assert acc["ATTITUDE_QUATERNION"] == 100 and "ATTITUDE" not in acc
        assert "HIGHRES_IMU" not in acc and s["force_source"] == "LOCAL_POSITION_NED"
    else:
        assert s["source"] == [1, 1]
        assert acc["ATTITUDE"] == 100 and acc["HIGHRES_IMU"] == 100
        assert s["force_source"] == "HIGHRES_IMU"
    assert acc["LOCAL_POSITION_NED"] == 20


@pytest.mark.parametrize(("argv", "names"), [
    (["--profile", "loop"], "circuit, turns, turbulence"),
    (["--rate", "0"], "[2, "),
    (["--rate", "nan"], "[2, "),
    (["--rate", "0.05"], "[2, 10000]"),
    (["--duration", "0"], "> 0"),
    (["--duration", "inf"], "> 0"),
    (["--signing-key", "{missing}"], "signing key"),
    (["--signing-key", "{bad}"], "32 raw bytes or 64 hex digits"),
    (["--fault", "lies"], "garbage"),
    (["--fault-rate", "-1"], "≥ 0"),
    (["--system-id", "0"], "1..255"),
    (["bogus"], "udpout:HOST:PORT"),
])
def test_bad_arguments_are_one_line_and_exit_2(argv: list[str], names: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad").write_text("not a key")
    subst = {"missing": str(tmp_path / "none"), "bad": str(tmp_path / "bad")}
    # A short --duration first (the last one given wins): a case that wrongly passed
    # would end by itself instead of running for ever.
    assert main(["feed-sim", "--duration", "0.1", *[a.format(**subst) for a in argv]]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith("stewart-hil feed-sim") and "\n" not in err
    assert names in err


def follow_cmd(port: int, backend: str, seconds: float, out: Path, *extra: str) -> list[str]:
    return [*CLI, "follow", f"udpin:127.0.0.1:{port}", "--backend", backend, "--duration",
            f"{seconds:g}", "--out", str(out), "--quiet", *extra]


def read_run(out: Path) -> tuple[dict[str, Any], list[dict[str, str]]]:
    summary = json.loads((out / "summary.json").read_text())
    return summary, list(csv.DictReader((out / "telemetry.csv").open()))


def column(rows: list[dict[str, str]], prefix: str) -> np.ndarray:
    return np.array([[float(r[f"{prefix}_{p}"]) for p in POSE] for r in rows])


def assert_safe(s: dict[str, Any], rows: list[dict[str, str]], platform: Platform) -> None:
    assert s["limit_violations"] == 0 and s["guard_refusals"] == 0 and s["faults"] == []
    assert s["follow"]["ticks_over_leg_limit"] == 0  # every leg within its speed
    assert bool(evaluate(platform, column(rows, "cmd")).ok.all())
    strokes = np.array([[float(r[f"cmd_stroke{i}_m"]) for i in range(1, 7)] for r in rows])
    assert strokes.min() >= -1e-9 and strokes.max() <= platform.stroke_m + 1e-9


@pytest.mark.parametrize(("backend", "signed"), [("mirror", False), ("sim", True)])
def test_a_take_off_over_two_processes_cues_forward_and_nose_up(
        backend: str, signed: bool, tmp_path: Path, platform: Platform) -> None:
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex())
    sign = ["--signing-key", str(key_file)] if signed else []
    port, out = free_port(), tmp_path / "run"
    # The circuit stands still for 8 s, then rolls: started once follow listens, the
    # roll begins inside its follow phase (ramp-in 1.3 s), 14 s of which is plenty.
    follow = subprocess.Popen(follow_cmd(port, backend, 14.0, out, *sign),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    vehicle: subprocess.Popen[bytes] | None = None
    try:
        wait_bound(port, follow)
        vehicle = feed_sim(port, "--profile", "circuit", "--duration", "60", *sign)
        _, err = follow.communicate(timeout=120)
        assert follow.returncode == EXIT_OK, err
        _, text = stop(vehicle)
    finally:
        for p in (follow, vehicle):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    assert "feed-sim circuit" in text and "stopped by SIGTERM" in text
    assert "standing 0.0 s, take-off roll 8.0 s" in text
    s, rows = read_run(out)
    assert_safe(s, rows, platform)
    feed = s["feed"]
    assert feed["source"] == [1, 1] and feed["signing"] is signed
    assert feed["drops_total"] == 0 and feed["loss_events"] == 0
    assert feed["force_source"] == "HIGHRES_IMU" and feed["accepted"]["LOCAL_POSITION_NED"] > 50

    follow_rows = [r for r in rows if r["phase"] == "follow"]
    t = np.array([float(r["t_s"]) for r in follow_rows])
    cmd = column(follow_rows, "cmd") - NEUTRAL
    # Standing still, the cue is exactly neutral: the first motion is the take-off roll's.
    moving = np.flatnonzero(np.abs(cmd).max(axis=1) > 1e-5)
    assert len(moving) > 0, "the platform never moved"
    start = moving[0]
    ok_at = [e["t_s"] for e in s["follow"]["events"] if e["event"] == "feed ok"]
    assert ok_at and t[start] > ok_at[0] + 1.0, "the roll began before the feed was followed"
    window = (t >= t[start]) & (t <= t[start] + 3.0)
    assert t[window][-1] > t[start] + 2.9, "follow ended too soon after the roll began"
    roll = cmd[window]
    # Forward first and nose up: +x (forward), negative platform pitch (its y points left).
    assert roll[:, 0].min() >= -1e-6 and roll[:, 0].max() > 0.02
    assert roll[:, 4].max() <= 1e-6 and roll[-1, 4] < -math.radians(3)
    # The translation washes out while the tilt holds the sustained force.
    assert roll[-1, 0] < roll[:, 0].max()
    # Straight, wings level: nothing sideways.
    assert np.abs(roll[:, [1, 3, 5]]).max() < 1e-6
    if backend == "sim":  # the twin's measured top went the same way
        meas = column(follow_rows, "meas")[window] - NEUTRAL
        assert meas[:, 0].max() > 0.015 and meas[-1, 4] < -math.radians(2)


def test_bad_packets_and_a_feed_loss_over_two_processes(tmp_path: Path,
                                                        platform: Platform) -> None:
    key_file = tmp_path / "key.bin"
    key_file.write_bytes(KEY)
    sign = ["--signing-key", str(key_file)]
    port, out = free_port(), tmp_path / "run"
    follow = subprocess.Popen(follow_cmd(port, "mirror", 13.0, out, *sign),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    vehicles: list[subprocess.Popen[bytes]] = []
    try:
        wait_bound(port, follow)
        faults = [a for f in FAULTS for a in ("--fault", f)]
        vehicles.append(feed_sim(port, "--profile", "turns", "--duration", "5", *sign, *faults,
                                 "--fault-rate", "25"))
        out1, err1 = vehicles[0].communicate(timeout=60)  # it ends after 5 s of flight
        assert vehicles[0].returncode == 0 and b"bad packets" in out1, err1
        time.sleep(2.5)  # silent: lost, eased to neutral
        vehicles.append(feed_sim(port, "--profile", "turns", "--duration", "60", *sign))
        _, err = follow.communicate(timeout=120)
        assert follow.returncode == EXIT_OK, err
        stop(vehicles[1])
    finally:
        for p in (follow, *vehicles):
            if p.poll() is None:
                p.kill()
                p.communicate()
    s, rows = read_run(out)
    assert_safe(s, rows, platform)
    feed = s["feed"]
    for kind, reason in REASON.items():
        assert feed["drops"][reason] > 0, (kind, feed["drops"])
    assert feed["source"] == [1, 1] and feed["signing"]
    assert [e["event"] for e in feed["events"]] == ["locked 1:1", "started", "lost", "recovered"]
    assert s["cue"]["fade_outs"] == 1 and s["cue"]["fade_ins"] == 2
    assert len(s["follow"]["loss_to_neutral_s"]) == 1
    # The bad packets ask for 0.3 rad of roll or NaN; the genuine flight's cue stays small.
    assert s["follow"]["max_excursion_deg"] < 10.0


def test_a_stop_is_seen_within_a_slice_whatever_the_rate() -> None:
    # At 2 Hz a sample is due every 0.5 s; a stop asked for mid-wait ends the run at once.
    from hil.mavlink.flights import Flight
    from hil.mavlink.profiles import PROFILES
    from hil.mavlink.publish import publish

    class Quiet:
        def __getattr__(self, name: str) -> object:
            return lambda *a, **k: None

    now = [0.0]
    asked: list[float] = []

    def sleep(dt: float) -> None:
        asked.append(dt)
        now[0] += dt

    report = publish(Quiet(), Flight(PROFILES["turns"]), rate_hz=2.0, duration_s=None,
                     clock=lambda: now[0], sleep=sleep,
                     stop=lambda: "SIGINT" if now[0] >= 0.75 else None)
    assert report.stopped_by == "SIGINT" and report.samples == 2  # t = 0 and 0.5 s
    assert max(asked) <= 0.1 + 1e-12 and now[0] < 0.75 + 0.1 + 1e-9
