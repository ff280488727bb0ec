"""Scripted flights for the demo vehicle (``stewart-hil feed-sim``): pure and deterministic.

A :class:`Profile` is a list of named phases, each easing five setpoints
(along-track acceleration, bank, pitch, climb rate, turbulence level) from the
previous phase's values with a quintic smootherstep (zero velocity and
acceleration at both ends, so the jerk stays finite). Phases from
``repeat_from`` on repeat for ever. :class:`Flight` flies a profile: it
integrates speed, heading and position (RK4, sub-steps of at most
``MAX_SUBSTEP_S``) and returns each instant as a :class:`MotionState` in
MAVLink's frames (NED, body FRD, Euler ZYX).

The state is kinematically consistent, so whatever the bridge decodes from it
agrees with itself: the body rates are the attitude's derivative mapped to the
body, the specific force is Rᵀ·(a_NED − g_NED) with a_NED the derivative of
the NED velocity, and the position is the velocity's integral. Turns are
coordinated: the heading rate is the one that leaves no lateral specific force
(lateral gusts aside). No I/O, no clock; the same profile, seed and steps give
the same states.
"""

from __future__ import annotations

import functools
import math
import random
from dataclasses import dataclass

from hil.mavlink.coords import G0_M_S2, Vec3, ned_to_body

# Longest integration sub-step: a slow sample rate must not coarsen the flight.
MAX_SUBSTEP_S = 0.01
# Below this speed the vehicle does not turn (it is on the ground, wings level).
MIN_TURN_SPEED_M_S = 0.5
# Gust components at turbulence level 1 (light): (amplitude, lowest and highest
# angular frequency in rad/s), two per channel, frequencies and phases drawn per
# seed. Roll and pitch amplitudes are angles (rad); heave and sway amplitudes are
# accelerations (m/s²), integrated exactly into zero-mean velocities.
GUSTS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "roll": ((0.018, 0.5, 2.5), (0.012, 0.5, 2.5)),
    "pitch": ((0.008, 0.5, 2.5), (0.004, 0.5, 2.5)),
    "heave": ((0.8, 0.6, 3.0), (0.4, 0.6, 3.0)),
    "sway": ((0.25, 0.6, 3.0), (0.15, 0.6, 3.0)),
}


@dataclass(frozen=True)
class MotionState:
    """The vehicle at one instant, in MAVLink frames."""

    attitude_rad: Vec3  # roll, pitch, yaw (ZYX, NED)
    rates_rad_s: Vec3  # body FRD
    specific_force_m_s2: Vec3  # body FRD
    velocity_ned_m_s: Vec3
    position_ned_m: Vec3 | None = None


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


@dataclass(frozen=True)
class Setpoint:
    """What a phase eases to. Bank is right wing down positive, pitch nose up positive."""

    accel_m_s2: float = 0.0  # along the track
    bank_deg: float = 0.0
    pitch_deg: float = 0.0
    climb_m_s: float = 0.0  # up positive
    turbulence: float = 0.0  # gust scale: 0 none, 1 light (GUSTS)

    def __post_init__(self) -> None:
        if not _finite(self.accel_m_s2, self.bank_deg, self.pitch_deg, self.climb_m_s,
                       self.turbulence):
            raise ValueError(f"setpoint {self}: every value must be finite")
        if abs(self.bank_deg) >= 60 or abs(self.pitch_deg) >= 30 or self.turbulence < 0:
            raise ValueError(f"setpoint {self}: |bank| < 60°, |pitch| < 30°, turbulence ≥ 0")

    @functools.cached_property
    def values(self) -> tuple[float, float, float, float, float]:
        """SI: acceleration, bank (rad), pitch (rad), climb rate, turbulence."""
        return (self.accel_m_s2, math.radians(self.bank_deg), math.radians(self.pitch_deg),
                self.climb_m_s, self.turbulence)


@dataclass(frozen=True)
class Phase:
    name: str
    duration_s: float
    target: Setpoint
    ease_s: float = 2.0  # from the previous phase's setpoint to ``target``

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"phase {self.name!r}: duration_s must be finite and > 0")
        if not (math.isfinite(self.ease_s) and 0 < self.ease_s <= self.duration_s):
            raise ValueError(f"phase {self.name!r}: ease_s must be in (0, duration_s]")


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    initial: Setpoint  # the setpoint before the first phase
    phases: tuple[Phase, ...]
    speed_m_s: float  # initial speed along the track
    altitude_m: float  # initial height above the NED origin
    repeat_from: int = 0  # phases from this index on repeat for ever

    def __post_init__(self) -> None:
        if not self.phases:
            raise ValueError(f"profile {self.name!r}: no phases")
        if not 0 <= self.repeat_from < len(self.phases):
            raise ValueError(f"profile {self.name!r}: repeat_from outside the phases")
        if not (_finite(self.speed_m_s, self.altitude_m) and self.speed_m_s >= 0):
            raise ValueError(f"profile {self.name!r}: speed ≥ 0 and altitude must be finite")

    @property
    def head_s(self) -> float:
        """Flown once: the phases before ``repeat_from``."""
        return sum(p.duration_s for p in self.phases[: self.repeat_from])

    @property
    def cycle_s(self) -> float:
        """The repeating part."""
        return sum(p.duration_s for p in self.phases[self.repeat_from:])

    def locate(self, t_s: float) -> tuple[int, float, Setpoint]:
        """The phase index at ``t_s``, the time into it, and the setpoint it eases from."""
        t = max(0.0, t_s)
        first_pass = t < self.head_s + self.cycle_s
        if t >= self.head_s:
            t = self.head_s + (t - self.head_s) % self.cycle_s
        start = 0.0
        index = len(self.phases) - 1
        for i, p in enumerate(self.phases):
            if t < start + p.duration_s:
                index = i
                break
            start += p.duration_s
        else:  # float rounding at the very end of the cycle
            start -= self.phases[-1].duration_s
        if index > 0 and (index != self.repeat_from or first_pass):
            prev = self.phases[index - 1].target
        elif index == 0 and first_pass:
            prev = self.initial
        else:  # the repeating part starts again after its own last phase
            prev = self.phases[-1].target
        return index, t - start, prev


def _smootherstep(u: float) -> tuple[float, float]:
    """6u⁵ − 15u⁴ + 10u³ and its derivative, u clamped to [0, 1]."""
    u = min(1.0, max(0.0, u))
    return u * u * u * (u * (6 * u - 15) + 10), 30 * u * u * (u - 1) ** 2


class _Gusts:
    """Zero-mean sums of sines, drawn once per seed."""

    def __init__(self, seed: int) -> None:
        rng = random.Random(seed)
        self._parts = {
            channel: tuple((amp, rng.uniform(lo, hi), rng.uniform(0, 2 * math.pi))
                           for amp, lo, hi in parts)
            for channel, parts in GUSTS.items()
        }

    def angle(self, channel: str, t: float) -> tuple[float, float]:
        """An angle gust (rad) and its rate."""
        parts = self._parts[channel]
        return (sum(a * math.sin(w * t + ph) for a, w, ph in parts),
                sum(a * w * math.cos(w * t + ph) for a, w, ph in parts))

    def velocity(self, channel: str, t: float) -> tuple[float, float]:
        """A velocity gust (m/s) and its acceleration (the amplitudes are accelerations)."""
        parts = self._parts[channel]
        return (sum(a / w * math.sin(w * t + ph) for a, w, ph in parts),
                sum(a * math.cos(w * t + ph) for a, w, ph in parts))


@dataclass(frozen=True)
class _Drivers:
    """What depends on time alone: the eased setpoint plus the gusts, and their rates."""

    along: float  # m/s², d(speed)/dt
    roll: float
    roll_d: float
    pitch: float
    pitch_d: float
    up: float  # m/s
    up_d: float
    side: float  # lateral gust velocity, m/s
    side_d: float


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


class Flight:
    """A profile flown from t = 0: ``advance(t)`` or ``step(dt)`` return the state there.

    ``turbulence_scale`` multiplies every phase's turbulence level (0: smooth air).
    """

    def __init__(self, profile: Profile, *, seed: int = 1, turbulence_scale: float = 1.0) -> None:
        if not (math.isfinite(turbulence_scale) and turbulence_scale >= 0):
            raise ValueError("turbulence_scale must be finite and ≥ 0")
        self.profile = profile
        self.seed = seed
        self.turbulence_scale = turbulence_scale
        self._gusts = _Gusts(seed)
        self._cache: dict[float, _Drivers] = {}
        self.t = 0.0
        self.speed = profile.speed_m_s
        self.heading = 0.0  # unwrapped
        self.position: Vec3 = (0.0, 0.0, -profile.altitude_m)

    @property
    def phase(self) -> str:
        """The phase flown at ``t``."""
        return self.profile.phases[self.profile.locate(self.t)[0]].name

    def setpoint(self, t_s: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The eased setpoint values at ``t_s`` (SI, as :meth:`Setpoint.values`) and their rates."""
        index, tau, prev = self.profile.locate(t_s)
        phase = self.profile.phases[index]
        s, ds = _smootherstep(tau / phase.ease_s)
        a, b = prev.values, phase.target.values
        return (tuple(x + (y - x) * s for x, y in zip(a, b, strict=True)),
                tuple((y - x) * ds / phase.ease_s for x, y in zip(a, b, strict=True)))

    def _drivers(self, t: float) -> _Drivers:
        # RK4 asks for each time up to three times: keep the last few.
        cached = self._cache.get(t)
        if cached is not None:
            return cached
        (along, bank, pitch, climb, k), (_, bank_d, pitch_d, climb_d, k_d) = self.setpoint(t)
        k, k_d = k * self.turbulence_scale, k_d * self.turbulence_scale
        g = self._gusts
        (gr, gr_d), (gp, gp_d) = g.angle("roll", t), g.angle("pitch", t)
        (hv, ha), (sv, sa) = g.velocity("heave", t), g.velocity("sway", t)
        d = _Drivers(along, bank + k * gr, bank_d + k_d * gr + k * gr_d,
                     pitch + k * gp, pitch_d + k_d * gp + k * gp_d,
                     climb + k * hv, climb_d + k_d * hv + k * ha, k * sv, k_d * sv + k * sa)
        if len(self._cache) >= 4:
            self._cache.clear()
        self._cache[t] = d
        return d

    def _heading_rate(self, d: _Drivers, speed: float) -> float:
        # Coordinated: the centripetal acceleration that puts the resultant of
        # a − g in the plane of symmetry, f_y = 0 (ned_to_body's second row with
        # a = along·track + speed·ψ̇·normal + vertical, no lateral gust).
        if speed <= MIN_TURN_SPEED_M_S:
            return 0.0
        return math.tan(d.roll) * (G0_M_S2 * math.cos(d.pitch) + d.up_d
                                   - d.along * math.sin(d.pitch)) / speed

    @staticmethod
    def _velocity(d: _Drivers, speed: float, heading: float) -> Vec3:
        ch, sh = math.cos(heading), math.sin(heading)
        return (speed * ch - d.side * sh, speed * sh + d.side * ch, -d.up)

    def state(self) -> MotionState:
        """The state at ``t`` (no time passes)."""
        d = self._drivers(self.t)
        speed, heading = self.speed, self.heading
        psi_d = self._heading_rate(d, speed)
        ch, sh = math.cos(heading), math.sin(heading)
        acc = (d.along * ch - speed * psi_d * sh - d.side_d * sh - d.side * psi_d * ch,
               d.along * sh + speed * psi_d * ch + d.side_d * ch - d.side * psi_d * sh,
               -d.up_d)
        sr, cr = math.sin(d.roll), math.cos(d.roll)
        sp, cp = math.sin(d.pitch), math.cos(d.pitch)
        att = (d.roll, d.pitch, _wrap(heading))
        # ZYX Euler rates to body rates.
        rates = (d.roll_d - psi_d * sp,
                 d.pitch_d * cr + psi_d * sr * cp,
                 -d.pitch_d * sr + psi_d * cr * cp)
        force = ned_to_body(att, (acc[0], acc[1], acc[2] - G0_M_S2))
        return MotionState(att, rates, force, self._velocity(d, speed, heading), self.position)

    def _derivative(self, t: float, y: tuple[float, ...]) -> tuple[float, ...]:
        d = self._drivers(t)
        v = self._velocity(d, y[0], y[1])
        return (d.along, self._heading_rate(d, y[0]), v[0], v[1], v[2])

    def _rk4(self, t: float, y: tuple[float, ...], end: float) -> tuple[float, ...]:
        h = end - t

        def plus(dy: tuple[float, ...], w: float) -> tuple[float, ...]:
            return tuple(a + w * b for a, b in zip(y, dy, strict=True))

        k1 = self._derivative(t, y)
        k2 = self._derivative(t + h / 2, plus(k1, h / 2))
        k3 = self._derivative(t + h / 2, plus(k2, h / 2))
        k4 = self._derivative(end, plus(k3, h))
        return tuple(a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
                     for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True))

    def advance(self, t_s: float) -> MotionState:
        """Integrate to ``t_s`` (not before the present) and return the state there."""
        if not math.isfinite(t_s):
            raise ValueError(f"time {t_s!r} must be finite")
        span = t_s - self.t
        if span > 0:
            n = math.ceil(span / MAX_SUBSTEP_S - 1e-9)
            h = span / n
            y: tuple[float, ...] = (self.speed, self.heading, *self.position)
            t = self.t
            for i in range(1, n + 1):
                # The last sub-step ends on t_s exactly: the state there is cached.
                end = t_s if i == n else self.t + i * h
                y = self._rk4(t, y, end)
                t = end
            self.t = t_s
            self.speed, self.heading = y[0], y[1]
            self.position = (y[2], y[3], y[4])
        return self.state()

    def step(self, dt_s: float) -> MotionState:
        return self.advance(self.t + dt_s)
