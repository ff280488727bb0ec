"""Classical washout, tested by its properties: steps, return to neutral, tilt, caps, bounds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.mavlink.coords import G0_M_S2
from hil.mavlink.decode import VehicleSample
from hil.mavlink.mavconfig import CueingConfig
from hil.mavlink.washout import Washout, expm, translational_filter

NEUTRAL = (0.0, 0.0, 0.1, 0.0, 0.0, 0.0)
LEVEL = (0.0, 0.0, -G0_M_S2)  # FRD specific force of unaccelerated level flight
# Translation only: unit scale and no tilt, so the filter itself is measured.
PURE = dataclasses.replace(CueingConfig(), translational_scale=1.0, tilt_max_deg=0.0)


def sample(f: tuple[float, float, float] = LEVEL,
           w: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> VehicleSample:
    return VehicleSample(0.0, (0.0, 0.0, 0.0), w, f, "test")


def run(wo: Washout, s: VehicleSample, seconds: float, dt: float = 0.01) -> np.ndarray:
    return np.array([wo.step(s, dt).pose.copy() for _ in range(round(seconds / dt))])


def test_expm_matches_closed_form() -> None:
    a = np.array([[0.0, 1.0], [-4.0, 0.0]])  # harmonic oscillator, ω = 2
    t = 0.7
    expected = np.array([[math.cos(2 * t), math.sin(2 * t) / 2],
                         [-2 * math.sin(2 * t), math.cos(2 * t)]])
    assert np.allclose(expm(a * t), expected, atol=1e-12)


def test_level_flight_stays_exactly_at_neutral() -> None:
    poses = run(Washout(CueingConfig(), NEUTRAL), sample(), 10.0)
    assert np.array_equal(poses, np.tile(NEUTRAL, (len(poses), 1)))


def test_sustained_surge_step_moves_forward_then_returns_to_neutral() -> None:
    poses = run(Washout(PURE, NEUTRAL), sample((0.5, 0.0, -G0_M_S2)), 60.0)
    x = poses[:, 0]
    peak = int(np.argmax(x))
    # Forward acceleration moves the platform forward first (onset cue).
    assert 0.05 < x[peak] < 0.065
    assert 1.0 < (peak + 1) * 0.01 < 2.5
    # Third-order high-pass: back to neutral (a second-order one would hold a/ωn² = 8 cm).
    assert abs(x[-1]) < 1e-4
    assert abs(x[-1]) < 0.01 * x[peak]
    assert np.allclose(poses[:, 1:], np.tile(NEUTRAL[1:], (len(poses), 1)), atol=1e-12)


def test_step_response_matches_the_continuous_filter() -> None:
    # pos(t) = a·h(t) with h the impulse response of 1/((s + ω)²(s + ωb)); closed form
    # by partial fractions for ζ = 1.
    w, wb, a = 2.5, 0.25, 0.5
    poses = run(Washout(PURE, NEUTRAL), sample((a, 0.0, -G0_M_S2)), 5.0, dt=0.02)
    t = 0.02 * np.arange(1, len(poses) + 1)
    d = wb - w
    h = (np.exp(-wb * t) - np.exp(-w * t)) / d**2 + t * np.exp(-w * t) / d
    assert np.allclose(poses[:, 0], a * h, atol=1e-9)


def test_step_response_does_not_depend_on_the_loop_rate() -> None:
    s = sample((0.3, -0.2, -G0_M_S2 + 0.4))
    fast = run(Washout(PURE, NEUTRAL), s, 3.0, dt=0.005)
    slow = run(Washout(PURE, NEUTRAL), s, 3.0, dt=0.02)
    assert np.allclose(fast[3::4], slow, atol=1e-10)


def test_velocity_and_acceleration_are_the_pose_derivatives() -> None:
    wo = Washout(CueingConfig(), NEUTRAL)
    dt = 0.002
    outs = []
    for k in range(3000):
        t = k * dt
        # Smooth input: no rate-limiter kinks, so finite differences are fair.
        f = (0.3 * math.sin(1.3 * t), 0.2 * math.sin(0.7 * t), -G0_M_S2 + 0.3 * math.sin(2 * t))
        w = (0.05 * math.sin(0.9 * t), 0.04 * math.cos(1.1 * t), 0.03 * math.sin(0.5 * t))
        outs.append(wo.step(sample(f, w), dt))
    pose = np.array([o.pose for o in outs])
    vel = np.array([o.vel for o in outs])
    acc = np.array([o.acc for o in outs])
    dpose = np.diff(pose, axis=0) / dt
    mid_vel = (vel[1:] + vel[:-1]) / 2
    assert np.allclose(dpose, mid_vel, atol=2e-4)
    dvel = np.diff(vel[:, :3], axis=0) / dt
    assert np.allclose(dvel, (acc[1:, :3] + acc[:-1, :3]) / 2, atol=2e-3)


@settings(max_examples=30)
@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_tilt_settles_at_asin_of_the_scaled_specific_force(ax: float, ay: float) -> None:
    cfg = CueingConfig()
    wo = Washout(cfg, NEUTRAL)
    run(wo, sample((ax, ay, -G0_M_S2)), 60.0, dt=0.1)
    s = cfg.translational_scale
    # Forward specific force → nose up (negative FLU pitch); FRD +y (rightward)
    # → right side down (negative FLU roll).
    assert wo.tilt_rad[1] == pytest.approx(-math.asin(s * ax / G0_M_S2), abs=1e-6)
    assert wo.tilt_rad[0] == pytest.approx(math.asin(-s * ay / G0_M_S2), abs=1e-6)
    # The platform rests at the tilt, translation back at neutral.
    last = wo.last.pose
    assert np.allclose(last[:3], NEUTRAL[:3], atol=2e-3)
    assert last[4] == pytest.approx(wo.tilt_rad[1], abs=1e-9)


@given(
    st.lists(st.tuples(st.floats(-60, 60), st.floats(-60, 60)), min_size=1, max_size=40),
    st.sampled_from([0.005, 0.02, 0.05]),
)
def test_tilt_rate_never_exceeds_the_limit_and_tilt_is_capped(
    forces: list[tuple[float, float]], dt: float
) -> None:
    cfg = CueingConfig()
    wo = Washout(cfg, NEUTRAL)
    limit = math.radians(cfg.tilt_rate_limit_deg_s)
    cap = math.radians(cfg.tilt_max_deg)
    prev = wo.tilt_rad
    for fx, fy in forces:
        for _ in range(10):
            wo.step(sample((fx, fy, -G0_M_S2)), dt)
            tilt = wo.tilt_rad
            assert np.all(np.abs(tilt - prev) <= limit * dt * (1 + 1e-9))
            assert np.all(np.abs(tilt) <= cap + 1e-12)
            prev = tilt


def test_large_sustained_acceleration_tilts_to_the_cap_at_the_rate_limit() -> None:
    cfg = CueingConfig()
    wo = Washout(cfg, NEUTRAL)
    dt = 0.02
    pitch = []
    for _ in range(round(10.0 / dt)):
        wo.step(sample((40.0, 0.0, -G0_M_S2)), dt)
        pitch.append(wo.tilt_rad[1])
    rate = math.radians(cfg.tilt_rate_limit_deg_s)
    # After the low-pass has risen, the tilt ramps at exactly the limit...
    assert pitch[100] - pitch[101] == pytest.approx(rate * dt, rel=1e-9)
    # ...until it reaches the cap and holds there.
    assert pitch[-1] == pytest.approx(-math.radians(cfg.tilt_max_deg), abs=1e-12)


def test_sustained_turn_rate_washes_out_to_neutral() -> None:
    wo = Washout(CueingConfig(), NEUTRAL)
    poses = run(wo, sample(w=(0.0, 0.0, 0.2)), 40.0, dt=0.02)
    yaw = poses[:, 5]
    # FRD yaw rate to the right is a negative FLU yaw.
    assert yaw.min() < -0.02
    assert abs(yaw[-1]) < 1e-5


def test_three_dof_never_translates_and_rotates_like_six_dof() -> None:
    cfg = CueingConfig()
    three = Washout(cfg, NEUTRAL, dof=3)
    six = Washout(cfg, NEUTRAL, dof=6)
    rng = np.random.default_rng(3)
    for _ in range(500):
        f = (rng.normal(0, 3), rng.normal(0, 3), -G0_M_S2 + rng.normal(0, 3))
        w = (rng.normal(0, 0.5), rng.normal(0, 0.5), rng.normal(0, 0.5))
        a, b = three.step(sample(f, w), 0.02), six.step(sample(f, w), 0.02)
        assert np.array_equal(a.pose[:3], np.array(NEUTRAL[:3]))
        assert not a.vel[:3].any() and not a.acc[:3].any()
        assert np.allclose(a.pose[3:], b.pose[3:], atol=1e-12)
    assert np.abs(six.last.pose[:3] - np.array(NEUTRAL[:3])).max() > 1e-3


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError):
        Washout(CueingConfig(), NEUTRAL, dof=4)
    wo = Washout(CueingConfig(), NEUTRAL)
    with pytest.raises(ValueError):
        wo.step(sample(), 0.0)
    with pytest.raises(ValueError):
        wo.step(sample((math.nan, 0.0, 0.0)), 0.02)


def _translation_bound(cfg: CueingConfig, dt: float) -> float:
    """max |position| for any input bounded by the limit: the discrete impulse response's ℓ1 norm."""
    lti, _ = translational_filter(cfg)
    ad, bd = lti.discrete(dt)
    x = bd.copy()
    total = 0.0
    for _ in range(round(200.0 / dt)):
        total += abs(x[1])
        x = ad @ x
    return cfg.translational_limit_m_s2 * total


finite = st.floats(-1e12, 1e12, allow_nan=False)


@given(st.lists(st.tuples(finite, finite, finite, finite, finite, finite), min_size=1,
                max_size=60))
def test_output_is_finite_and_bounded_for_any_finite_input(
    inputs: list[tuple[float, float, float, float, float, float]]
) -> None:
    cfg = CueingConfig()
    dt = 0.02
    wo = Washout(cfg, NEUTRAL)
    bound = _translation_bound(cfg, dt)
    for fx, fy, fz, p, q, r in inputs:
        for _ in range(5):
            out = wo.step(sample((fx, fy, fz), (p, q, r)), dt)
            assert np.all(np.isfinite(out.pose)) and np.all(np.isfinite(out.vel))
            assert np.all(np.isfinite(out.acc))
            assert np.all(np.abs(out.pose[:3] - np.array(NEUTRAL[:3])) <= bound * (1 + 1e-9))
            # Rotation: the limited Euler rate through s/(s+ω)², whose ℓ1 norm is
            # 2/(eω) for ζ = 1, plus the tilt cap.
            rot = cfg.rotational_limit_rad_s * 2 / (math.e * cfg.rotational_hp_omega_rad_s)
            assert np.all(np.abs(out.pose[3:]) <= (rot + math.radians(cfg.tilt_max_deg)) * (1 + 1e-9))


def test_translation_bound_is_a_platform_sized_number() -> None:
    # Defaults keep the translational excursion to a few centimetres.
    assert 0.04 < _translation_bound(CueingConfig(), 0.02) < 0.12
