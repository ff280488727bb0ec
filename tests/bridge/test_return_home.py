"""A stop request at any tick of any named trajectory (and of a follow) returns home, jerk-limited.

Each case stops a run on the mirror backend and the stepped clock at one tick and reads the
run's own ``telemetry.csv``. The commanded pose's third finite difference over a tick,
Δ³p/dt³, is a weighted mean of the jerk over three ticks, so a jerk-limited command keeps it
within the jerk limit; a one-tick stop (a velocity step) puts it at v/dt², tens of times over.
Bounding it also bounds each tick's change of the differenced acceleration by j·dt and of the
differenced velocity by what that acceleration allows: both are continuous across the stop.
The last cases plan a run faster than the return's limits, to reach its last resorts.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from hil.clock import SteppedClock
from hil.config import Config
from hil.errors import EXIT_INTERRUPTED
from hil.geometry import Platform
from hil.mavlink.cue import MotionCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.live import LiveMotion
from hil.mavlink.sender import SyntheticFlight
from hil.motion import MotionSource, PlannedMotion, plan_run
from hil.runloop import Runner, RunResult
from hil.stopflag import StopFlag
from hil.workspace import evaluate
from tests.bridge.recording import Recorder
from trajectories import library
from trajectories.planner import plan_move

RATE_HZ = 50.0
DT_S = 1.0 / RATE_HZ
POSE_COLS = tuple(f"cmd_{p}" for p in ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad"))
# Telemetry keeps 9 significant digits of the pose: a third difference of such values is off
# by up to 8 of its last digits (0.3 m, 0.5 rad: under 1e-8).
D3_NOISE = 1e-8
# Stops per named trajectory, spread over its whole run (ramp-in, run, park), and every other
# tick of test2's 2.7 s to 3.7 s, where the return's first move once asked a leg for 0.11 m/s.
STOPS_PER_RUN = 40
AUDIT_WINDOW = range(135, 186, 2)


def _stopped_run(config: Config, platform: Platform, source: Callable[[np.ndarray], MotionSource],
                 clock: SteppedClock, stop_tick: int,
                 out: Path) -> tuple[RunResult, Recorder, list[dict[str, str]]]:
    flag = StopFlag()

    def hook(k: int, _t: float) -> None:
        if k == stop_tick:
            flag.request("SIGINT")

    backend = Recorder(config, platform)
    result = Runner(config, platform, backend, clock, source,
                    rate_hz=RATE_HZ, out_dir=out, stop=flag, on_tick=hook, clock_name="sim").run()
    with (out / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return result, backend, rows


def _check_return(config: Config, result: RunResult, backend: Recorder, rows: list[dict[str, str]],
                  stop_tick: int) -> tuple[float, float]:
    """Every property of a controlled stop at ``stop_tick``; (worst jerk / limit, worst leg speed)."""
    s = result.summary
    at = f"stop at tick {stop_tick}"
    assert result.exit_code == EXIT_INTERRUPTED, (at, s["faults"], s["events"])
    assert s["stopped_by"] == "SIGINT" and s["faults"] == [], (at, s["faults"])
    assert not any("holding" in e for e in s["events"]), (at, s["events"])
    assert "return: jerk-limited brake to rest, then home, within the limits" in s["events"], at
    assert backend.calls[-3:] == ["write", "disable", "close"], (at, backend.calls)
    assert s["limit_violations"] == 0 and s["guard_refusals"] == 0, at
    assert len(rows) > stop_tick and all(r["phase"] == "return" for r in rows[stop_tick:]), at
    assert all(r["phase"] != "return" for r in rows[:stop_tick]), at
    last = rows[-1]
    assert max(abs(float(last[c])) for c in POSE_COLS) < 1e-9, at
    assert max(abs(float(last[f"cmd_stroke{i}_m"])) for i in range(1, 7)) < 1e-9, at

    pose = np.array([[float(r[c]) for c in POSE_COLS] for r in rows])
    jerk_lim = np.asarray(config.planner.max_jerk)
    # From three ticks before the stop (the first difference that spans it) to the end.
    d3 = np.abs(np.diff(pose[max(stop_tick - 3, 0):], n=3, axis=0))
    ratio = (d3 - D3_NOISE) / (jerk_lim * DT_S**3)
    worst_jerk = float(ratio.max()) if ratio.size else 0.0
    assert worst_jerk <= 1.0 + 1e-6, (at, worst_jerk, np.unravel_index(int(ratio.argmax()), ratio.shape))

    # The legs, from the last command before the stop on: the return's own speeds. (What a
    # live source asked for before the stop is the source's business.)
    vmax = config.actuator.max_speed_m_s
    ret = rows[max(stop_tick - 1, 0):]
    legs = np.array([[float(r[f"cmd_leg{i}_m"]) for i in range(1, 7)] for r in ret])
    leg_fd = float(np.abs(np.diff(legs, axis=0)).max()) / DT_S
    leg_cmd = max(abs(float(r[f"cmd_leg_speed{i}_m_s"])) for r in ret for i in range(1, 7))
    assert leg_fd <= vmax and leg_cmd <= vmax, (at, leg_fd, leg_cmd)
    return worst_jerk, max(leg_fd, leg_cmd)


def _named_stops(config: Config, platform: Platform,
                 name: str) -> tuple[Callable[[np.ndarray], PlannedMotion], list[int]]:
    traj = library.build(name, config, platform)

    def source(start: np.ndarray) -> PlannedMotion:
        return plan_run(traj, config, platform, start, rate_hz=RATE_HZ)

    # The mirror starts at home. The last tick ends the run before a stop could come.
    last = math.floor(source(np.zeros(6)).duration_s * RATE_HZ) - 1
    stops = set(np.linspace(0, last, STOPS_PER_RUN).round().astype(int).tolist())
    if name == "test2":
        stops |= set(AUDIT_WINDOW)
    return source, sorted(stops)


@pytest.mark.parametrize("name", ["test1-fit", "test2", "spiral"])
def test_a_stop_at_any_tick_brakes_then_returns_home_within_the_limits(
        config: Config, platform: Platform, tmp_path: Path, name: str) -> None:
    source, stops = _named_stops(config, platform, name)
    worst = (0.0, 0.0)
    for k in stops:
        result, backend, rows = _stopped_run(config, platform, source, SteppedClock(), k, tmp_path / str(k))
        j, v = _check_return(config, result, backend, rows, k)
        worst = (max(worst[0], j), max(worst[1], v))
    # Braking at the jerk limit is what makes it quick, and the sweep stopped legs in full
    # motion: it must have reached both.
    assert worst[0] > 0.5 and worst[1] > 0.05, worst


class _ScriptedFeed:
    """The synthetic flight, one sample per poll, timed by the stepped clock: no sockets."""

    def __init__(self, clock: SteppedClock) -> None:
        self.clock = clock
        self.flight = SyntheticFlight(seed=7)
        self.ok = False

    def poll(self) -> VehicleSample | None:
        s = self.flight.step(DT_S)
        self.ok = True
        return VehicleSample(self.clock.now(), s.attitude_rad, s.rates_rad_s, s.specific_force_m_s2,
                             "HIGHRES_IMU", s.velocity_ned_m_s)


@pytest.mark.parametrize("stop_tick", [120, 211, 333, 467, 590, 724])
def test_a_stop_while_following_brakes_then_returns_home(
        config: Config, platform: Platform, tmp_path: Path, stop_tick: int) -> None:
    clock = SteppedClock()
    feed = _ScriptedFeed(clock)
    cue = MotionCue(config.cueing, config.mavlink, platform.neutral_pose)
    made: list[LiveMotion] = []

    def source(start: np.ndarray) -> LiveMotion:
        made.append(LiveMotion(feed, cue, config, platform, start, rate_hz=RATE_HZ))
        return made[0]

    result, backend, rows = _stopped_run(config, platform, source, clock, stop_tick, tmp_path)
    # The stop came while streaming, and the platform was moving then.
    assert rows[stop_tick - 1]["phase"] == "follow"
    moving = np.abs(np.diff([[float(r[c]) for c in POSE_COLS] for r in rows[stop_tick - 2:stop_tick]],
                            axis=0)).max()
    assert moving > 1e-5, moving
    _check_return(config, result, backend, rows, stop_tick)


# --- the last resorts: a run faster than the return's own limits -----------------------------


@pytest.mark.parametrize(("into_rise", "event"), [
    (7, "no return from motion within the limits: jerk-limited stop, then home from rest"),
    (15, "even a jerk-limited stop would leave the workspace: holding (a one-tick stop), then returning"),
])
def test_a_run_too_fast_to_return_from_takes_the_last_resorts(
        config: Config, platform: Platform, tmp_path: Path, into_rise: int, event: str) -> None:
    # A rise to the top of the workspace planned with z allowed three times the speed and six
    # times the acceleration (the same jerk), no leg limits: too fast for the return's limits.
    fast = dataclasses.replace(config.planner, max_linear_velocity_m_s=(0.31, 0.27, 0.3),
                               max_linear_acceleration_m_s2=(3.1, 2.7, 6.0))
    neutral = np.asarray(platform.neutral_pose)
    top, past = neutral.copy(), neutral.copy()
    top[2], past[2] = 0.200, 0.202
    assert bool(evaluate(platform, top).ok[0]) and not bool(evaluate(platform, past).ok[0])
    rise = plan_move(neutral, np.zeros(6), np.zeros(6), top, fast, rate_hz=RATE_HZ)

    def source(start: np.ndarray) -> PlannedMotion:
        return plan_run(rise, config, platform, start, rate_hz=RATE_HZ)

    ramp = source(np.zeros(6)).phases[0]
    assert ramp.name == "ramp-in"
    stop_tick = round(ramp.end_s * RATE_HZ) + into_rise
    result, backend, rows = _stopped_run(config, platform, source, SteppedClock(), stop_tick, tmp_path)
    s = result.summary
    assert result.exit_code == EXIT_INTERRUPTED and s["faults"] == [], s["faults"]
    assert event in s["events"], s["events"]
    assert backend.calls[-3:] == ["write", "disable", "close"]
    assert s["limit_violations"] == 0 and s["guard_refusals"] == 0
    assert max(abs(float(rows[-1][f"cmd_stroke{i}_m"])) for i in range(1, 7)) < 1e-9
    pose = np.array([[float(r[c]) for c in POSE_COLS] for r in rows])
    d3 = (np.abs(np.diff(pose[stop_tick - 3:], n=3, axis=0)) - D3_NOISE) / (
        np.asarray(config.planner.max_jerk) * DT_S**3)
    if "holding" in event:
        assert d3.max() > 10.0  # the one-tick stop: what every other case must not do
    else:
        assert d3.max() <= 1.0 + 1e-6, d3.max()
