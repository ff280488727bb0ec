"""``stewart-hil follow`` end to end: a synthetic vehicle over real UDP on 127.0.0.1.

The vehicle runs in a thread (``MotionSender`` + ``SyntheticFlight``) while the
command runs in the test's main thread (it installs signal handlers), on the
``mirror`` backend at 50 Hz on the wall clock. The vehicle times its pause from
the bridge's first HEARTBEAT.

The last tests drive :class:`LiveMotion` with a scripted feed on the stepped
clock: no sockets, and the same ticks give the same commands.
"""

from __future__ import annotations

import csv
import json
import math
import random
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil.backends import create_backend
from hil.cli import main
from hil.clock import SteppedClock
from hil.config import Config
from hil.errors import EXIT_OK, EXIT_USAGE
from hil.geometry import Platform
from hil.mavlink.cue import MotionCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.live import MAX_CATCH_UP_TICKS, NEUTRAL_TOL, LiveMotion
from hil.mavlink.sender import FAULTS, MotionSender, SyntheticFlight
from hil.runloop import Runner
from hil.workspace import evaluate
from trajectories.planner import plan_move

KEY = bytes(range(100, 132))
NEUTRAL = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
POSE_COLS = ("cmd_x_m", "cmd_y_m", "cmd_z_m", "cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad")
BRIDGE_SYSID = 250
# Every reason the faults below must produce, by the name the feed counts them under.
FAULT_REASONS = ("garbage", "crc", "nan", "absurd_attitude", "absurd_accel", "time_backwards",
                 "other_source", "unsigned", "bad_signature")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Vehicle(threading.Thread):
    """A fixed-wing at 50 Hz with a 1 Hz HEARTBEAT; optionally faults, signing, a pause."""

    def __init__(self, port: int, *, key: bytes | None = None, faults: bool = False,
                 pause_at_s: float | None = None, pause_for_s: float = 0.0) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.key = key
        self.faults = faults
        self.pause_at_s = pause_at_s  # after the bridge's first heartbeat
        self.pause_for_s = pause_for_s
        self.halt = threading.Event()
        self.bridge_heartbeats = 0
        self.first_bridge_heartbeat: float | None = None
        self.paused_ticks = 0
        self.error: BaseException | None = None

    def _paused(self, now: float) -> bool:
        if self.pause_at_s is None or self.first_bridge_heartbeat is None:
            return False
        start = self.first_bridge_heartbeat + self.pause_at_s
        return start <= now < start + self.pause_for_s

    def run(self) -> None:
        try:
            self._fly()
        except BaseException as exc:  # reported by the test, not lost in the thread
            self.error = exc

    def _fly(self) -> None:
        period = 0.02
        rng = random.Random(5)
        flight = SyntheticFlight(seed=2)
        with MotionSender(f"udpout:127.0.0.1:{self.port}", signing_key=self.key) as snd:
            start = time.monotonic()
            next_tick = next_heartbeat = start
            k = 0
            while not self.halt.is_set():
                now = time.monotonic()
                for msg in snd.receive():
                    if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == BRIDGE_SYSID:
                        self.bridge_heartbeats += 1
                        if self.first_bridge_heartbeat is None:
                            self.first_bridge_heartbeat = now
                state = flight.step(period)
                if self._paused(now):
                    self.paused_ticks += 1
                else:
                    if now >= next_heartbeat:
                        snd.heartbeat()
                        next_heartbeat = now + 1.0
                    snd.send_state(now - start, state)
                    if self.faults and k % 4 == 0:
                        # Round robin, so every kind is sent whatever the timing.
                        snd.send_fault(FAULTS[(k // 4) % len(FAULTS)], now - start, rng)
                k += 1
                next_tick += period
                time.sleep(max(0.0, next_tick - time.monotonic()))


@contextmanager
def flying(vehicle: Vehicle) -> Iterator[Vehicle]:
    vehicle.start()
    try:
        yield vehicle
    finally:
        vehicle.halt.set()
        vehicle.join(timeout=5)
    assert vehicle.error is None, vehicle.error


def follow(port: int, out: Path, *extra: str) -> tuple[int, dict[str, Any], list[dict[str, str]]]:
    code = main(["follow", f"udpin:127.0.0.1:{port}", "--backend", "mirror", "--rate", "50",
                 "--out", str(out), "--quiet", *extra])
    summary = json.loads((out / "summary.json").read_text())
    rows = list(csv.DictReader((out / "telemetry.csv").open()))
    return code, summary, rows


def poses(rows: list[dict[str, str]], phase: str | None = None) -> np.ndarray:
    return np.array([[float(r[c]) for c in POSE_COLS] for r in rows
                     if phase is None or r["phase"] == phase])


def times(rows: list[dict[str, str]], phase: str | None = None) -> np.ndarray:
    """Motion time, in which the run's events are stamped: the tick time less the deadlines
    skipped so far (on a loaded machine a tick can skip, and then the two part)."""
    lag = np.cumsum([int(r["skipped"] or 0) for r in rows]) / 50.0  # follow(): --rate 50
    t = np.array([float(r["t_s"]) for r in rows]) - lag
    return t[[phase is None or r["phase"] == phase for r in rows]]


def event_times(summary: dict[str, Any], name: str) -> list[float]:
    return [e["t_s"] for e in summary["follow"]["events"] if e["event"] == name]


def assert_safe(summary: dict[str, Any], rows: list[dict[str, str]], platform: Platform) -> None:
    assert summary["limit_violations"] == 0
    assert summary["guard_refusals"] == 0
    assert summary["faults"] == []
    # Every leg within the planner's leg speed, whatever the cue asked.
    assert summary["follow"]["ticks_over_leg_limit"] == 0
    p = poses(rows)
    assert np.isfinite(p).all()
    assert bool(evaluate(platform, p).ok.all())  # every commanded pose inside the workspace
    strokes = np.array([[float(r[f"cmd_stroke{i}_m"]) for i in range(1, 7)] for r in rows])
    assert strokes.min() >= -1e-9 and strokes.max() <= platform.stroke_m + 1e-9


def assert_parked(summary: dict[str, Any], rows: list[dict[str, str]]) -> None:
    assert summary["follow"]["parked"] and summary["stopped_by"] is None
    phases = [r["phase"] for r in rows]
    order = [ph for i, ph in enumerate(phases) if i == 0 or phases[i - 1] != ph]
    assert order == ["ramp-in", "follow", "park"]
    assert max(abs(float(rows[-1][f"cmd_stroke{i}_m"])) for i in range(1, 7)) < 1e-9


def ramp_s(config: Config, platform: Platform) -> float:
    z = np.zeros(6)
    return plan_move(z, z, z, NEUTRAL, config.planner, rate_hz=50.0, platform=platform).duration_s


# --- over UDP ---------------------------------------------------------------------------


def test_follows_a_synthetic_flight_on_mirror(tmp_path: Path, platform: Platform) -> None:
    port = free_port()
    with flying(Vehicle(port)) as v:
        code, s, rows = follow(port, tmp_path, "--duration", "4")
    assert code == EXIT_OK, s["faults"]
    assert_safe(s, rows, platform)
    assert_parked(s, rows)
    assert s["feed"]["source"] == [1, 1] and not s["feed"]["signing"]
    assert s["feed"]["accepted"]["ATTITUDE"] > 50 and s["feed"]["accepted"]["HIGHRES_IMU"] > 50
    assert s["feed"]["loss_events"] == 0 and s["feed"]["force_source"] == "HIGHRES_IMU"
    assert s["cue"]["fade_ins"] == 1 and s["cue"]["fade_outs"] == 0
    assert set(s["follower"]) >= {"jumps", "clamped", "braked", "mode_counts"}
    assert sum(s["follower"]["mode_counts"].values()) == s["follower"]["ticks"]
    assert s["follow"]["follow_ticks"] == 200 and s["follow"]["samples"] > 50
    dev = np.abs(poses(rows, "follow") - NEUTRAL)
    assert dev[:, :3].max() > 1e-3 or dev[:, 3:].max() > math.radians(0.05)  # it moved
    assert v.bridge_heartbeats >= 2  # and told the vehicle it is there
    # The follow phase's own leg-speed account covers every tick the loop sent (and
    # any it caught up), so it is at least what telemetry shows.
    sent = max(abs(float(r[f"cmd_leg_speed{i}_m_s"])) for r in rows if r["phase"] == "follow"
               for i in range(1, 7))
    assert s["follow"]["peak_leg_speed_m_s"] >= sent * (1 - 1e-3)


def test_feed_loss_eases_to_neutral_holds_and_fades_back_in(
        tmp_path: Path, config: Config, platform: Platform) -> None:
    port = free_port()
    # The bridge's first HEARTBEAT reaches us 0 to 1 s into the run (on its first tick
    # only if a packet of ours had already arrived). So: silent from 3 to 4 s into
    # following (the 2 s fade-in is done) for 3 s: 0.5 s to notice, 1 s to ease out,
    # then a hold; back at least 3 s before the end, so the next fade-in completes.
    vehicle = Vehicle(port, pause_at_s=ramp_s(config, platform) + 3.0, pause_for_s=3.0)
    with flying(vehicle):
        code, s, rows = follow(port, tmp_path, "--duration", "10")
    assert code == EXIT_OK, s["faults"]
    assert vehicle.paused_ticks > 100
    assert_safe(s, rows, platform)
    assert_parked(s, rows)
    assert s["feed"]["loss_events"] == 1 and s["feed"]["recoveries"] == 1
    assert [e["event"] for e in s["feed"]["events"]] == ["locked 1:1", "started", "lost",
                                                         "recovered"]
    assert s["cue"]["fade_outs"] == 1 and s["cue"]["fade_ins"] == 2
    assert s["cue"]["time_s"]["holding"] > 0.5
    f = s["follow"]
    assert len(f["loss_to_neutral_s"]) == 1 and len(f["recovery_to_following_s"]) == 2
    # Eased out over fade_out_s (1 s), not dropped: neither instant nor lingering.
    assert 0.5 * config.mavlink.fade_out_s <= f["loss_to_neutral_s"][0]
    assert f["loss_to_neutral_s"][0] <= config.mavlink.fade_out_s + 0.5
    (lost,) = event_times(s, "feed lost")
    (neutral,) = event_times(s, "at neutral")
    (holding,) = event_times(s, "cue holding")
    back = event_times(s, "feed ok")[-1]
    following = event_times(s, "cue following")[-1]
    assert lost < holding <= neutral < back < following
    t, p = times(rows), poses(rows)
    held = (t >= neutral) & (t < back)
    assert held.sum() > 10
    # "At neutral" is within NEUTRAL_TOL and at rest; from there it holds, settling the
    # last sub-micrometre (how much is left depends on when the loss fell in the fade).
    assert np.abs(p[held] - NEUTRAL).max() <= NEUTRAL_TOL
    assert np.abs(p[held][-1] - NEUTRAL).max() < 1e-9
    easing = (t >= lost) & (t < neutral)
    assert np.abs(np.diff(p[easing], axis=0)).max() < 0.01  # no jump while easing
    after = (t >= following) & (np.array([r["phase"] for r in rows]) == "follow")
    assert after.sum() > 10
    assert np.abs(p[after] - NEUTRAL).max() > 1e-4  # following again


def test_bad_packets_are_counted_and_change_nothing(tmp_path: Path, platform: Platform) -> None:
    key_file = tmp_path / "key.bin"
    key_file.write_bytes(KEY)
    port = free_port()
    out = tmp_path / "run"
    with flying(Vehicle(port, key=KEY, faults=True)):
        code, s, rows = follow(port, out, "--duration", "3", "--signing-key", str(key_file))
    assert code == EXIT_OK, s["faults"]
    assert_safe(s, rows, platform)
    assert_parked(s, rows)
    feed = s["feed"]
    assert feed["signing"] and feed["source"] == [1, 1]
    for reason in FAULT_REASONS:
        assert feed["drops"][reason] > 0, (reason, feed["drops"])
    assert feed["drops_total"] == sum(feed["drops"].values())
    # The genuine, signed stream got through alongside, and was never lost.
    assert feed["accepted"]["ATTITUDE"] > 50 and feed["loss_events"] == 0
    # The bad packets ask for 0.3 rad of roll (another system, unsigned) or NaN; the
    # washout of the genuine flight stays within a few degrees.
    assert s["follow"]["max_excursion_deg"] < 10.0


def test_three_dof_keeps_translation_at_neutral(tmp_path: Path, platform: Platform) -> None:
    port = free_port()
    with flying(Vehicle(port)):
        code, s, rows = follow(port, tmp_path, "--duration", "3", "--dof", "3")
    assert code == EXIT_OK, s["faults"]
    assert_safe(s, rows, platform)
    assert s["cue"]["dof"] == 3 and s["follow"]["dof"] == 3
    p = poses(rows, "follow")
    assert len(p) > 100
    assert np.abs(p[:, :3] - NEUTRAL[:3]).max() < 1e-9
    assert np.abs(p[:, 3:]).max() > 1e-4  # while the rotations follow


@pytest.mark.parametrize("extra", [
    ["bogus"],
    ["udpin:127.0.0.1:99999"],
    ["udpin:127.0.0.1:{port}", "--source", "0"],
    ["udpin:127.0.0.1:{port}", "--source", "1:x"],
    ["udpin:127.0.0.1:{port}", "--signing-key", "{missing}"],
    ["udpin:127.0.0.1:{port}", "--clock", "sim"],
    ["udpin:127.0.0.1:{port}", "--duration", "-1"],
    ["udpin:127.0.0.1:{port}", "--duration", "nan"],
    ["udpin:127.0.0.1:{port}", "--loss-timeout", "0"],
])
def test_bad_arguments_are_one_line_and_exit_2(extra: list[str], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    subst = {"port": str(free_port()), "missing": str(tmp_path / "no-such-key")}
    argv = [a.format(**subst) for a in extra]
    out = tmp_path / "out"
    assert main(["follow", *argv, "--out", str(out), "--quiet"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith("stewart-hil follow") and "\n" not in err
    assert not out.exists()  # refused before anything ran


# --- LiveMotion with a scripted feed on the stepped clock -------------------------------


class ScriptedFeed:
    """The synthetic flight as samples, one per poll, silent inside ``gaps`` (run time)."""

    def __init__(self, clock: SteppedClock, *, gaps: tuple[tuple[float, float], ...] = (),
                 loss_timeout_s: float = 0.5) -> None:
        self.clock = clock
        self.flight = SyntheticFlight(seed=4)
        self.gaps = gaps
        self.timeout = loss_timeout_s
        self.ok = False
        self.polls = 0
        self._last: float | None = None

    def poll(self) -> VehicleSample | None:
        self.polls += 1
        now = self.clock.now()
        if any(a <= now < b for a, b in self.gaps):
            self.ok = self._last is not None and now - self._last <= self.timeout
            return None
        s = self.flight.step(0.02)
        self._last, self.ok = now, True
        return VehicleSample(now, s.attitude_rad, s.rates_rad_s, s.specific_force_m_s2,
                             "HIGHRES_IMU", s.velocity_ned_m_s)


def scripted_run(config: Config, platform: Platform, *, dof: int = 6,
                 gaps: tuple[tuple[float, float], ...] = ()) -> tuple[dict[str, Any], LiveMotion]:
    clock = SteppedClock()
    feed = ScriptedFeed(clock, gaps=gaps)
    cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose, dof=dof)
    made: list[LiveMotion] = []

    def factory(start: np.ndarray) -> LiveMotion:
        made.append(LiveMotion(feed, cue, config, platform, start, rate_hz=50.0, duration_s=8.0))
        return made[0]

    result = Runner(config, platform, create_backend("mirror", config, platform), clock,
                    factory, rate_hz=50.0, clock_name="sim").run()
    assert result.exit_code == EXIT_OK, result.summary["faults"]
    return result.summary, made[0]


def test_live_motion_is_deterministic_and_parks_within_the_leg_limits(
        config: Config, platform: Platform) -> None:
    s1, m1 = scripted_run(config, platform, gaps=((4.0, 6.5),))
    s2, m2 = scripted_run(config, platform, gaps=((4.0, 6.5),))
    assert m1.summary() == m2.summary()
    for key in ("ticks", "max_err_mm", "max_err_deg", "peak_leg_speed_m_s"):
        assert s1[key] == s2[key], key
    assert s1["limit_violations"] == 0 and s1["guard_refusals"] == 0
    f = m1.summary()
    assert f["parked"] and f["follow_ticks"] == 400
    assert len(f["loss_to_neutral_s"]) == 1 and len(f["recovery_to_following_s"]) == 2
    # The loss is noticed loss_timeout_s after the last sample, then eased out.
    silence = f["silence_to_neutral_s"][0]
    assert config.mavlink.loss_timeout_s < silence <= (config.mavlink.loss_timeout_s
                                                       + config.mavlink.fade_out_s + 0.3)
    # Ramp-in and park are planned straight from rest, held to the leg limits, and the
    # follower holds the legs to them too (to the planned moves' sampling margin).
    assert s1["peak_leg_speed_m_s"] <= config.planner.max_leg_speed_m_s * 1.001
    assert f["ticks_over_leg_limit"] == 0


def test_skipped_ticks_advance_the_follower_once_each(config: Config, platform: Platform) -> None:
    clock = SteppedClock()
    feed = ScriptedFeed(clock)
    cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose)
    m = LiveMotion(feed, cue, config, platform, NEUTRAL, rate_hz=50.0)
    assert m.phase(0.0) == "follow" and m.duration_s is None  # already at neutral: no ramp
    ticks = [0, 1, 2, 7, 8, 8 + MAX_CATCH_UP_TICKS + 30, 9 + MAX_CATCH_UP_TICKS + 30]
    for k in ticks:
        clock.sleep_until(k * 0.02)
        m.sample(k * 0.02)
    assert m.follower.ticks == ticks[-1] - 30
    assert m.catch_up_ticks == 4 + MAX_CATCH_UP_TICKS - 1
    assert m.dropped_ticks == 30
    assert feed.polls == len(ticks)  # one poll per call, never one per caught-up tick
    assert not m.finished(ticks[-1] * 0.02)
