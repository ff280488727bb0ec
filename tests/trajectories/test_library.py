from __future__ import annotations

import math

import numpy as np
import pytest

from hil.config import Config
from hil.errors import InputError, WorkspaceError
from hil.geometry import Platform
from trajectories.library import NAMES, build
from trajectories.preflight import check, require_ok
from trajectories.shapes import SpiralParams
from trajectories.spiral import reference, reference_many, smoothstep7

RATE = 50.0


def test_names(config: Config, platform: Platform) -> None:
    assert NAMES == ("test1", "test1-fit", "test2", "spiral")
    with pytest.raises(InputError, match="unknown trajectory 'test3'; allowed: test1, test1-fit"):
        build("test3", config, platform)


def test_test1_literal_is_refused_naming_leg_overshoot_and_time(
    config: Config, platform: Platform
) -> None:
    traj = build("test1", config, platform, rate_hz=RATE)
    final = traj.sample(traj.segments[2].end_s)[0]
    np.testing.assert_allclose(np.degrees(final[3:]), [15, 20, 30], atol=1e-6)
    report = check(traj, platform, RATE)
    assert not report.ok and report.first is not None
    first = report.first
    assert (first.leg, first.quantity) == (3, "stroke_max")
    assert first.value > platform.stroke_m and first.overshoot == pytest.approx(
        first.value - platform.stroke_m, abs=1e-9
    )
    # It is the roll move that runs leg 3 out of stroke, at the first tick over.
    roll = traj.segments[2]
    assert roll.start_s < first.time_s < roll.end_s
    assert abs(first.time_s * RATE - round(first.time_s * RATE)) < 1e-9
    before = check_prefix(traj, platform, first.time_s - 1 / RATE)
    assert before
    line = report.describe()
    assert "leg 3" in line and "stroke_max" in line and f"t = {first.time_s:.3f} s" in line
    with pytest.raises(WorkspaceError, match="leg 3 stroke_max"):
        require_ok(traj, platform, RATE)
    # How far it is from fitting: per limit, the tick furthest past it, all in the one line.
    # Literally, the roll move's end needs ~198 mm of stroke on leg 3 (190 available).
    speed = config.actuator.max_speed_m_s
    report = check(traj, platform, RATE, max_leg_speed_m_s=speed)
    worst = {w.quantity: w for w in report.worst}
    assert set(worst) == {"stroke_max", "platform_cone", "leg_speed"}
    w = worst["stroke_max"]
    assert w.leg == 3 and w.time_s == pytest.approx(roll.end_s) and 0.197 < w.value < 0.200
    assert w.overshoot == pytest.approx(w.value - platform.stroke_m) and w.overshoot > first.overshoot
    assert worst["platform_cone"].value > config.geometry.platform_cone_deg
    assert worst["leg_speed"].value == pytest.approx(report.peak_leg_speed_m_s)
    for w in report.worst:
        assert w.describe_short() in report.describe()
    assert "\n" not in report.describe()


def check_prefix(traj, platform, t_end):  # type: ignore[no-untyped-def]
    from hil.workspace import evaluate

    times = np.arange(0.0, t_end + 1e-12, 1 / RATE)
    return bool(evaluate(platform, traj.sample_many(times)[0]).ok.all())


@pytest.mark.parametrize("name", ["test1-fit", "test2", "spiral"])
def test_fitting_trajectories_pass_preflight_with_leg_speed(
    name: str, config: Config, platform: Platform
) -> None:
    traj = build(name, config, platform, rate_hz=RATE)
    report = require_ok(traj, platform, RATE, max_leg_speed_m_s=config.actuator.max_speed_m_s)
    assert report.ok and report.first is None
    assert min(report.margins.values()) > 0
    assert report.peak_leg_speed_m_s < config.actuator.max_speed_m_s
    assert "ok" in report.describe()


def test_test2_shape(config: Config, platform: Platform) -> None:
    traj = build("test2", config, platform, rate_hz=RATE)
    peaks = [(s.label, traj.sample((s.start_s + s.end_s) / 2)[0]) for s in traj.segments]
    yaw_out = traj.sample(traj.segments[0].end_s)[0]
    assert math.degrees(yaw_out[5]) == pytest.approx(30.0, abs=1e-6)
    assert traj.duration_s == pytest.approx(10.0, abs=1e-9)
    assert len(peaks) == 7


def test_three_dof_mode(config: Config, platform: Platform) -> None:
    traj = build("test2", config, platform, dof=3, rate_hz=RATE)
    poses = traj.sample_many(traj.tick_times())[0]
    assert np.abs(poses[:, :3] - platform.neutral_pose[:3]).max() < 1e-12
    with pytest.raises(InputError, match="--dof 3"):
        build("spiral", config, platform, dof=3)


def test_smoothstep_derivatives_match_finite_differences() -> None:
    h = 1e-6
    for tau in (0.1, 0.37, 0.5, 0.8):
        _s0, ds, dds = smoothstep7(tau)
        sp, dsp, _ = smoothstep7(tau + h)
        sm, dsm, _ = smoothstep7(tau - h)
        assert ds == pytest.approx((sp - sm) / (2 * h), abs=1e-6)
        assert dds == pytest.approx((dsp - dsm) / (2 * h), abs=1e-5)


def test_spiral_reference_derivatives(platform: Platform) -> None:
    params = SpiralParams()
    h = 1e-5
    for t in (1.0, 7.3, 12.0, 18.5):
        _p, v, a = reference(params, platform.neutral_pose, t)
        pp, vp, _ = reference(params, platform.neutral_pose, t + h)
        pm, vm, _ = reference(params, platform.neutral_pose, t - h)
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=1e-7)


SPIRAL_PATH_TOLERANCE_M = 0.1e-3
SPIRAL_PATH_TOLERANCE_RAD = math.radians(0.01)


def test_spiral_stays_near_its_parametric_path(config: Config, platform: Platform) -> None:
    params = SpiralParams()
    traj = build("spiral", config, platform, rate_hz=RATE, spiral=params)
    times = np.arange(0.0, params.duration_s, 0.005)
    got = traj.sample_many(times)[0]
    want = reference_many(params, platform.neutral_pose, times)
    assert np.abs(got - want)[:, :3].max() <= SPIRAL_PATH_TOLERANCE_M
    assert np.abs(got - want)[:, 3:].max() <= SPIRAL_PATH_TOLERANCE_RAD
    # Visible: it reaches its radius and rise, and it is not a polyline of stops.
    assert np.hypot(got[:, 0], got[:, 1]).max() == pytest.approx(params.radius_m, rel=0.02)
    speeds = np.linalg.norm(traj.sample_many(times)[1][:, :2], axis=1)
    inner = speeds[(times > 4.0) & (times < 16.0)]
    assert inner.min() > 1e-3
    end = traj.end_state
    np.testing.assert_allclose(end[0], platform.neutral_pose, atol=1e-8)


def test_the_spiral_takes_its_shape_from_the_config(platform: Platform) -> None:
    from hil.config import config_from_mapping
    from hil.errors import ConfigError

    wide = config_from_mapping({"spiral": {"radius_m": 0.06, "turns": 2, "duration_s": 12}})
    traj = build("spiral", wide, platform, rate_hz=RATE)
    got = traj.sample_many(np.arange(0.0, 12.0, 0.01))[0]
    assert np.hypot(got[:, 0], got[:, 1]).max() == pytest.approx(0.06, rel=0.02)
    assert traj.duration_s < build("spiral", config_from_mapping({}), platform,
                                   rate_hz=RATE).duration_s
    for bad, key in (({"turns": 0}, "spiral.turns"), ({"radius_m": math.nan}, "spiral.radius_m"),
                     ({"radius": 0.1}, "unknown key 'radius'")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            config_from_mapping({"spiral": bad})
