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
* Output axes (``[cueing] surge … yaw``): each axis's offset from neutral is
  multiplied by its ``gain`` and ``sign`` and held within its limit by
  :func:`soft_limit` (exact below nine tenths of it, a rounded knee above). An axis
  with ``washout = false`` skips the part that returns it to neutral: translation
  through the second-order s²/(s² + 2ζωn s + ωn²) (a sustained acceleration holds
  a/ωn²), rotation by integrating the Euler rate. With every axis at its defaults
  (gain 1, sign 1, washout on, limits beyond reach) the output is bit for bit the
  washout without axes.

Filters are discretised exactly for a zero-order-held input (matrix
exponential of the augmented system), so any step ``dt_s`` is stable and the
step response does not depend on the loop rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from hil.mavlink.coords import G0_M_S2, Vec3
from hil.mavlink.mavconfig import AXES, CueingParams

Array = npt.NDArray[np.float64]

_GRAVITY_UP = np.array([0.0, 0.0, G0_M_S2])
# Guard against inputs no feed would pass (it drops beyond 10 g) so that the
# arithmetic below can never overflow into inf - inf = nan.
_INPUT_GUARD_M_S2 = 20.0 * G0_M_S2
# Euler-rate mapping is singular at ±90° pitch; the platform never gets near.
_PITCH_GUARD_RAD = math.radians(80.0)
# The last tenth of an axis limit is a rounded knee (soft_limit): the target's
# velocity has no step where it meets the limit.
KNEE_FRACTION = 0.1


def knee(a: Array, limit: Array) -> tuple[Array, Array, Array]:
    """The soft limit of ``a`` ≥ 0 and its first two derivatives (d/da, d²/da²).

    Identity up to ``limit - k``, then ``a - u²/(4k)`` with ``u = a - (limit - k)``
    up to ``limit + k`` where it meets ``limit`` with zero slope, then flat:
    continuous with its first derivative, k = KNEE_FRACTION · limit.
    """
    k = KNEE_FRACTION * limit
    u = np.clip(a - (limit - k), 0.0, 2.0 * k)
    bent = (u > 0.0) & (u < 2.0 * k)
    beyond = u >= 2.0 * k
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.where(bent, a - u * u / (4.0 * k), np.where(beyond, limit, a))
        d1 = np.where(bent, 1.0 - u / (2.0 * k), np.where(beyond, 0.0, 1.0))
        d2 = np.where(bent, -1.0 / (2.0 * k), 0.0)
    return y, d1, d2


def soft_limit(x: Array, xd: Array, xdd: Array,
               limit: Array) -> tuple[Array, Array, Array, npt.NDArray[np.bool_]]:
    """Each of ``x`` held within ±``limit`` by a rounded knee, with its velocity and
    acceleration by the chain rule; and which elements it changed.

    Elements at or below (1 − KNEE_FRACTION)·limit are returned as they are, bit for bit.
    """
    inside = np.abs(x) <= (1.0 - KNEE_FRACTION) * limit
    if bool(inside.all()):
        return x, xd, xdd, np.zeros(x.shape, dtype=bool)
    s = np.sign(x)
    y, d1, d2 = knee(np.abs(x), limit)
    return (np.where(inside, x, s * y), np.where(inside, xd, d1 * xd),
            np.where(inside, xdd, d1 * xdd + s * d2 * xd * xd), ~inside)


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


def translational_filter(cfg: CueingParams) -> tuple[_Lti, Array]:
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

    def __init__(self, config: CueingParams, neutral: Array | tuple[float, ...], *,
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
        axes = (config.surge, config.sway, config.heave, config.roll, config.pitch, config.yaw)
        self._factor = np.array([a.gain * a.sign for a in axes], dtype=np.float64)
        self._limit = np.array([config.surge.limit_m, config.sway.limit_m, config.heave.limit_m,
                                math.radians(config.roll.limit_deg),
                                math.radians(config.pitch.limit_deg),
                                math.radians(config.yaw.limit_deg)])
        self._hold = np.array([not a.washout for a in axes])
        self._trans_hold = _second_order(config.translational_hp_omega_rad_s,
                                         config.translational_hp_zeta, 1.0)
        # A held rotation integrates; past where the output saturates (the knee's
        # end, divided by the gain) more would only delay its way back.
        with np.errstate(divide="ignore"):
            self._wind = np.where(self._factor[3:] != 0.0,
                                  self._limit[3:] * (1.0 + KNEE_FRACTION) / np.abs(self._factor[3:]),
                                  0.0)
        self.limited_ticks = np.zeros(6, dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        """Back to rest: every filter state zero, the platform at neutral."""
        self._xt = np.zeros((3, 3))  # per translational axis
        self._xr = np.zeros((3, 2))  # per Euler angle
        self._xl = np.zeros((2, 2))  # tilt low-pass, surge and sway
        self._xt_hold = np.zeros((3, 2))  # translation without washout, per axis
        self._xr_hold = np.zeros(3)  # rotation without washout: the integrated Euler rate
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
            held = self._hold[:3]
            if held.any():
                ad, bd = self._trans_hold.discrete(dt_s)
                self._xt_hold = self._xt_hold @ ad.T + np.outer(a, bd)
                wn, zn = cfg.translational_hp_omega_rad_s, cfg.translational_hp_zeta
                x, xv = self._xt_hold[:, 0], self._xt_hold[:, 1]
                pose_off[:3] = np.where(held, x, pose_off[:3])
                vel[:3] = np.where(held, xv, vel[:3])
                acc[:3] = np.where(held, a - wn * wn * x - 2 * zn * wn * xv, acc[:3])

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
        held = self._hold[3:]
        if held.any():
            free = self._xr_hold + euler_rate * dt_s  # exact for a held input
            self._xr_hold = np.clip(free, -self._wind, self._wind)
            moving = self._xr_hold == free
            rot = np.where(held, self._xr_hold, rot)
            rot_vel = np.where(held, np.where(moving, euler_rate, 0.0), rot_vel)
            rot_acc = np.where(held, 0.0, rot_acc)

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

        f = self._factor
        pose_off, vel, acc, limited = soft_limit(pose_off * f, vel * f, acc * f, self._limit)
        self.limited_ticks += limited
        # The platform's attitude as sent: what turns gravity in the next step.
        self._angles = pose_off[3:].copy()

        self.last = CueOutput(self.neutral + pose_off, vel, acc)
        return self.last

    def summary(self) -> dict[str, Any]:
        """Ticks each output axis spent in its limit's knee or at the limit."""
        return {"axis_limited_ticks": dict(zip(AXES, (int(n) for n in self.limited_ticks),
                                               strict=True))}
