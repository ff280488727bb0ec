import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hil.backends import create_backend
from hil.backends.base import BackendOptions, Setpoint
from hil.clock import SteppedClock
from hil.config import Config
from hil.errors import EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK, InputError
from hil.geometry import Platform
from hil.kinematics import inverse_kinematics
from hil.motion import PlannedMotion, plan_run
from hil.runloop import Runner
from hil.stopflag import StopFlag
from hil.telemetry import COLUMNS
from tests.bridge.recording import Recorder
from trajectories import library

REQUIRED = (
    ["t_s"] + [f"cmd_{p}" for p in ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")]
    + [f"cmd_leg{i}_m" for i in range(1, 7)] + [f"pwm{i}_us" for i in range(1, 7)]
    + [f"meas_leg{i}_m" for i in range(1, 7)]
    + [f"meas_{p}" for p in ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")] + ["late_ms"]
)
SUMMARY_KEYS = ("ticks", "rate_hz", "duration_s", "overruns", "late_p50_ms", "late_p99_ms",
                "late_max_ms", "max_err_mm", "max_err_deg", "limit_violations",
                "peak_leg_speed_m_s", "peak_leg_force_n", "faults", "backend")


def _runner(config: Config, platform: Platform, name: str, out: Path | None, **kw: object) -> Runner:
    traj = library.build(name, config, platform)

    def source(start: np.ndarray) -> PlannedMotion:
        return plan_run(traj, config, platform, start, rate_hz=50.0)

    backend = kw.pop("backend", None) or create_backend("mirror", config, platform)
    return Runner(config, platform, backend, SteppedClock(), source, out_dir=out,  # type: ignore[arg-type]
                  clock_name="sim", **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["test1-fit", "test2", "spiral"])
def test_full_chain_on_mirror(config: Config, platform: Platform, tmp_path: Path, name: str) -> None:
    result = _runner(config, platform, name, tmp_path).run()
    s = result.summary
    assert result.exit_code == EXIT_OK, s["faults"]
    for key in SUMMARY_KEYS:
        assert key in s
    assert s["limit_violations"] == 0 and s["faults"] == []
    assert s["backend"] == "mirror" and s["rate_hz"] == 50.0
    assert s["max_err_mm"] < 2.0 and s["max_err_deg"] < 0.5
    by = s["max_err_by_phase"]
    assert list(by) == ["ramp-in", "run", "park"]
    assert max(v["mm"] for v in by.values()) == s["max_err_mm"]
    assert max(v["deg"] for v in by.values()) == s["max_err_deg"]
    assert 0 < s["peak_leg_speed_m_s"] <= config.actuator.max_speed_m_s
    assert s["peak_leg_force_n"] is None  # the mirror measures no force
    assert s["peak_leg_force_model_n"] > 50
    with (tmp_path / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == list(COLUMNS)
    assert set(REQUIRED) <= set(rows[0])
    assert len(rows) == s["ticks"]
    # every commanded leg is the IK of the commanded pose, and inside the stroke
    for r in rows[:: max(1, len(rows) // 50)]:
        pose = [float(r[c]) for c in REQUIRED[1:7]]
        legs = [float(r[f"cmd_leg{i}_m"]) for i in range(1, 7)]
        assert np.allclose(inverse_kinematics(platform, pose)[0], legs, atol=1e-8)
        strokes = np.array(legs) - platform.home_leg_m
        assert (strokes >= -1e-9).all() and (strokes <= platform.stroke_m + 1e-9).all()
        pulses = [float(r[f"pwm{i}_us"]) for i in range(1, 7)]
        assert np.allclose(pulses, 1000 + 1000 * strokes / platform.stroke_m, atol=1e-6)
        # the rest of the servo command: 360° of screw per 5 mm of stroke, duty = pulse / 20 ms
        motor = [float(r[f"motor{i}_deg"]) for i in range(1, 7)]
        assert np.allclose(motor, strokes / 0.005 * 360.0, atol=1e-5)
        assert np.allclose([float(r[f"duty{i}"]) for i in range(1, 7)], np.array(pulses) / 20000.0,
                           atol=1e-9)
    # starts and ends at home, at rest
    for r in (rows[0], rows[-1]):
        assert max(abs(float(r[c])) for c in REQUIRED[1:7]) < 1e-9
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["ticks"] == s["ticks"]


def test_stepped_runs_are_identical(config: Config, platform: Platform, tmp_path: Path) -> None:
    a = _runner(config, platform, "test2", tmp_path / "a").run()
    b = _runner(config, platform, "test2", tmp_path / "b").run()
    assert (tmp_path / "a/telemetry.csv").read_bytes() == (tmp_path / "b/telemetry.csv").read_bytes()
    assert a.summary["max_err_mm"] == b.summary["max_err_mm"]


def test_stop_request_returns_home_then_disables(config: Config, platform: Platform,
                                                 tmp_path: Path) -> None:
    flag = StopFlag()

    def hook(k: int, t: float) -> None:
        if k == 200:  # 4 s in: the platform is up and yawing
            flag.request("SIGINT")

    result = _runner(config, platform, "test2", tmp_path, stop=flag, on_tick=hook).run()
    assert result.exit_code == EXIT_INTERRUPTED
    s = result.summary
    assert s["stopped_by"] == "SIGINT"
    assert any("controlled return home" in e for e in s["events"])
    # Braked to rest and brought home within the limits, not held still (a one-tick stop).
    assert "return: jerk-limited brake to rest, then home, within the limits" in s["events"]
    assert not any("holding" in e for e in s["events"])
    rows = list(csv.DictReader((tmp_path / "telemetry.csv").open()))
    assert rows[-1]["phase"] == "return"
    assert float(rows[-1]["t_s"]) < 12.0  # it did not finish the trajectory
    assert max(abs(float(rows[-1][f"cmd_stroke{i}_m"])) for i in range(1, 7)) < 1e-9
    assert s["limit_violations"] == 0


def test_second_stop_disables_at_once(config: Config, platform: Platform) -> None:
    flag = StopFlag()

    def hook(k: int, t: float) -> None:
        if k in (150, 160):
            flag.request("SIGTERM")

    result = _runner(config, platform, "test2", None, stop=flag, on_tick=hook).run()
    assert result.exit_code == EXIT_INTERRUPTED
    assert result.summary["ticks"] == 160
    assert any("immediate disable" in e for e in result.summary["events"])


def test_guard_stops_a_bad_trajectory_before_it_is_sent(config: Config, platform: Platform,
                                                         tmp_path: Path) -> None:
    # test1 taken literally overruns leg 3; run it without its pre-flight check.
    rec = Recorder(config, platform)
    result = _runner(config, platform, "test1", tmp_path, backend=rec).run()
    assert result.exit_code == EXIT_FAULT
    s = result.summary
    assert s["stopped_by"] == "guard"
    assert "leg 3 stroke_max" in s["faults"][0] and "nothing sent" in s["faults"][0]
    assert s["limit_violations"] == 0 and s["guard_refusals"] == 1
    top = platform.stroke_m
    assert all(-1e-9 <= x <= top + 1e-9 for sp in rec.sent for x in sp.stroke_m)
    assert max(abs(x) for x in rec.sent[-1].stroke_m) < 1e-9  # returned home
    assert rec.calls[-2:] == ["disable", "close"]


def test_backend_fault_ends_with_node_code_meaning(config: Config, platform: Platform) -> None:
    rec = Recorder(config, platform, fail_at=100)
    result = _runner(config, platform, "test2", None, backend=rec).run()
    assert result.exit_code == EXIT_FAULT
    assert result.summary["faults"] == ["node 3: fault 0x8611 (following error)"]
    assert rec.calls[-2:] == ["disable", "close"]


def test_mirror_lags_and_is_speed_limited(config: Config, platform: Platform) -> None:
    b = create_backend("mirror", config, platform)
    b.connect()
    fb = b.enable()
    assert fb.stroke_m == (0.0,) * 6
    b.write(Setpoint(0.0, (0.1,) * 6, (0.0,) * 6, (1500.0,) * 6))
    b.write(Setpoint(0.5, (0.1,) * 6, (0.0,) * 6, (1500.0,) * 6))
    x = b.read(0.5).stroke_m[0]
    assert x == pytest.approx(0.05, abs=1e-3)  # 0.1 m/s for 0.5 s
    b.write(Setpoint(2.0, (0.1,) * 6, (0.0,) * 6, (1500.0,) * 6))
    assert b.read(0.5).stroke_m[0] == pytest.approx(0.1, abs=1e-9)
    b.close()
    b.close()  # safe twice


def test_unknown_backend(config: Config, platform: Platform) -> None:
    with pytest.raises(InputError, match="unknown backend 'nope'; allowed: mirror, sim, can"):
        create_backend("nope", config, platform)


def test_backend_options_are_a_dict() -> None:
    o = BackendOptions({"a": 1})
    assert o.get_str("a") == "1" and o.get_str("b") is None
    assert math.isnan(float("nan"))


def test_repeat_runs_the_same_trajectory_back_to_back(config: Config, platform: Platform) -> None:
    traj = library.build("test2", config, platform)
    one = plan_run(traj, config, platform, np.zeros(6), rate_hz=50.0)
    three = plan_run(traj, config, platform, np.zeros(6), rate_hz=50.0, repeat=3)
    assert three.duration_s == pytest.approx(one.duration_s + 2 * traj.duration_s)
    assert [p.name for p in three.phases] == ["ramp-in", "run", "run", "run", "park"]
    assert len(three.trajectories()) == 3  # ramp-in, the trajectory once, park
    t = three.phases[2].start_s + 1.234
    assert np.allclose(three.sample(t)[0], traj.sample(1.234)[0])


def test_repeat_refuses_an_open_trajectory(config: Config, platform: Platform) -> None:
    from trajectories.planner import plan_move

    z = np.zeros(6)
    open_traj = plan_move(platform.neutral_pose, z, z, [0, 0, 0.05, 0, 0, 0], config.planner)
    with pytest.raises(InputError, match="cannot repeat"):
        plan_run(open_traj, config, platform, z, rate_hz=50.0, repeat=2)


def test_a_failing_source_ends_in_a_return_home(config: Config, platform: Platform) -> None:
    from hil.errors import InputError as Bad

    traj = library.build("test2", config, platform)

    class Flaky:
        name = "flaky"

        def __init__(self, start: np.ndarray) -> None:
            self.inner = plan_run(traj, config, platform, start, rate_hz=50.0)

        def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            if t > 4.0:
                raise Bad("target pose: NaN in the feed")
            return self.inner.sample(t)

        def phase(self, t: float) -> str:
            return self.inner.phase(t)

        def finished(self, t: float) -> bool:
            return self.inner.finished(t)

        def summary(self) -> dict[str, str]:
            return {"kind": "flaky"}

    rec = Recorder(config, platform)
    result = Runner(config, platform, rec, SteppedClock(), Flaky, rate_hz=50.0).run()
    s = result.summary
    assert result.exit_code == EXIT_FAULT
    assert s["stopped_by"] == "source"
    assert s["faults"] == ["motion source at t=4.020 s: target pose: NaN in the feed"]
    assert max(abs(x) for x in rec.sent[-1].stroke_m) < 1e-9  # home
    assert s["source"] == {"kind": "flaky"}


def test_a_stall_returns_home_from_where_the_legs_held(config: Config, platform: Platform) -> None:
    clock = SteppedClock()
    traj = library.build("test2", config, platform)

    def source(start: np.ndarray) -> PlannedMotion:
        return plan_run(traj, config, platform, start, rate_hz=50.0)

    def stall(k: int, t: float) -> None:
        if k == 150:
            clock.advance(0.2)  # the process did not run for 200 ms

    rec = Recorder(config, platform)
    result = Runner(config, platform, rec, clock, source, rate_hz=50.0, on_tick=stall).run()
    s = result.summary
    assert result.exit_code == EXIT_FAULT and s["stopped_by"] == "stall"
    # tick 150 was due at 3.00 s; the loop woke at 3.18 s, 9 deadlines late
    assert s["faults"][0].startswith("scheduler stalled 180 ms at t=3.180 s (9 deadlines skipped")
    # The same fault as a record: its kind, no drive in it, the text as in "faults".
    assert s["fault_records"] == [{"kind": "stall", "node": None, "code": None, "text": s["faults"][0],
                                   "link": None}]
    held = rec.sent[149].stroke_m
    # the first setpoint after the stall is where the legs held, not a jump down the timeline
    assert max(abs(a - b) for a, b in zip(rec.sent[150].stroke_m, held, strict=True)) < 1e-9
    assert max(abs(x) for x in rec.sent[-1].stroke_m) < 1e-9
    small = Runner(config, platform, Recorder(config, platform), SteppedClock(), source,
                   rate_hz=50.0).run()
    assert small.exit_code == EXIT_OK


def test_skipped_deadlines_delay_the_motion_instead_of_jumping_it(config: Config,
                                                                  platform: Platform) -> None:
    clock = SteppedClock()
    traj = library.build("test2", config, platform)

    def source(start: np.ndarray) -> PlannedMotion:
        return plan_run(traj, config, platform, start, rate_hz=50.0)

    def hiccup(k: int, t: float) -> None:
        if k == 100:
            clock.advance(0.065)  # under max_stall_s: deadlines are skipped, the run goes on

    rec = Recorder(config, platform)
    result = Runner(config, platform, rec, clock, source, rate_hz=50.0, on_tick=hiccup).run()
    s = result.summary
    # woken at 2.045 s for tick 100 (due 2.00 s): ticks 100 and 101 dropped, 102 runs
    assert result.exit_code == EXIT_OK and s["skipped"] == 2
    # The clock waited for the two skipped deadlines, then restarted on its ramp.
    assert s["resumes"]["after_stalls"] == 1 and s["resumes"]["ramp_delay_s"] > 0
    assert s["motion_delay_s"] == pytest.approx(0.04 + s["resumes"]["ramp_delay_s"])
    # no setpoint is further from the one before than a tick of top leg speed
    step = max(max(abs(a - b) for a, b in zip(x.stroke_m, y.stroke_m, strict=True))
               for x, y in zip(rec.sent, rec.sent[1:], strict=False))
    assert step <= config.actuator.max_speed_m_s / 50.0 * 1.01
    assert max(abs(x) for x in rec.sent[-1].stroke_m) < 1e-9  # and it still ends at home
