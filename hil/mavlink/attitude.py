"""Attitude reproduction: the vehicle's roll, pitch and yaw one to one, for an
autopilot or IMU mounted on the platform (hardware in the loop).

Pure, like the washout: the state lives in the object, time is passed in.

* Angles: the sample's ZYX attitude converted to the platform's FLU (roll → roll,
  pitch → −pitch, yaw → −yaw, hil.mavlink.coords), yaw relative to the first
  sample's (that yaw is zero), unwrapped so a turn through ±180° is continuous;
  then each axis's ``gain`` and ``sign`` (1 and 1 reproduce it). Translation
  stays at neutral.
* Rates: the sample's body rates mapped to Euler rates with the vehicle's own
  attitude, converted the same way: the velocity the follower is given. Between
  samples the angles advance along those rates (for ``EXTRAPOLATE_S``, then
  easing to a hold), so the target is consistent with its velocity and the
  follower need not brake at each new sample; at each new sample the pose is
  the sample's exactly.
* Limits: per axis the smaller of ``limit_deg`` and the platform's own reach at
  neutral (:class:`Reach`, ``WORKSPACE_MARGIN`` of it), and the tilt (roll and
  pitch together) within the reach in every direction. Both clip with the
  washout's rounded knee (:func:`hil.mavlink.washout.soft_limit`): exact below
  nine tenths of a limit, so what is reproduced is reproduced exactly, and what
  is not is clipped with no step in the target's velocity. Clipped ticks and
  samples, and the largest clip, are counted.

The ``washout`` flag of an axis has no meaning here: nothing is washed out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.geometry import Platform
from hil.mavlink.decode import VehicleSample
from hil.mavlink.mavconfig import CueingParams
from hil.mavlink.washout import (
    KNEE_FRACTION,
    Array,
    CueOutput,
    body_rates_to_euler_rates,
    knee,
    soft_limit,
)
from hil.workspace import evaluate

# Between samples the angles follow the last rates exactly for this long (a feed at
# 20 Hz or faster never gets further), then ease to a hold over about as long again,
# so a late sample cannot run the target away.
EXTRAPOLATE_S = 0.05
EXTRAPOLATE_TAIL_S = 0.05
# The reach used is this fraction of the workspace's at neutral: the follower must
# still stop inside it, and yaw and tilt together reach a little less.
WORKSPACE_MARGIN = 0.9
# Tilt directions searched for the reach in every direction.
REACH_DIRECTIONS = 72
_REACH_BISECTIONS = 40
_FLIP = np.array([1.0, -1.0, -1.0])  # FRD → FLU, angles and Euler rates alike


@dataclass(frozen=True)
class Reach:
    """How far the platform rotates at neutral (rad): each axis alone, and the tilt
    (roll and pitch together) it reaches in every direction with yaw within ``yaw_rad``."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    tilt_rad: float


def _bisect(platform: Platform, directions: Array, offset: Array, hi: float) -> Array:
    """Per row of ``directions`` (unit vectors in roll, pitch, yaw), the largest angle
    along it from neutral rotated by ``offset`` that is inside the workspace."""
    base = np.asarray(platform.neutral_pose, dtype=np.float64).copy()
    base[3:] += offset
    lo_a = np.zeros(len(directions))
    hi_a = np.full(len(directions), hi)
    for _ in range(_REACH_BISECTIONS):
        mid = 0.5 * (lo_a + hi_a)
        poses = np.tile(base, (len(directions), 1))
        poses[:, 3:] += mid[:, None] * directions
        ok = evaluate(platform, poses).ok
        lo_a = np.where(ok, mid, lo_a)
        hi_a = np.where(ok, hi_a, mid)
    return lo_a


def workspace_reach(platform: Platform, yaw_rad: float = 0.0) -> Reach:
    """The platform's rotational reach at neutral; the tilt checked at yaw 0 and ±``yaw_rad``
    (no further than the yaw the attitude cue can reach, ``WORKSPACE_MARGIN`` of its own)."""
    axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    alone = _bisect(platform, axes, np.zeros(3), math.pi / 2)
    yaw_reach = float(min(alone[4], alone[5]))
    yaw_used = min(abs(yaw_rad), WORKSPACE_MARGIN * yaw_reach)
    ang = np.linspace(0.0, 2.0 * math.pi, REACH_DIRECTIONS, endpoint=False)
    tilts = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
    tilt = min(float(_bisect(platform, tilts, np.array([0.0, 0.0, yaw]), math.pi / 2).min())
               for yaw in (0.0, yaw_used, -yaw_used))
    return Reach(float(min(alone[0], alone[1])), float(min(alone[2], alone[3])), yaw_reach, tilt)


def soft_limit_tilt(t: Array, td: Array, tdd: Array, radius: float) -> tuple[Array, Array, Array]:
    """The (roll, pitch) vector held within ``radius`` by the same rounded knee, its
    direction kept; velocity and acceleration by the chain rule."""
    m = math.hypot(float(t[0]), float(t[1]))
    if m <= (1.0 - KNEE_FRACTION) * radius:
        return t, td, tdd
    md = float(t @ td) / m
    mdd = (float(td @ td) + float(t @ tdd) - md * md) / m
    y, d1, d2 = (float(v[0]) for v in knee(np.array([m]), np.array([radius])))
    # g = s(m)/m scales the vector; its derivatives with respect to m, then time.
    g = y / m
    g1 = d1 / m - y / m**2
    g2 = d2 / m - 2.0 * d1 / m**2 + 2.0 * y / m**3
    gd = g1 * md
    gdd = g2 * md * md + g1 * mdd
    return t * g, td * g + t * gd, tdd * g + 2.0 * td * gd + t * gdd


def _extrapolation(age_s: float) -> tuple[float, float, float]:
    """How far along the last rates to go after ``age_s``, and its first two derivatives."""
    if age_s <= EXTRAPOLATE_S:
        return age_s, 1.0, 0.0
    e = math.exp(-(age_s - EXTRAPOLATE_S) / EXTRAPOLATE_TAIL_S)
    return EXTRAPOLATE_S + EXTRAPOLATE_TAIL_S * (1.0 - e), e, -e / EXTRAPOLATE_TAIL_S


class AttitudeCue:
    """Roll, pitch and yaw (from the start) one to one around ``neutral``; translation held."""

    dof = 3  # never translates

    def __init__(self, config: CueingParams, neutral: Array | tuple[float, ...], *,
                 reach: Reach | None = None) -> None:
        self.config = config
        self.neutral = np.array(neutral, dtype=np.float64).reshape(6)
        axes = (config.roll, config.pitch, config.yaw)
        self._factor = np.array([a.gain * a.sign for a in axes], dtype=np.float64)
        limits = [math.radians(a.limit_deg) for a in axes]
        self.tilt_limit_rad = math.inf
        if reach is not None:
            own = (reach.roll_rad, reach.pitch_rad, reach.yaw_rad)
            limits = [min(lim, WORKSPACE_MARGIN * r) for lim, r in zip(limits, own, strict=True)]
            self.tilt_limit_rad = WORKSPACE_MARGIN * reach.tilt_rad
        self.limits_rad = np.array(limits)
        self.clipped_ticks = 0
        self.clipped_samples = 0
        self.max_clip_rad = np.zeros(3)  # per axis: roll, pitch, yaw
        self.reset()

    def reset(self) -> None:
        """Back to rest: the next sample's yaw is the new zero, the platform at neutral."""
        self._sample: VehicleSample | None = None
        self._yaw0 = 0.0
        self._yaw_prev = 0.0
        self._turns = 0
        self._angles = np.zeros(3)
        self._rates = np.zeros(3)
        self._age_s = 0.0
        self.last = CueOutput(self.neutral.copy(), np.zeros(6), np.zeros(6))

    def _take(self, sample: VehicleSample) -> None:
        att = np.array(sample.attitude_rad, dtype=np.float64)
        w = np.array(sample.rates_rad_s, dtype=np.float64)
        if not (np.all(np.isfinite(att)) and np.all(np.isfinite(w))):
            raise ValueError("attitude input must be finite (the feed drops non-finite samples)")
        yaw = float(att[2])
        if self._sample is None:
            self._yaw0 = yaw
            self._turns = 0
        else:
            step = yaw - self._yaw_prev
            # MAVLink yaw wraps at ±π; count the turns so the relative yaw does not.
            if step > math.pi:
                self._turns -= 1
            elif step < -math.pi:
                self._turns += 1
        self._yaw_prev = yaw
        rel = (yaw - self._yaw0) + 2.0 * math.pi * self._turns
        self._angles = _FLIP * np.array([att[0], att[1], rel])
        self._rates = _FLIP * body_rates_to_euler_rates(att, w)
        self._sample = sample
        self._age_s = 0.0

    def step(self, sample: VehicleSample, dt_s: float) -> CueOutput:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be a positive finite number, not {dt_s!r}")
        new = sample is not self._sample
        if new:
            self._take(sample)
        else:
            self._age_s += dt_s
        h, h1, h2 = _extrapolation(self._age_s)
        f = self._factor
        x = f * (self._angles + self._rates * h)
        xd = f * self._rates * h1
        xdd = f * self._rates * h2
        y, yd, ydd, _ = soft_limit(x, xd, xdd, self.limits_rad)
        if math.isfinite(self.tilt_limit_rad):
            t, td, tdd = soft_limit_tilt(y[:2], yd[:2], ydd[:2], self.tilt_limit_rad)
            y = np.concatenate([t, y[2:]])
            yd = np.concatenate([td, yd[2:]])
            ydd = np.concatenate([tdd, ydd[2:]])
        clip = np.abs(y - x)
        if bool(clip.any()):
            self.clipped_ticks += 1
            self.clipped_samples += new
            self.max_clip_rad = np.maximum(self.max_clip_rad, clip)
        pose = self.neutral.copy()
        pose[3:] += y
        vel = np.zeros(6)
        acc = np.zeros(6)
        vel[3:] = yd
        acc[3:] = ydd
        self.last = CueOutput(pose, vel, acc)
        return self.last

    def summary(self) -> dict[str, Any]:
        lim = [math.degrees(v) for v in self.limits_rad]
        clip = [round(math.degrees(v), 4) for v in self.max_clip_rad]
        return {
            "attitude_clipped_ticks": self.clipped_ticks,
            "attitude_clipped_samples": self.clipped_samples,
            "attitude_max_clip_deg": max(clip),
            "attitude_max_clip_by_axis_deg": dict(zip(("roll", "pitch", "yaw"), clip, strict=True)),
            "attitude_limits_deg": {
                "roll": round(lim[0], 3), "pitch": round(lim[1], 3), "yaw": round(lim[2], 3),
                "tilt": (round(math.degrees(self.tilt_limit_rad), 3)
                         if math.isfinite(self.tilt_limit_rad) else None),
            },
        }
