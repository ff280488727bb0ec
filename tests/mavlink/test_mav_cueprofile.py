"""Cueing profiles, per-axis output, attitude reproduction and the ground/air blend.

Properties on seeded inputs; ``ReferenceWashout`` below is the washout as it was
before profiles (issue 16), kept here so the ``default`` preset can be shown to
give the same output bit for bit.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.cli import main
from hil.config import config_from_mapping, default_config_text, load_config
from hil.errors import EXIT_OK, EXIT_USAGE, ConfigError, InputError
from hil.geometry import Platform
from hil.mavlink.attitude import (
    EXTRAPOLATE_S,
    WORKSPACE_MARGIN,
    AttitudeCue,
    Reach,
    soft_limit_tilt,
    workspace_reach,
)
from hil.mavlink.coords import G0_M_S2
from hil.mavlink.cue import MotionCue
from hil.mavlink.cueprofile import ProfiledCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.fade import Fade
from hil.mavlink.mavconfig import (
    AXES,
    BUILTIN,
    BUILTIN_TOML,
    CueingConfig,
    CueingParams,
    MavlinkConfig,
    RollAxis,
    preset_names,
    resolve,
)
from hil.mavlink.sender import SyntheticFlight
from hil.mavlink.washout import (
    _GRAVITY_UP,
    _INPUT_GUARD_M_S2,
    KNEE_FRACTION,
    CueOutput,
    Washout,
    _second_order,
    body_rates_to_euler_rates,
    rotation_zyx,
    soft_limit,
    translational_filter,
)
from hil.workspace import evaluate

NEUTRAL = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
DT = 0.02
LEVEL = (0.0, 0.0, -G0_M_S2)


def sample(f: tuple[float, float, float] = LEVEL, w: tuple[float, float, float] = (0.0, 0.0, 0.0),
           att: tuple[float, float, float] = (0.0, 0.0, 0.0), t: float = 0.0,
           landed: bool | None = None) -> VehicleSample:
    return VehicleSample(t, att, w, f, "test", landed=landed)


def with_axis(params: CueingParams, axis: str, **changes: Any) -> CueingParams:
    return dataclasses.replace(params, **{axis: dataclasses.replace(getattr(params, axis),
                                                                    **changes)})


# --- today's washout, frozen -------------------------------------------------------------


class ReferenceWashout:
    """hil/mavlink/washout.py's Washout.step before per-axis output (commit of issue 15)."""

    def __init__(self, config: CueingParams, neutral: np.ndarray, dof: int = 6) -> None:
        self.config = config
        self.dof = dof
        self.neutral = np.array(neutral, dtype=np.float64)
        self._trans, self._trans_den = translational_filter(config)
        self._rot = _second_order(config.rotational_hp_omega_rad_s, config.rotational_hp_zeta, 1.0)
        w_lp = config.tilt_lp_omega_rad_s
        self._tilt_lp = _second_order(w_lp, config.tilt_lp_zeta, w_lp * w_lp)
        self._tilt_rate = math.radians(config.tilt_rate_limit_deg_s)
        self._tilt_max = math.radians(config.tilt_max_deg)
        self.reset()

    def reset(self) -> None:
        self._xt = np.zeros((3, 3))
        self._xr = np.zeros((3, 2))
        self._xl = np.zeros((2, 2))
        self._tilt = np.zeros(2)
        self._tilt_vel = np.zeros(2)
        self._angles = np.zeros(3)

    def step(self, s: VehicleSample, dt_s: float) -> CueOutput:
        cfg = self.config
        flip = np.array([1.0, -1.0, -1.0])
        f = np.clip(np.array(s.specific_force_m_s2) * flip, -_INPUT_GUARD_M_S2, _INPUT_GUARD_M_S2)
        w = np.array(s.rates_rad_s) * flip
        pose_off, vel, acc = np.zeros(6), np.zeros(6), np.zeros(6)
        if self.dof == 6:
            a = rotation_zyx(self._angles) @ f - _GRAVITY_UP
            a = np.clip(a * cfg.translational_scale, -cfg.translational_limit_m_s2,
                        cfg.translational_limit_m_s2)
            ad, bd = self._trans.discrete(dt_s)
            self._xt = self._xt @ ad.T + np.outer(a, bd)
            a0, a1, a2 = self._trans_den
            pose_off[:3] = self._xt[:, 1]
            vel[:3] = self._xt[:, 2]
            acc[:3] = -a0 * self._xt[:, 0] - a1 * self._xt[:, 1] - a2 * self._xt[:, 2] + a
        lim = cfg.rotational_limit_rad_s
        euler_rate = np.clip(
            body_rates_to_euler_rates(self._angles, np.clip(w * cfg.rotational_scale, -lim, lim)),
            -lim, lim)
        ad, bd = self._rot.discrete(dt_s)
        self._xr = self._xr @ ad.T + np.outer(euler_rate, bd)
        wr, zr = cfg.rotational_hp_omega_rad_s, cfg.rotational_hp_zeta
        rot = self._xr[:, 1]
        rot_vel = -wr * wr * self._xr[:, 0] - 2 * zr * wr * self._xr[:, 1] + euler_rate
        rot_acc = -wr * wr * self._xr[:, 1] - 2 * zr * wr * rot_vel
        ad, bd = self._tilt_lp.discrete(dt_s)
        self._xl = self._xl @ ad.T + np.outer(f[:2] * cfg.translational_scale, bd)
        ratio = np.clip(self._xl[:, 0] / G0_M_S2, -1.0, 1.0)
        target = np.clip(np.array([math.asin(ratio[1]), -math.asin(ratio[0])]),
                         -self._tilt_max, self._tilt_max)
        step_max = self._tilt_rate * dt_s
        new_tilt = self._tilt + np.clip(target - self._tilt, -step_max, step_max)
        new_tilt_vel = (new_tilt - self._tilt) / dt_s
        tilt_acc = (new_tilt_vel - self._tilt_vel) / dt_s
        self._tilt, self._tilt_vel = new_tilt, new_tilt_vel
        pose_off[3:] = rot
        pose_off[3:5] += self._tilt
        vel[3:] = rot_vel
        vel[3:5] += self._tilt_vel
        acc[3:] = rot_acc
        acc[3:5] += tilt_acc
        self._angles = pose_off[3:].copy()
        return CueOutput(self.neutral + pose_off, vel, acc)


class ReferenceCue:
    """hil/mavlink/cue.py's MotionCue.step before profiles, on the reference washout."""

    def __init__(self, cueing: CueingParams, mav: MavlinkConfig, dof: int) -> None:
        self.washout = ReferenceWashout(cueing, NEUTRAL, dof)
        self.fade = Fade(mav.fade_out_s, mav.fade_in_s)
        self._sample: VehicleSample | None = None
        self._off = CueOutput(np.zeros(6), np.zeros(6), np.zeros(6))
        self.started = False  # MotionCue's state has left "waiting"

    def step(self, s: VehicleSample | None, ok: bool, dt_s: float) -> CueOutput:
        if s is not None:
            self._sample = s
        active = ok and self._sample is not None
        if active and self._sample is not None:
            out = self.washout.step(self._sample, dt_s)
            self._off = CueOutput(out.pose - NEUTRAL, out.vel, out.acc)
        else:
            self._off = CueOutput(self._off.pose, np.zeros(6), np.zeros(6))
        w, dw, ddw = self.fade.update(active, dt_s)
        self.started = self.started or active
        if not active and w <= 0.0 and self.started:  # "holding"
            self.washout.reset()
            self._sample = None
            self._off = CueOutput(np.zeros(6), np.zeros(6), np.zeros(6))
        o = self._off
        return CueOutput(NEUTRAL + w * o.pose, w * o.vel + dw * o.pose,
                         w * o.acc + 2.0 * dw * o.vel + ddw * o.pose)


def seeded_flight(seed: int, seconds: float) -> list[tuple[VehicleSample | None, bool]]:
    """A turning, turbulent flight at 50 Hz with two feed losses and random landed flags."""
    flight = SyntheticFlight(seed=seed, turbulence=2.0)
    rng = np.random.default_rng(seed)
    out: list[tuple[VehicleSample | None, bool]] = []
    for k in range(round(seconds / DT)):
        t = k * DT
        s = flight.step(DT)
        if 12.0 <= t < 13.2 or 20.0 <= t < 24.0:
            out.append((None, t < 12.6 or 20.0 <= t < 20.5))  # silent, then lost
            continue
        landed = (None, True, False)[int(rng.integers(3))]
        out.append((VehicleSample(t, s.attitude_rad, s.rates_rad_s, s.specific_force_m_s2,
                                  "HIGHRES_IMU", s.velocity_ned_m_s, landed), True))
    return out


@pytest.mark.parametrize("dof", [6, 3])
@pytest.mark.parametrize("seed", [1, 7])
def test_default_preset_is_todays_washout_bit_for_bit(dof: int, seed: int) -> None:
    config = load_config()  # the shipped file: profile "default", no ground table
    mav = config.mavlink
    new = MotionCue(config.cueing, mav, NEUTRAL, dof=dof)
    named = MotionCue(config.cueing, mav, NEUTRAL, dof=dof, profile="default", mode="washout")
    old = ReferenceCue(config.cueing, mav, dof)
    moved = 0.0
    for s, ok in seeded_flight(seed, 40.0):
        a, b, r = new.step(s, ok, DT), named.step(s, ok, DT), old.step(s, ok, DT)
        for got in (a, b):
            assert got.pose.tobytes() == r.pose.tobytes()
            assert got.vel.tobytes() == r.vel.tobytes()
            assert got.acc.tobytes() == r.acc.tobytes()
        moved = max(moved, float(np.abs(r.pose - NEUTRAL).max()))
    assert moved > 0.01  # the flight really moved the platform
    assert new.fade_outs == 2 and new.summary()["profile"] == "default"
    assert new.summary()["axis_limited_ticks"] == dict.fromkeys(AXES, 0)


# --- per-axis output ----------------------------------------------------------------------

AMPLITUDES = {"surge": 0.6, "sway": 0.6, "heave": 0.6, "roll": 0.15, "pitch": 0.15, "yaw": 0.15}


def one_axis_input(axis: str, seed: int, n: int) -> list[VehicleSample]:
    """Random smooth-ish input exciting only what feeds ``axis`` (force or rate)."""
    rng = np.random.default_rng(seed)
    amp = AMPLITUDES[axis]
    knots = rng.uniform(-amp, amp, size=n // 25 + 2)
    vals = np.interp(np.arange(n) / 25.0, np.arange(len(knots)), knots)
    out = []
    for v in vals:
        f, w = list(LEVEL), [0.0, 0.0, 0.0]
        i = AXES.index(axis)
        if i < 3:
            f[i] += float(v)
        else:
            w[i - 3] = float(v)
        out.append(sample((f[0], f[1], f[2]), (w[0], w[1], w[2])))
    return out


@settings(max_examples=20)
@given(st.sampled_from(AXES), st.integers(0, 10_000))
def test_sign_minus_one_mirrors_the_axis(axis: str, seed: int) -> None:
    base = CueingParams()
    plus, minus = Washout(base, NEUTRAL), Washout(with_axis(base, axis, sign=-1), NEUTRAL)
    i = AXES.index(axis)
    for s in one_axis_input(axis, seed, 400):
        a, b = plus.step(s, DT), minus.step(s, DT)
        assert b.pose[i] - NEUTRAL[i] == pytest.approx(-(a.pose[i] - NEUTRAL[i]), abs=1e-15)
        assert b.vel[i] == -a.vel[i] and b.acc[i] == -a.acc[i]
    assert abs(plus.last.pose[i] - NEUTRAL[i]) + abs(plus.last.vel[i]) > 0  # it was excited


@settings(max_examples=20)
@given(st.sampled_from(AXES), st.integers(0, 10_000), st.floats(0.0, 2.0))
def test_gain_scales_the_small_signal_output(axis: str, seed: int, gain: float) -> None:
    base = CueingParams()
    one, scaled = Washout(base, NEUTRAL), Washout(with_axis(base, axis, gain=gain), NEUTRAL)
    i = AXES.index(axis)
    for s in one_axis_input(axis, seed, 400):
        a, b = one.step(s, DT), scaled.step(s, DT)
        assert b.pose[i] - NEUTRAL[i] == pytest.approx(gain * (a.pose[i] - NEUTRAL[i]),
                                                       rel=1e-9, abs=1e-15)
        assert b.vel[i] == pytest.approx(gain * a.vel[i], rel=1e-9, abs=1e-15)


def test_gain_scales_every_rotation_at_once_for_small_signals() -> None:
    # Rotations couple through the Euler-rate map, second order in a small signal. (With
    # translation, the platform's tilt turns gravity into the translational channel's
    # input, which is first order: that is what the washout means by R_s·f − g.)
    rng = np.random.default_rng(11)
    base = CueingParams()
    half = base
    for axis in AXES:
        half = with_axis(half, axis, gain=0.5)
    one, scaled = Washout(base, NEUTRAL, dof=3), Washout(half, NEUTRAL, dof=3)
    for _ in range(500):
        f = (rng.normal(0, 0.05), rng.normal(0, 0.05), -G0_M_S2 + rng.normal(0, 0.05))
        w = tuple(float(v) for v in rng.normal(0, 0.01, 3))
        a, b = one.step(sample(f, w), DT), scaled.step(sample(f, w), DT)  # type: ignore[arg-type]
        assert np.allclose(b.pose - NEUTRAL, 0.5 * (a.pose - NEUTRAL), rtol=1e-3, atol=1e-7)


def test_translation_washout_off_holds_a_sustained_acceleration_on_returns_it() -> None:
    pure = dataclasses.replace(CueingParams(), translational_scale=1.0, tilt_max_deg=0.0)
    for axis in ("surge", "sway", "heave"):
        i = AXES.index(axis)
        f = list(LEVEL)
        f[i] += 0.4 * (-1 if axis == "heave" else 1)  # FRD z down: -0.4 is up
        s = sample((f[0], f[1], f[2]))
        on, off = Washout(pure, NEUTRAL), Washout(with_axis(pure, axis, washout=False), NEUTRAL)
        for _ in range(round(60.0 / DT)):
            a, b = on.step(s, DT), off.step(s, DT)
        flu = 0.4 if axis != "sway" else -0.4  # FRD y right is FLU −y
        assert abs(a.pose[i] - NEUTRAL[i]) < 1e-4  # third order: back to neutral
        held = flu / pure.translational_hp_omega_rad_s**2  # second order: a/ωn²
        assert b.pose[i] - NEUTRAL[i] == pytest.approx(held, rel=1e-6)
        assert abs(b.vel[i]) < 1e-9 and abs(b.acc[i]) < 1e-9
        # The other axes are not touched by the switch.
        others = [j for j in range(6) if j != i]
        assert np.array_equal(a.pose[others], b.pose[others])


def test_rotation_washout_off_holds_a_bank_on_returns_it() -> None:
    base = CueingParams()
    for axis in ("roll", "pitch", "yaw"):
        i = AXES.index(axis)
        w = [0.0, 0.0, 0.0]
        w[i - 3] = 0.2
        pulse, rest = sample(w=(w[0], w[1], w[2])), sample()
        on, off = Washout(base, NEUTRAL), Washout(with_axis(base, axis, washout=False), NEUTRAL)
        for k in range(round(40.0 / DT)):
            s = pulse if k < round(1.0 / DT) else rest
            a, b = on.step(s, DT), off.step(s, DT)
        flip = 1.0 if axis == "roll" else -1.0  # FRD → FLU
        assert abs(a.pose[i]) < 1e-5
        # scale 0.5 × 0.2 rad/s × 1 s, held
        assert b.pose[i] == pytest.approx(flip * 0.5 * 0.2 * 1.0, rel=1e-9)
        assert b.vel[i] == 0.0


def test_a_held_turn_stops_at_the_limit_smoothly_and_is_counted() -> None:
    cfg = with_axis(CueingParams(), "yaw", washout=False, limit_deg=10.0)
    wo = Washout(cfg, NEUTRAL)
    dt = 0.01
    outs = [wo.step(sample(w=(0.0, 0.0, 0.3)), dt) for _ in range(round(5.0 / dt))]
    yaw = np.array([o.pose[5] for o in outs])
    vel = np.array([o.vel[5] for o in outs])
    limit = math.radians(10.0)
    assert np.all(np.abs(yaw) <= limit * (1 + 1e-12))
    assert yaw[-1] == pytest.approx(-limit, abs=1e-12) and vel[-1] == 0.0
    # No step in the target's velocity where it meets the limit: the knee's curvature
    # 1/(2k) at the channel's rate (0.15 rad/s) changes it by at most rate²/(2k)·dt a tick.
    rate = 0.5 * 0.3
    k = KNEE_FRACTION * limit
    assert np.abs(np.diff(vel)).max() <= rate * rate / (2 * k) * dt * 1.01
    assert np.allclose(np.diff(yaw) / dt, (vel[1:] + vel[:-1]) / 2, atol=2e-3)
    assert wo.summary()["axis_limited_ticks"]["yaw"] > 100


@given(st.lists(st.floats(-5.0, 5.0), min_size=1, max_size=50), st.floats(0.01, 2.0))
def test_soft_limit_is_exact_inside_bounded_and_its_derivative_is_consistent(
        xs: list[float], limit: float) -> None:
    x = np.array(xs)
    lim = np.full(len(xs), limit)
    y, d1x, _, hit = soft_limit(x, np.ones_like(x), np.zeros_like(x), lim)
    inside = np.abs(x) <= (1 - KNEE_FRACTION) * limit
    assert np.array_equal(y[inside], x[inside]) and not hit[inside].any()
    assert np.all(np.abs(y) <= limit)
    assert np.all(np.sign(y) == np.sign(x))
    h = 1e-7
    y2, *_ = soft_limit(x + h, np.ones_like(x), np.zeros_like(x), lim)
    assert np.allclose((y2 - y) / h, d1x, atol=1e-5 / (KNEE_FRACTION * limit) + 1e-6)


# --- attitude reproduction ----------------------------------------------------------------

ATT = CueingParams(mode="attitude")
LIMIT = math.radians(ATT.roll.limit_deg)  # 45°, no platform reach: the configured limit only


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@settings(max_examples=60)
@given(st.lists(st.tuples(st.floats(-0.85, 0.85), st.floats(-0.85, 0.85), st.floats(-0.5, 0.5)),
                min_size=1, max_size=40),
       st.floats(-3.14, 3.14))
def test_attitude_within_the_limit_is_reproduced_exactly(
        atts: list[tuple[float, float, float]], yaw0: float) -> None:
    cue = AttitudeCue(ATT, NEUTRAL)
    first = cue.step(sample(att=(0.0, 0.0, yaw0)), DT)
    assert np.array_equal(first.pose, NEUTRAL)  # the first yaw is the zero
    yaw, yaw_rel = yaw0, 0.0
    for roll_f, pitch_f, dyaw in atts:
        if abs(yaw_rel + dyaw) < 0.85 * LIMIT:  # the relative yaw kept inside the limit
            yaw_rel += dyaw
            yaw = wrap(yaw + dyaw)
        s = sample(att=(roll_f * LIMIT, pitch_f * LIMIT, yaw), w=(0.1, -0.2, 0.3))
        out = cue.step(s, DT)
        assert np.array_equal(out.pose[:3], NEUTRAL[:3]) and not out.vel[:3].any()
        assert out.pose[3] == roll_f * LIMIT
        assert out.pose[4] == -(pitch_f * LIMIT)
        assert out.pose[5] == pytest.approx(-yaw_rel, abs=1e-12)
    assert cue.clipped_ticks == 0 and cue.summary()["attitude_max_clip_deg"] == 0.0


def test_first_yaw_is_zero_and_a_turn_through_180_stays_continuous() -> None:
    cue = AttitudeCue(dataclasses.replace(ATT, yaw=dataclasses.replace(ATT.yaw, limit_deg=180.0)),
                      NEUTRAL)
    yaws = [wrap(2.5 + 0.05 * k) for k in range(40)]  # through +π into −π
    out = [cue.step(sample(att=(0.0, 0.0, y), t=k * DT), DT).pose[5] for k, y in enumerate(yaws)]
    assert out[0] == 0.0
    assert np.allclose(np.diff(out), -0.05, atol=1e-12)  # FLU yaw is −NED yaw


def test_attitude_beyond_the_limit_is_clipped_and_counted() -> None:
    cfg = CueingParams(mode="attitude", roll=RollAxis(limit_deg=20.0))
    cue = AttitudeCue(cfg, NEUTRAL)
    lim = math.radians(20.0)
    rolls = np.radians([0.0, 10.0, 17.0, 19.0, 21.0, 25.0, 40.0, 10.0])
    outs = [cue.step(sample(att=(float(r), 0.0, 0.0), t=k * DT), DT) for k, r in enumerate(rolls)]
    got = np.array([o.pose[3] for o in outs])
    assert np.array_equal(got[[0, 1, 2, 7]], rolls[[0, 1, 2, 7]])  # below nine tenths: exact
    assert np.all(got <= lim) and got[5] == lim and got[6] == lim
    assert np.all(np.diff(got[:7]) >= 0)  # monotone through the knee
    s = cue.summary()
    assert s["attitude_clipped_ticks"] == 4 and s["attitude_clipped_samples"] == 4
    assert s["attitude_max_clip_deg"] == pytest.approx(20.0, abs=1e-9)  # 40° asked, 20° given


def test_the_platforms_reach_bounds_the_tilt_in_every_direction(platform: Platform) -> None:
    params = BUILTIN_PARAMS["attitude"]
    yaw_limit = math.radians(params.yaw.limit_deg)
    reach = workspace_reach(platform, yaw_limit)
    # Yaw and tilt share the legs: the tilt is the one reachable with yaw at its limit.
    assert reach.tilt_rad < workspace_reach(platform, 0.0).tilt_rad
    assert math.radians(20) < reach.tilt_rad <= min(reach.roll_rad, reach.pitch_rad)
    cue = AttitudeCue(params, platform.neutral_pose, reach=reach)
    rng = np.random.default_rng(5)
    tilt_lim = WORKSPACE_MARGIN * reach.tilt_rad
    assert cue.tilt_limit_rad == tilt_lim
    poses = []
    for k in range(400):
        att = (float(rng.uniform(-0.9, 0.9)), float(rng.uniform(-0.9, 0.9)),
               float(rng.uniform(-0.3, 0.3)))
        out = cue.step(sample(att=att, t=k * DT), DT)
        assert math.hypot(out.pose[3], out.pose[4]) <= tilt_lim * (1 + 1e-12)
        assert abs(out.pose[5]) <= yaw_limit
        poses.append(out.pose)
    assert bool(evaluate(platform, np.array(poses)).ok.all())
    assert cue.clipped_ticks > 300


def test_the_tilt_clip_keeps_direction_and_its_derivatives_are_consistent() -> None:
    radius = 0.3
    dt = 1e-4
    ts = np.arange(0.0, 2.0, dt)
    t = np.stack([0.4 * np.sin(1.3 * ts) + 0.05, 0.35 * np.cos(0.9 * ts)], axis=1)
    td = np.stack([0.4 * 1.3 * np.cos(1.3 * ts), -0.35 * 0.9 * np.sin(0.9 * ts)], axis=1)
    tdd = np.stack([-0.4 * 1.69 * np.sin(1.3 * ts), -0.35 * 0.81 * np.cos(0.9 * ts)], axis=1)
    out = [soft_limit_tilt(t[k], td[k], tdd[k], radius) for k in range(len(ts))]
    y = np.array([o[0] for o in out])
    yd = np.array([o[1] for o in out])
    ydd = np.array([o[2] for o in out])
    assert np.all(np.hypot(y[:, 0], y[:, 1]) <= radius * (1 + 1e-12))
    cross = y[:, 0] * t[:, 1] - y[:, 1] * t[:, 0]
    assert np.abs(cross).max() < 1e-12  # same direction
    # Integrated (trapezoid), the velocity gives the pose and the acceleration the
    # velocity: integrals, because the knee's edges put steps in the second derivative.
    def integral(v: np.ndarray) -> np.ndarray:
        return np.concatenate([np.zeros((1, 2)), np.cumsum((v[1:] + v[:-1]) / 2 * dt, axis=0)])
    assert np.abs(y - y[0] - integral(yd)).max() < 1e-6
    assert np.abs(yd - yd[0] - integral(ydd)).max() < 1e-3
    assert (np.hypot(t[:, 0], t[:, 1]) > radius).mean() > 0.3  # it did clip


def test_between_samples_the_target_moves_along_the_rates_without_steps() -> None:
    # The vehicle rolls and pitches smoothly; samples at 25 Hz, ticks at 100 Hz.
    cue = AttitudeCue(ATT, NEUTRAL)
    dt = 0.01
    outs: list[tuple[VehicleSample, CueOutput]] = []
    for k in range(400):
        t = k * dt
        ts = math.floor(t * 25.0 + 1e-9) / 25.0  # the newest sample's time
        roll, roll_d = 0.3 * math.sin(2.0 * ts), 0.6 * math.cos(2.0 * ts)
        pitch, pitch_d = 0.1 * math.cos(3.0 * ts), -0.3 * math.sin(3.0 * ts)
        # Body rates that give exactly these Euler rates (yaw rate zero).
        p = roll_d
        q = pitch_d * math.cos(roll)
        r = -q * math.tan(roll)
        s = VehicleSample(ts, (roll, pitch, 0.0), (p, q, r), LEVEL, "test")
        if outs and ts == outs[-1][0].time_s:
            s = outs[-1][0]  # held between samples, as MotionCue holds it
        outs.append((s, cue.step(s, dt)))
    pose = np.array([o.pose for _, o in outs])
    vel = np.array([o.vel for _, o in outs])
    # Consistent: the target moves as its velocity says, and its step at a new sample
    # is only the extrapolation's error over a sample period (≈ ½·acc·(1/25)²).
    jump = np.diff(pose, axis=0) - vel[:-1] * dt
    assert np.abs(jump[:, 3:]).max() < 0.5 * 1.2 * (1 / 25) ** 2 * 1.1
    assert np.abs(np.diff(vel[:, 3:], axis=0)).max() < 1.2 / 25 * 1.1  # rate change per sample
    # At the samples themselves the pose is the vehicle's, exactly.
    fresh = [k for k in range(1, len(outs)) if outs[k][0] is not outs[k - 1][0]]
    for k in fresh:
        s, o = outs[k]
        assert o.pose[3] == s.attitude_rad[0] and o.pose[4] == -s.attitude_rad[1]


def test_a_late_sample_eases_to_a_hold() -> None:
    cue = AttitudeCue(ATT, NEUTRAL)
    s = sample(att=(0.1, 0.0, 0.0), w=(0.5, 0.0, 0.0))
    outs = [cue.step(s, 0.01) for _ in range(100)]
    roll = np.array([o.pose[3] for o in outs])
    vel = np.array([o.vel[3] for o in outs])
    assert roll[0] == 0.1
    assert roll[round(EXTRAPOLATE_S / 0.01)] == pytest.approx(0.1 + 0.5 * EXTRAPOLATE_S)
    assert roll.max() <= 0.1 + 0.5 * 0.1 + 1e-12 and vel[-1] < 1e-3
    assert np.abs(np.diff(vel)).max() <= 0.5 * 0.01 / 0.05 * 1.01  # no step


def test_attitude_through_the_motion_cue_fades_in_then_is_one_to_one() -> None:
    cueing = CueingConfig(presets={"hil": {"mode": "attitude", "yaw": {"limit_deg": 120.0}}})
    cue = MotionCue(cueing, MavlinkConfig(), NEUTRAL, profile="hil")
    assert cue.profile.mode == "attitude" and cue.dof == 3
    flight = SyntheticFlight(seed=3, bank_deg=15.0)
    yaw0 = None
    for k in range(round(8.0 / DT)):
        v = flight.step(DT)
        s = VehicleSample(k * DT, v.attitude_rad, v.rates_rad_s, v.specific_force_m_s2, "t")
        out = cue.step(s, True, DT)
        yaw0 = v.attitude_rad[2] if yaw0 is None else yaw0
        if cue.state == "following":
            assert out.pose[3] == pytest.approx(v.attitude_rad[0], abs=1e-12)
            assert out.pose[4] == pytest.approx(-v.attitude_rad[1], abs=1e-12)
            assert out.pose[5] == pytest.approx(-wrap(v.attitude_rad[2] - yaw0), abs=1e-9)
            assert np.array_equal(out.pose[:3], NEUTRAL[:3])
    assert cue.state == "following"
    summary = cue.summary()
    assert summary["mode"] == "attitude" and summary["attitude_clipped_ticks"] == 0


# --- ground and air -----------------------------------------------------------------------

BUILTIN_PARAMS = {name: resolve(CueingConfig(), name).air for name in BUILTIN}


def landed_pattern(seed: int, n: int) -> list[bool | None]:
    rng = np.random.default_rng(seed)
    out: list[bool | None] = []
    state: bool | None = True
    for _ in range(n):
        if rng.random() < 0.01:
            state = (None, True, False)[int(rng.integers(3))]
        out.append(state)
    return out


@settings(max_examples=5)
@given(st.integers(0, 1000))
def test_the_ground_air_switch_is_blended_without_a_step(seed: int) -> None:
    profile = resolve(CueingConfig(), "aggressive")
    assert profile.ground is not None and profile.ground.tilt_max_deg == 5.0
    cue = ProfiledCue(profile, NEUTRAL)
    air, ground = Washout(profile.air, NEUTRAL), Washout(profile.ground, NEUTRAL)
    dt = 0.01
    flight = SyntheticFlight(seed=seed)
    landed = landed_pattern(seed, 1500)
    blended, a_pose, g_pose, weights = [], [], [], []
    for k, flag in enumerate(landed):
        v = flight.step(dt)
        s = VehicleSample(k * dt, v.attitude_rad, v.rates_rad_s, v.specific_force_m_s2, "t",
                          landed=flag)
        blended.append(cue.step(s, dt).pose)
        a_pose.append(air.step(s, dt).pose)
        g_pose.append(ground.step(s, dt).pose)
        weights.append(cue.ground_weight)
    p, pa, pg, w = (np.array(x) for x in (blended, a_pose, g_pose, weights))
    # The weight moves at most at smoothstep's steepest slope, 1.5 / ground_blend_s...
    dw_max = 1.5 * dt / profile.blend_s
    assert np.abs(np.diff(w)).max() <= dw_max + 1e-12
    assert np.allclose(p, pa + w[:, None] * (pg - pa), atol=1e-12)
    # ...so a tick's move is at most the cores' own plus that share of their difference:
    step = np.abs(np.diff(p, axis=0))
    own = np.maximum(np.abs(np.diff(pa, axis=0)), np.abs(np.diff(pg, axis=0)))
    assert np.all(step <= own + dw_max * np.abs(pg - pa)[1:] + 1e-12)
    # A hard switch would have jumped by the whole difference.
    flags = [x is True for x in landed]
    switched = [k for k in range(1, len(flags)) if flags[k] != flags[k - 1]]
    if switched:
        hard = max(float(np.abs(pg[k] - pa[k]).max()) for k in switched)
        assert float(step.max()) < max(hard / 5, float(own.max()) * 1.5)
    summary = cue.summary()
    assert summary["ground_air_switches"] == len(switched)
    total = summary["time_on_ground_s"] + summary["time_in_air_s"] + summary["time_landed_unknown_s"]
    assert total == pytest.approx(len(landed) * dt, abs=0.01)
    assert summary["time_on_ground_s"] == pytest.approx(flags.count(True) * dt, abs=0.002)


def test_on_the_ground_the_ground_settings_run_and_unknown_is_the_air() -> None:
    profile = resolve(CueingConfig(), "gentle")
    assert profile.ground is not None and profile.ground.tilt_max_deg == 0.0
    air_only = Washout(profile.air, NEUTRAL)
    ground_only = Washout(profile.ground, NEUTRAL)
    unknown, ground = ProfiledCue(profile, NEUTRAL), ProfiledCue(profile, NEUTRAL)
    push = ((1.5, -1.0, -G0_M_S2 + 0.5), (0.1, 0.05, 0.02))
    for _ in range(500):
        a = unknown.step(sample(*push, landed=None), DT)
        g = ground.step(sample(*push, landed=True), DT)
        ra, rg = air_only.step(sample(*push), DT), ground_only.step(sample(*push), DT)
        assert np.array_equal(a.pose, ra.pose) and np.array_equal(g.pose, rg.pose)
    assert np.abs(ground_only.tilt_rad).max() == 0.0 and np.abs(air_only.tilt_rad).max() > 0.01


# --- config, presets and names --------------------------------------------------------------


def one_line_error(exc: pytest.ExceptionInfo[BaseException]) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_shipped_presets_are_listed_in_default_toml() -> None:
    text = default_config_text()
    start = text.index("# [cueing.presets.gentle]")
    block = "\n".join(line[2:] if line.startswith("# ") else line.lstrip("#")
                      for line in text[start:].splitlines() if line.startswith("#"))
    assert tomllib.loads(block) == tomllib.loads(BUILTIN_TOML)
    assert tuple(BUILTIN) == ("gentle", "default", "aggressive", "attitude")


def test_every_preset_resolves_and_attitude_implies_the_attitude_mode() -> None:
    cfg = CueingConfig()
    assert resolve(cfg).air == CueingParams() and resolve(cfg).ground is None
    assert resolve(cfg, "attitude").mode == "attitude"
    assert resolve(cfg, "gentle", "attitude").mode == "attitude"
    assert resolve(cfg, "attitude", "washout").mode == "washout"  # --cueing wins
    gentle = resolve(cfg, "gentle").air
    assert gentle.translational_scale == 0.3 and gentle.rotational_hp_omega_rad_s == 1.0
    aggressive = resolve(cfg, "aggressive").air
    # A partial axis table changes only what it names.
    assert aggressive.roll.limit_deg == 25.0 and aggressive.roll.gain == 1.0
    assert aggressive.roll.washout is True and aggressive.yaw == CueingParams().yaw


def test_user_presets_add_to_the_shipped_ones_and_may_replace_one(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("""
[cueing]
translational_scale = 0.4
profile = "runway"

[cueing.roll]
sign = -1

[cueing.presets.runway]
tilt_max_deg = 6.0
heave = { gain = 1.5 }

[cueing.presets.runway.ground]
tilt_max_deg = 0.0
surge = { washout = false }

[cueing.presets.gentle]
rotational_scale = 0.1
""")
    cfg = load_config(p).cueing
    assert preset_names(cfg) == ("gentle", "default", "aggressive", "attitude", "runway")
    prof = resolve(cfg)
    assert prof.name == "runway"
    assert prof.air.translational_scale == 0.4 and prof.air.tilt_max_deg == 6.0
    assert prof.air.heave.gain == 1.5 and prof.air.roll.sign == -1
    assert prof.ground is not None and prof.ground.tilt_max_deg == 0.0
    assert prof.ground.surge.washout is False and prof.ground.heave.gain == 1.5
    # Theirs replaces the shipped gentle entirely: the base's keys and theirs only.
    gentle = resolve(cfg, "gentle")
    assert gentle.air.rotational_scale == 0.1 and gentle.air.translational_scale == 0.4
    assert gentle.ground is None
    with pytest.raises(InputError) as exc:
        resolve(cfg, "nope")
    assert one_line_error(exc) == ("unknown cueing profile 'nope'; known: gentle, default, "
                                   "aggressive, attitude, runway")


@pytest.mark.parametrize(("cueing", "needle"), [
    ({"profile": "nope"}, "cueing.profile = 'nope': must be one of gentle, default, aggressive, "
                          "attitude"),
    ({"roll": {"sign": 2}}, "cueing.roll.sign = 2: must be 1 or -1"),
    ({"roll": {"sign": -1.0}}, "cueing.roll.sign = -1.0: must be an integer"),
    ({"surge": {"gain": 3.0}}, "cueing.surge.gain = 3.0: must be in [0, 2]"),
    ({"yaw": {"limit_deg": 0.0}}, "cueing.yaw.limit_deg = 0.0: must be in (0, 180]"),
    ({"heave": {"limit": 0.1}}, "[cueing.heave] unknown key 'limit'; allowed keys: gain, limit_m,"),
    ({"mode": "tilt"}, "cueing.mode = 'tilt': must be one of 'washout', 'attitude'"),
    ({"ground_blend_s": 0.0}, "cueing.ground_blend_s = 0.0: must be in (0, 60]"),
    ({"presets": {"mine": {"roll": {"sign": 0}}}},
     "cueing.presets.mine.roll.sign = 0: must be 1 or -1"),
    ({"presets": {"mine": {"tilt_max": 3}}}, "[cueing.presets.mine] unknown key 'tilt_max'"),
    ({"presets": {"mine": {"tilt_max_deg": 90.0}}},
     "cueing.presets.mine.tilt_max_deg = 90.0: must be in [0, 45]"),
    ({"presets": {"mine": {"ground": {"mode": "attitude"}}}},
     "[cueing.presets.mine.ground] unknown key 'mode'"),
    ({"presets": {"mine": {"ground": 3}}}, "cueing.presets.mine.ground = 3: must be a table"),
    ({"presets": {"mine": 3}}, "cueing.presets.mine = 3: must be a table"),
    ({"presets": {"my preset": {}}}, "cueing.presets.'my preset': a preset name is letters"),
    ({"ground": {"pitch": {"gain": -1.0}}}, "cueing.ground.pitch.gain = -1.0: must be in [0, 2]"),
    ({"presets": 5}, "cueing.presets = 5: must be a table"),
])
def test_bad_cueing_config_names_the_key_in_one_line(cueing: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError) as exc:
        config_from_mapping({"cueing": cueing})
    assert needle in one_line_error(exc)


def test_old_cueing_keys_keep_working(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[cueing]\ntranslational_scale = 0.25\ntilt_max_deg = 5.0\n")
    cfg = load_config(p).cueing
    assert resolve(cfg).air == dataclasses.replace(CueingParams(), translational_scale=0.25,
                                                   tilt_max_deg=5.0)
    # and the config stays hashable and frozen like every other section
    assert hash(cfg) == hash(load_config(p).cueing)
    with pytest.raises(TypeError):
        cfg.presets["x"] = 1


def test_follow_refuses_an_unknown_profile_in_one_line(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    code = main(["follow", "udpin:127.0.0.1:14599", "--profile", "loop", "--out", str(out),
                 "--quiet"])
    assert code == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith("stewart-hil follow") and "\n" not in err
    assert "--profile loop: unknown cueing profile 'loop'; known: gentle, default" in err
    assert not out.exists()


# --- end to end: feed-sim over UDP, follow --cueing attitude on the mirror ---------------------

POSE_COLS = ("cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad")


def test_follow_attitude_reproduces_feed_sims_roll_and_pitch(tmp_path: Path,
                                                              platform: Platform) -> None:
    """The turbulence flight (±3.4° roll, 2° ± 1.4° pitch, inside the workspace; at most
    4.4°/s) through the real chain: the platform's commanded roll and pitch within 0.5° of
    the vehicle's (two 20 ms ticks of delivery and tick jitter at that rate), 0.2° rms."""
    from hil.mavlink.flights import Flight
    from hil.mavlink.profiles import turbulence_profile

    with FreePort() as port:
        sim = subprocess.Popen(
            [sys.executable, "-m", "hil.cli", "feed-sim", f"udpout:127.0.0.1:{port}",
             "--profile", "turbulence", "--duration", "30", "--rate", "50"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            code = main(["follow", f"udpin:127.0.0.1:{port}", "--backend", "mirror", "--rate",
                         "50", "--duration", "6", "--cueing", "attitude", "--out",
                         str(tmp_path), "--quiet"])
        finally:
            sim.terminate()
            sim.communicate(timeout=30)
    assert code == EXIT_OK
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["cue"]["mode"] == "attitude" and s["cue"]["dof"] == 3
    assert s["cue"]["attitude_clipped_ticks"] == 0 and s["limit_violations"] == 0
    rows = list(csv.DictReader((tmp_path / "telemetry.csv").open()))
    following = min(e["t_s"] for e in s["follow"]["events"] if e["event"] == "cue following")
    # Events are stamped in motion time (tick time less the deadlines skipped); the
    # samples arrive in tick (wall) time, so that is the one to align with the vehicle.
    tick = np.array([float(r["t_s"]) for r in rows])
    motion = tick - np.cumsum([int(r["skipped"] or 0) for r in rows]) / 50.0
    keep = (motion >= following + 0.2) & np.array([r["phase"] == "follow" for r in rows])
    got = np.array([[float(r[c]) for c in POSE_COLS] for r in rows])[keep]
    xyz = np.array([[float(r[f"cmd_{c}_m"]) for c in "xyz"] for r in rows])[keep]
    assert len(got) > 100 and np.abs(xyz - NEUTRAL[:3]).max() < 1e-9
    # The vehicle's attitude, replayed from the same seed, at feed-sim's 50 Hz; the two
    # clocks are aligned by the offset that fits best (the platform follows a few ticks
    # behind the vehicle's time stamps).
    flight = Flight(turbulence_profile(), seed=1)
    vt = np.arange(1500) * 0.02  # feed-sim's sample times: flight.advance(k / rate)
    att = np.array([flight.advance(float(t)).attitude_rad for t in vt])
    best: tuple[float, float] | None = None
    for offset in np.arange(-10.0, 10.0, 0.005):
        tv = tick[keep] + offset
        if tv[0] < vt[0] or tv[-1] > vt[-1]:
            continue
        err = np.maximum(np.abs(got[:, 0] - np.interp(tv, vt, att[:, 0])),
                         np.abs(got[:, 1] + np.interp(tv, vt, att[:, 1])))  # FLU pitch = −pitch
        if best is None or err.max() < best[0]:
            best = (float(err.max()), float(np.sqrt(np.mean(err**2))))
    assert best is not None
    assert math.degrees(best[0]) < 0.5 and math.degrees(best[1]) < 0.2, best
    # Straight and level: the yaw from the start stays within the turbulence's wander.
    assert np.abs(got[:, 2]).max() < math.radians(3.0)


class FreePort:
    """A free UDP port on 127.0.0.1 for the test's duration (picked, then released)."""

    def __enter__(self) -> int:
        import socket

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", 0))
            return int(sock.getsockname()[1])

    def __exit__(self, *exc: object) -> None:
        return None


def test_no_reach_without_a_platform_means_the_configured_limits_only() -> None:
    cue = AttitudeCue(ATT, NEUTRAL, reach=None)
    assert math.isinf(cue.tilt_limit_rad)
    cue2 = AttitudeCue(ATT, NEUTRAL, reach=Reach(0.2, 0.3, 0.4, 0.25))
    assert np.allclose(cue2.limits_rad, [0.18, 0.27, 0.36]) and cue2.tilt_limit_rad == 0.225
    assert re.fullmatch(r"[a-z]+", resolve(CueingConfig(), "attitude").name)
