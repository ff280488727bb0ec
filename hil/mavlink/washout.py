"""Classical washout (Reid & Nahon): a vehicle's motion to a platform pose.

Pure: the state lives in the object, time is passed in, there is no I/O.
Structure (docs/mavlink.md has the block diagram and references):

* Input conversion: body FRD → platform FLU (x forward, y left, z up).
* Translational channel (6-DOF only): a = R_s·f − g (R_s the platform's current
  attitude, g = (0, 0, 9.80665) up), scaled, limited per axis, then the
  third-order high-pass s³/((s² + 2ζωn s + ωn²)(s + ωb)) and a double
  integration, realised as one strictly proper filter s/((s² + 2ζωn s + ωn²)(s + ωb))
  so position, velocity and acceleration come out of one consistent state.
  The third order is what brings the platform back to neutral under sustained
  acceleration (a second-order one would hold an offset a/ωn²).
* Rotational channel: body rate scaled, limited, mapped to Euler rates with the
  platform's attitude (and limited again), high-passed s²/(s² + 2ζω s + ω²) and integrated, i.e.
  the angle is s/(s² + 2ζω s + ω²) of the Euler rate: a sustained rate (a steady
  turn) washes out to neutral as well.
* Tilt coordination: surge and sway specific force, scaled, low-passed (second
  order), tilt = asin(f/g) (forward acceleration → nose up), capped at
  ``tilt_max_deg`` and rate-limited to ``tilt_rate_limit_deg_s`` so the tilt
  itself stays below the vestibular rotation threshold.

Filters are discretised exactly for a zero-order-held input (matrix
exponential of the augmented system), so any step ``dt_s`` is stable and the
step response does not depend on the loop rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from hil.mavlink.config import CueingConfig
from hil.mavlink.frames import G0_M_S2, Vec3

Array = npt.NDArray[np.float64]

_GRAVITY_UP = np.array([0.0, 0.0, G0_M_S2])
# Guard against inputs no feed would pass (it drops beyond 10 g) so that the
# arithmetic below can never overflow into inf - inf = nan.
_INPUT_GUARD_M_S2 = 20.0 * G0_M_S2
# Euler-rate mapping is singular at ±90° pitch; the platform never gets near.
_PITCH_GUARD_RAD = math.radians(80.0)


class MotionInput(Protocol):
    """What the washout reads from a vehicle sample (MAVLink body FRD)."""

    @property
    def specific_force_m_s2(self) -> Vec3: ...

    @property
    def rates_rad_s(self) -> Vec3: ...


@dataclass(frozen=True)
class CueOutput:
    """Target pose (x, y, z m; roll, pitch, yaw rad, ZYX) and its first two
    time derivatives (angular ones are Euler-angle rates, matching the pose)."""

    pose: Array
    vel: Array
    acc: Array


def expm(m: Array) -> Array:
    """Matrix exponential by scaling and squaring with a Taylor series.

    The matrices here are at most 4×4 with modest norm, where 18 terms after
    scaling to norm ≤ 0.5 are exact to double precision.
    """
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    a = m / (2.0**squarings)
    result = np.eye(m.shape[0])
    term = np.eye(m.shape[0])
    for k in range(1, 19):
        term = term @ a / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


class _Lti:
    """A single-input state-space filter, ZOH-discretised per step size (cached)."""

    def __init__(self, a: Array, b: Array) -> None:
        self.a = a
        self.b = b
        self._cache: dict[float, tuple[Array, Array]] = {}

    def discrete(self, dt_s: float) -> tuple[Array, Array]:
        hit = self._cache.get(dt_s)
        if hit is not None:
            return hit
        n = self.a.shape[0]
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n] = self.a
        aug[:n, n] = self.b
        e = expm(aug * dt_s)
        pair = (e[:n, :n].copy(), e[:n, n].copy())
        # Loop periods jitter; keep the cache small rather than unbounded.
        if len(self._cache) >= 64:
            self._cache.clear()
        self._cache[dt_s] = pair
        return pair


def translational_filter(cfg: CueingConfig) -> tuple[_Lti, Array]:
    """s/((s² + 2ζωn s + ωn²)(s + ωb)) in controllable form, and its denominator (a0, a1, a2)."""
    w, z, wb = (cfg.translational_hp_omega_rad_s, cfg.translational_hp_zeta,
                cfg.translational_hp_break_rad_s)
    a2 = 2 * z * w + wb
    a1 = w * w + 2 * z * w * wb
    a0 = w * w * wb
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-a0, -a1, -a2]])
    return _Lti(a, np.array([0.0, 0.0, 1.0])), np.array([a0, a1, a2])


def _second_order(w: float, z: float, gain: float) -> _Lti:
    a = np.array([[0.0, 1.0], [-w * w, -2 * z * w]])
    return _Lti(a, np.array([0.0, gain]))


def rotation_zyx(att: Array) -> Array:
    cr, sr = math.cos(att[0]), math.sin(att[0])
    cp, sp = math.cos(att[1]), math.sin(att[1])
    cy, sy = math.cos(att[2]), math.sin(att[2])
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def body_rates_to_euler_rates(att: Array, w: Array) -> Array:
    roll = att[0]
    pitch = max(-_PITCH_GUARD_RAD, min(_PITCH_GUARD_RAD, float(att[1])))
    sr, cr = math.sin(roll), math.cos(roll)
    tp, cp = math.tan(pitch), math.cos(pitch)
    p, q, r = w
    return np.array([p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp])


class Washout:
    """Classical washout around ``neutral`` (a platform pose, 6 values).

    ``dof=6`` cues translation and rotation; ``dof=3`` rotation and tilt
    coordination only, translation held at neutral.
    """

    def __init__(self, config: CueingConfig, neutral: Array | tuple[float, ...], *,
                 dof: int = 6) -> None:
        if dof not in (3, 6):
            raise ValueError(f"dof must be 3 or 6, not {dof!r}")
        self.config = config
        self.dof = dof
        self.neutral = np.array(neutral, dtype=np.float64).reshape(6)
        self._trans, self._trans_den = translational_filter(config)
        self._rot = _second_order(config.rotational_hp_omega_rad_s, config.rotational_hp_zeta, 1.0)
        w_lp = config.tilt_lp_omega_rad_s
        self._tilt_lp = _second_order(w_lp, config.tilt_lp_zeta, w_lp * w_lp)
        self._tilt_rate = math.radians(config.tilt_rate_limit_deg_s)
        self._tilt_max = math.radians(config.tilt_max_deg)
        self.reset()

    def reset(self) -> None:
        """Back to rest: every filter state zero, the platform at neutral."""
        self._xt = np.zeros((3, 3))  # per translational axis
        self._xr = np.zeros((3, 2))  # per Euler angle
        self._xl = np.zeros((2, 2))  # tilt low-pass, surge and sway
        self._tilt = np.zeros(2)  # roll, pitch (FLU)
        self._tilt_vel = np.zeros(2)
        self._angles = np.zeros(3)  # platform attitude offset, for R_s and T_s
        self.last = CueOutput(self.neutral.copy(), np.zeros(6), np.zeros(6))

    @property
    def tilt_rad(self) -> Array:
        """The tilt-coordination part of the attitude (roll, pitch), platform FLU."""
        return self._tilt.copy()

    def step(self, sample: MotionInput, dt_s: float) -> CueOutput:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be a positive finite number, not {dt_s!r}")
        f_frd = np.array(sample.specific_force_m_s2, dtype=np.float64)
        w_frd = np.array(sample.rates_rad_s, dtype=np.float64)
        if not (np.all(np.isfinite(f_frd)) and np.all(np.isfinite(w_frd))):
            raise ValueError("washout input must be finite (the feed drops non-finite samples)")
        cfg = self.config
        flip = np.array([1.0, -1.0, -1.0])
        f = np.clip(f_frd * flip, -_INPUT_GUARD_M_S2, _INPUT_GUARD_M_S2)
        w = w_frd * flip

        pose_off = np.zeros(6)
        vel = np.zeros(6)
        acc = np.zeros(6)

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
        # Clipped before the Euler-rate map (so it sees bounded numbers) and after
        # it (so the map's gain off level cannot push the excursion past the
        # limit's bound: |angle| ≤ limit × ℓ1 norm of the filter).
        euler_rate = np.clip(
            body_rates_to_euler_rates(self._angles, np.clip(w * cfg.rotational_scale, -lim, lim)),
            -lim,
            lim,
        )
        ad, bd = self._rot.discrete(dt_s)
        self._xr = self._xr @ ad.T + np.outer(euler_rate, bd)
        wr, zr = cfg.rotational_hp_omega_rad_s, cfg.rotational_hp_zeta
        rot = self._xr[:, 1]
        rot_vel = -wr * wr * self._xr[:, 0] - 2 * zr * wr * self._xr[:, 1] + euler_rate
        # The input's own derivative is unknown under a held input; leave it out.
        rot_acc = -wr * wr * self._xr[:, 1] - 2 * zr * wr * rot_vel

        ad, bd = self._tilt_lp.discrete(dt_s)
        surge_sway = f[:2] * cfg.translational_scale
        self._xl = self._xl @ ad.T + np.outer(surge_sway, bd)
        ratio = np.clip(self._xl[:, 0] / G0_M_S2, -1.0, 1.0)
        # Forward specific force wants nose up, a negative FLU pitch; leftward
        # specific force wants the left side up, a positive FLU roll.
        target = np.array([math.asin(ratio[1]), -math.asin(ratio[0])])
        target = np.clip(target, -self._tilt_max, self._tilt_max)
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

        self.last = CueOutput(self.neutral + pose_off, vel, acc)
        return self.last
