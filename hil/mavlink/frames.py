"""Pure decoders: MAVLink motion messages to validated readings, and frame conversions.

MAVLink states attitude in the local NED frame with a body FRD frame (x forward,
y right, z down), Euler ZYX (yaw, then pitch, then roll). The platform works in
a base frame with z up; its body frame is FLU (x forward, y left, z up).
Converting FRD to FLU is the 180° rotation about x, ``diag(1, -1, -1)``:
vectors map as (x, y, z) → (x, -y, -z); Euler angles as roll → roll,
pitch → -pitch, yaw → -yaw (a nose-up vehicle pitch is a negative platform
pitch). docs/mavlink.md lists which field feeds what.

Nothing here touches a socket or a clock: a decoder takes a message object
(anything with the message's attribute names and ``get_type()``) and returns
a :class:`Reading` or a :class:`Drop` naming why the message was refused.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Any, Literal

G0_M_S2 = 9.80665  # standard gravity: the unit of SCALED_IMU's mG and of "10 g"

Vec3 = tuple[float, float, float]

# Sanity bounds. Beyond these a field is not a vehicle's motion but a bug or an attack.
MAX_SPECIFIC_FORCE_M_S2 = 10.0 * G0_M_S2
MAX_RATE_RAD_S = 35.0  # ≈ 2000 °/s, the widest common gyro range
MAX_SPEED_M_S = 1000.0
ANGLE_SLACK_RAD = 1e-3  # float32 rounding of ±π on the wire
QUATERNION_NORM_TOLERANCE = 0.1

DropReason = Literal[
    "garbage",
    "crc",
    "unsigned",
    "bad_signature",
    "stale_signature",
    "before_lock",
    "other_source",
    "nan",
    "absurd_attitude",
    "absurd_accel",
    "absurd_rate",
    "absurd_velocity",
    "time_backwards",
]
DROP_REASONS: tuple[DropReason, ...] = typing.get_args(DropReason)

MOTION_MESSAGES: frozenset[str] = frozenset(
    {
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "HIGHRES_IMU",
        "SCALED_IMU",
        "SIM_STATE",
        "LOCAL_POSITION_NED",
    }
)


@dataclass(frozen=True)
class Drop:
    reason: DropReason
    detail: str = ""


@dataclass(frozen=True)
class Reading:
    """What one motion message says, in MAVLink's frames (NED, body FRD).

    ``vehicle_time_s`` is the sender's timestamp (boot time), None when the
    message has none (SIM_STATE).
    """

    message: str
    vehicle_time_s: float | None
    attitude_rad: Vec3 | None = None  # roll, pitch, yaw (ZYX, NED)
    rates_rad_s: Vec3 | None = None  # body FRD p, q, r
    specific_force_m_s2: Vec3 | None = None  # body FRD, ≈ (0, 0, -g) level at rest
    velocity_ned_m_s: Vec3 | None = None
    position_ned_m: Vec3 | None = None


@dataclass(frozen=True)
class VehicleSample:
    """The vehicle's motion as the feed last knew it, in MAVLink frames (NED, body FRD).

    ``time_s`` is the local clock when the newest contributing message arrived.
    ``force_source`` names where the specific force came from: ``HIGHRES_IMU``,
    ``SCALED_IMU``, ``SIM_STATE``, ``LOCAL_POSITION_NED`` (differentiated
    velocity) or ``gravity`` (none available: unaccelerated flight assumed).
    """

    time_s: float
    attitude_rad: Vec3
    rates_rad_s: Vec3
    specific_force_m_s2: Vec3
    force_source: str
    velocity_ned_m_s: Vec3 | None = None


# --- frame conversions -------------------------------------------------------


def frd_to_flu(v: Vec3) -> Vec3:
    """A body vector (force, rate) from FRD to the platform's FLU."""
    return (v[0], -v[1], -v[2])


def euler_frd_to_flu(att: Vec3) -> Vec3:
    """ZYX Euler angles of FRD-in-NED to those of FLU-in-(north, west, up)."""
    return (att[0], -att[1], -att[2])


def quaternion_to_euler(w: float, x: float, y: float, z: float) -> Vec3:
    """Unit quaternion (MAVLink order w, x, y, z) to ZYX roll, pitch, yaw."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sin_pitch = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sin_pitch)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX roll, pitch, yaw to a unit quaternion (w, x, y, z); the sender's half."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def body_to_ned(att: Vec3, v: Vec3) -> Vec3:
    """Rotate a body FRD vector into NED with ZYX Euler angles."""
    cr, sr = math.cos(att[0]), math.sin(att[0])
    cp, sp = math.cos(att[1]), math.sin(att[1])
    cy, sy = math.cos(att[2]), math.sin(att[2])
    x, y, z = v
    return (
        cy * cp * x + (cy * sp * sr - sy * cr) * y + (cy * sp * cr + sy * sr) * z,
        sy * cp * x + (sy * sp * sr + cy * cr) * y + (sy * sp * cr - cy * sr) * z,
        -sp * x + cp * sr * y + cp * cr * z,
    )


def ned_to_body(att: Vec3, v: Vec3) -> Vec3:
    """Rotate a NED vector into body FRD (the transpose of :func:`body_to_ned`)."""
    cr, sr = math.cos(att[0]), math.sin(att[0])
    cp, sp = math.cos(att[1]), math.sin(att[1])
    cy, sy = math.cos(att[2]), math.sin(att[2])
    n, e, d = v
    return (
        cy * cp * n + sy * cp * e - sp * d,
        (cy * sp * sr - sy * cr) * n + (sy * sp * sr + cy * cr) * e + cp * sr * d,
        (cy * sp * cr + sy * sr) * n + (sy * sp * cr - cy * sr) * e + cp * cr * d,
    )


def gravity_specific_force(att: Vec3) -> Vec3:
    """Body FRD specific force of unaccelerated flight: the reaction to gravity."""
    return ned_to_body(att, (0.0, 0.0, -G0_M_S2))


def specific_force_from_velocity(
    att: Vec3, v_prev_ned: Vec3, v_ned: Vec3, dt_s: float
) -> Vec3:
    """Body FRD specific force from two NED velocities: f = R^T (dv/dt - g)."""
    a = tuple((b - p) / dt_s for p, b in zip(v_prev_ned, v_ned, strict=True))
    return ned_to_body(att, (a[0], a[1], a[2] - G0_M_S2))


# --- checks ------------------------------------------------------------------


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def check_attitude(att: Vec3) -> Drop | None:
    if not _finite(*att):
        return Drop("nan", "attitude")
    roll, pitch, yaw = att
    lim = math.pi + ANGLE_SLACK_RAD
    # ZYX pitch cannot exceed ±π/2: a larger one is not an attitude.
    if abs(roll) > lim or abs(yaw) > lim or abs(pitch) > math.pi / 2 + ANGLE_SLACK_RAD:
        return Drop("absurd_attitude", f"roll {roll:.3g} pitch {pitch:.3g} yaw {yaw:.3g}")
    return None


def check_rates(rates: Vec3) -> Drop | None:
    if not _finite(*rates):
        return Drop("nan", "rates")
    if max(abs(r) for r in rates) > MAX_RATE_RAD_S:
        return Drop("absurd_rate", f"{max(abs(r) for r in rates):.3g} rad/s")
    return None


def check_specific_force(f: Vec3) -> Drop | None:
    if not _finite(*f):
        return Drop("nan", "acceleration")
    norm = math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2)
    if norm > MAX_SPECIFIC_FORCE_M_S2:
        return Drop("absurd_accel", f"{norm / G0_M_S2:.3g} g")
    return None


def check_velocity(v: Vec3) -> Drop | None:
    if not _finite(*v):
        return Drop("nan", "velocity")
    if max(abs(c) for c in v) > MAX_SPEED_M_S:
        return Drop("absurd_velocity", f"{max(abs(c) for c in v):.3g} m/s")
    return None


def _first(*drops: Drop | None) -> Drop | None:
    for d in drops:
        if d is not None:
            return d
    return None


# --- decoders ----------------------------------------------------------------


def _v(msg: Any, a: str, b: str, c: str, scale: float = 1.0) -> Vec3:
    return (float(getattr(msg, a)) * scale, float(getattr(msg, b)) * scale,
            float(getattr(msg, c)) * scale)


def decode_attitude(msg: Any) -> Reading | Drop:
    """ATTITUDE: roll/pitch/yaw (rad, ZYX, NED) and body rates (rad/s, FRD)."""
    t = float(msg.time_boot_ms) * 1e-3
    att = _v(msg, "roll", "pitch", "yaw")
    rates = _v(msg, "rollspeed", "pitchspeed", "yawspeed")
    drop = _first(check_attitude(att), check_rates(rates))
    return drop or Reading("ATTITUDE", t, attitude_rad=att, rates_rad_s=rates)


def decode_attitude_quaternion(msg: Any) -> Reading | Drop:
    """ATTITUDE_QUATERNION: q1..q4 = w, x, y, z (FRD in NED) and body rates.

    ``repr_offset_q`` is a display offset and deliberately ignored: the
    platform cues the body's attitude.
    """
    t = float(msg.time_boot_ms) * 1e-3
    q = (float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4))
    rates = _v(msg, "rollspeed", "pitchspeed", "yawspeed")
    if not _finite(*q):
        return Drop("nan", "quaternion")
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return Drop("absurd_attitude", f"quaternion norm {norm:.3g}")
    att = quaternion_to_euler(*(c / norm for c in q))
    drop = check_rates(rates)
    return drop or Reading("ATTITUDE_QUATERNION", t, attitude_rad=att, rates_rad_s=rates)


def decode_highres_imu(msg: Any) -> Reading | Drop:
    """HIGHRES_IMU: x/y/zacc, specific force in m/s² (body FRD); gyro checked only.

    ``fields_updated`` is not consulted: senders disagree on it, and a stale
    field is still a plausible value.
    """
    t = float(msg.time_usec) * 1e-6
    f = _v(msg, "xacc", "yacc", "zacc")
    gyro = _v(msg, "xgyro", "ygyro", "zgyro")
    drop = _first(check_specific_force(f), check_rates(gyro))
    return drop or Reading("HIGHRES_IMU", t, specific_force_m_s2=f)


def decode_scaled_imu(msg: Any) -> Reading | Drop:
    """SCALED_IMU: x/y/zacc in mG, gyro in mrad/s (body FRD), converted to SI."""
    t = float(msg.time_boot_ms) * 1e-3
    f = _v(msg, "xacc", "yacc", "zacc", G0_M_S2 * 1e-3)
    gyro = _v(msg, "xgyro", "ygyro", "zgyro", 1e-3)
    drop = _first(check_specific_force(f), check_rates(gyro))
    return drop or Reading("SCALED_IMU", t, specific_force_m_s2=f)


def decode_sim_state(msg: Any) -> Reading | Drop:
    """SIM_STATE (the simulator's truth): Euler attitude, x/y/zacc (body FRD
    specific force, as ArduPilot's SITL fills it), x/y/zgyro, vn/ve/vd."""
    att = _v(msg, "roll", "pitch", "yaw")
    f = _v(msg, "xacc", "yacc", "zacc")
    rates = _v(msg, "xgyro", "ygyro", "zgyro")
    vel = _v(msg, "vn", "ve", "vd")
    drop = _first(check_attitude(att), check_rates(rates), check_specific_force(f),
                  check_velocity(vel))
    return drop or Reading("SIM_STATE", None, attitude_rad=att, rates_rad_s=rates,
                           specific_force_m_s2=f, velocity_ned_m_s=vel)


def decode_local_position_ned(msg: Any) -> Reading | Drop:
    """LOCAL_POSITION_NED: x/y/z (m) and vx/vy/vz (m/s) in NED."""
    t = float(msg.time_boot_ms) * 1e-3
    pos = _v(msg, "x", "y", "z")
    vel = _v(msg, "vx", "vy", "vz")
    if not _finite(*pos):
        return Drop("nan", "position")
    drop = check_velocity(vel)
    return drop or Reading("LOCAL_POSITION_NED", t, velocity_ned_m_s=vel, position_ned_m=pos)


_DECODERS = {
    "ATTITUDE": decode_attitude,
    "ATTITUDE_QUATERNION": decode_attitude_quaternion,
    "HIGHRES_IMU": decode_highres_imu,
    "SCALED_IMU": decode_scaled_imu,
    "SIM_STATE": decode_sim_state,
    "LOCAL_POSITION_NED": decode_local_position_ned,
}


def decode(msg: Any) -> Reading | Drop | None:
    """Decode a motion message; None for a message type that carries no motion."""
    decoder = _DECODERS.get(msg.get_type())
    if decoder is None:
        return None
    return decoder(msg)
