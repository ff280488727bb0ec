"""Pure decoders: MAVLink motion messages to validated readings, and why one is dropped.

The readings stay in MAVLink's frames (NED, body FRD); :mod:`hil.mavlink.coords`
converts them to the platform's. docs/mavlink.md lists which field feeds what.

Where senders disagree with the MAVLink definition, the decoders follow what the
autopilots and simulators actually send (read from their sources): RAW_IMU is
read in ArduPilot's scaling, and HIL_STATE_QUATERNION's accelerations are not
used (see the decoders).

Nothing here touches a socket or a clock: a decoder takes a message object
(anything with the message's attribute names and ``get_type()``) and returns
a :class:`Reading` or a :class:`Drop` naming why the message was refused.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from hil.mavlink.coords import G0_M_S2, Vec3, quaternion_to_euler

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

# Every message the feed decodes (the rest is ignored). EXTENDED_SYS_STATE carries
# no motion, but the vehicle's landed state, and like the motion it is taken from
# the locked source only.
MOTION_MESSAGES: frozenset[str] = frozenset(
    {
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "HIL_STATE_QUATERNION",
        "AHRS2",
        "HIGHRES_IMU",
        "SCALED_IMU",
        "SCALED_IMU2",
        "SCALED_IMU3",
        "RAW_IMU",
        "SIM_STATE",
        "LOCAL_POSITION_NED",
        "EXTENDED_SYS_STATE",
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
    message has none (SIM_STATE, AHRS2, EXTENDED_SYS_STATE). An IMU's reading
    carries its gyro in ``rates_rad_s`` with no attitude; AHRS2's an attitude
    with no rates.
    """

    message: str
    vehicle_time_s: float | None
    attitude_rad: Vec3 | None = None  # roll, pitch, yaw (ZYX, NED)
    rates_rad_s: Vec3 | None = None  # body FRD p, q, r
    specific_force_m_s2: Vec3 | None = None  # body FRD, ≈ (0, 0, -g) level at rest
    velocity_ned_m_s: Vec3 | None = None
    position_ned_m: Vec3 | None = None
    landed: bool | None = None  # EXTENDED_SYS_STATE: on the ground (True), in the air (False)


@dataclass(frozen=True)
class VehicleSample:
    """The vehicle's motion as the feed last knew it, in MAVLink frames (NED, body FRD).

    ``time_s`` is the local clock when the attitude's message arrived.
    ``force_source`` names where the specific force came from: ``HIGHRES_IMU``,
    ``SCALED_IMU``, ``SCALED_IMU2``, ``SCALED_IMU3``, ``SIM_STATE``, ``RAW_IMU``,
    ``HIL_STATE_QUATERNION`` or ``LOCAL_POSITION_NED`` (both differentiated
    velocity) or ``gravity`` (none available: unaccelerated flight assumed).
    ``attitude_source`` names the attitude's message: ``ATTITUDE``,
    ``ATTITUDE_QUATERNION``, ``HIL_STATE_QUATERNION``, ``SIM_STATE`` or ``AHRS2``
    (the fallback); empty where the sample was not made by the feed.
    """

    time_s: float
    attitude_rad: Vec3
    rates_rad_s: Vec3
    specific_force_m_s2: Vec3
    force_source: str
    velocity_ned_m_s: Vec3 | None = None
    # The vehicle's landed state where it sends one (EXTENDED_SYS_STATE), else None.
    landed: bool | None = None
    attitude_source: str = ""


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


def _quaternion_attitude(q: tuple[float, float, float, float]) -> Vec3 | Drop:
    """A (w, x, y, z) quaternion within QUATERNION_NORM_TOLERANCE of unit, normalised,
    as ZYX Euler angles."""
    if not _finite(*q):
        return Drop("nan", "quaternion")
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return Drop("absurd_attitude", f"quaternion norm {norm:.3g}")
    w, x, y, z = (c / norm for c in q)
    return quaternion_to_euler(w, x, y, z)


def decode_attitude_quaternion(msg: Any) -> Reading | Drop:
    """ATTITUDE_QUATERNION: q1..q4 = w, x, y, z (FRD in NED) and body rates.

    ``repr_offset_q`` is a display offset and deliberately ignored: the
    platform cues the body's attitude.
    """
    t = float(msg.time_boot_ms) * 1e-3
    att = _quaternion_attitude((float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4)))
    if isinstance(att, Drop):
        return att
    rates = _v(msg, "rollspeed", "pitchspeed", "yawspeed")
    drop = check_rates(rates)
    return drop or Reading("ATTITUDE_QUATERNION", t, attitude_rad=att, rates_rad_s=rates)


def decode_hil_state_quaternion(msg: Any) -> Reading | Drop:
    """HIL_STATE_QUATERNION (a simulator's truth; PX4 SIH's display link):
    ``attitude_quaternion`` w, x, y, z (FRD in NED), roll/pitch/yawspeed (rad/s,
    body), vx/vy/vz (cm/s, NED), ``time_usec``.

    xacc/yacc/zacc are deliberately not used. The message defines them in mG,
    but senders fill them otherwise: PX4's stream puts the local position's
    NED acceleration in m/s² there, truncated to whole m/s² (so about 0 in a
    hover, not the −1 g of a specific force), the PX4 Gazebo plugin the body's
    kinematic acceleration × 1000. Read as mG specific force either would be
    free fall. The feed differentiates the velocity instead, which both fill
    alike. Latitude, longitude, altitude and airspeeds are not used either.
    """
    t = float(msg.time_usec) * 1e-6
    q = tuple(float(c) for c in msg.attitude_quaternion)
    att = _quaternion_attitude((q[0], q[1], q[2], q[3]))
    if isinstance(att, Drop):
        return att
    rates = _v(msg, "rollspeed", "pitchspeed", "yawspeed")
    vel = _v(msg, "vx", "vy", "vz", 1e-2)
    drop = _first(check_rates(rates), check_velocity(vel))
    return drop or Reading("HIL_STATE_QUATERNION", t, attitude_rad=att, rates_rad_s=rates,
                           velocity_ned_m_s=vel)


def decode_ahrs2(msg: Any) -> Reading | Drop:
    """AHRS2 (ArduPilot's second attitude estimate): roll, pitch, yaw (rad, ZYX,
    NED). No rates and no timestamp: the feed takes the rates elsewhere
    (docs/mavlink.md). Altitude, lat and lng are not used."""
    att = _v(msg, "roll", "pitch", "yaw")
    drop = check_attitude(att)
    return drop or Reading("AHRS2", None, attitude_rad=att)


def decode_highres_imu(msg: Any) -> Reading | Drop:
    """HIGHRES_IMU: x/y/zacc, specific force in m/s² (body FRD); x/y/zgyro rad/s
    (the rates an AHRS2 attitude lacks).

    ``fields_updated`` is not consulted: senders disagree on it, and a stale
    field is still a plausible value.
    """
    t = float(msg.time_usec) * 1e-6
    f = _v(msg, "xacc", "yacc", "zacc")
    gyro = _v(msg, "xgyro", "ygyro", "zgyro")
    drop = _first(check_specific_force(f), check_rates(gyro))
    return drop or Reading("HIGHRES_IMU", t, rates_rad_s=gyro, specific_force_m_s2=f)


def _milli_imu(name: str, msg: Any, t: float) -> Reading | Drop:
    """x/y/zacc in mG, x/y/zgyro in mrad/s (body FRD), converted to SI."""
    f = _v(msg, "xacc", "yacc", "zacc", G0_M_S2 * 1e-3)
    gyro = _v(msg, "xgyro", "ygyro", "zgyro", 1e-3)
    drop = _first(check_specific_force(f), check_rates(gyro))
    return drop or Reading(name, t, rates_rad_s=gyro, specific_force_m_s2=f)


def decode_scaled_imu(msg: Any) -> Reading | Drop:
    """SCALED_IMU: x/y/zacc in mG, gyro in mrad/s (body FRD), ``time_boot_ms``."""
    return _milli_imu("SCALED_IMU", msg, float(msg.time_boot_ms) * 1e-3)


def decode_scaled_imu2(msg: Any) -> Reading | Drop:
    """SCALED_IMU2, the second IMU (ArduPilot's IMU 1): as SCALED_IMU."""
    return _milli_imu("SCALED_IMU2", msg, float(msg.time_boot_ms) * 1e-3)


def decode_scaled_imu3(msg: Any) -> Reading | Drop:
    """SCALED_IMU3, the third IMU: as SCALED_IMU."""
    return _milli_imu("SCALED_IMU3", msg, float(msg.time_boot_ms) * 1e-3)


def decode_raw_imu(msg: Any) -> Reading | Drop:
    """RAW_IMU read as ArduPilot fills it: the same scaling as SCALED_IMU.

    ArduPilot's GCS_MAVLINK::send_raw_imu sends its first IMU's accel × 1000/g
    (mG) and gyro × 1000 (mrad/s), FRD, with ``time_usec`` in µs since boot;
    ``id`` is 0 (its other IMUs go out as SCALED_IMU2/3) and is not consulted.
    The message itself means raw sensor counts, and another sender's counts
    (say 4096 per g) cannot be told apart from mG: a level vehicle would read
    about 4 g, inside every bound. So the feed ranks RAW_IMU below the scaled
    IMUs and SIM_STATE (docs/mavlink.md).
    """
    return _milli_imu("RAW_IMU", msg, float(msg.time_usec) * 1e-6)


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


# MAV_LANDED_STATE: 1 on ground; 2 in air, 3 taking off, 4 landing. 0 is
# undefined, and so is a value this version does not know (the enum may grow):
# it reads as None, not as a drop, for the field is the sender's to extend.
_LANDED: dict[int, bool] = {1: True, 2: False, 3: False, 4: False}


def decode_extended_sys_state(msg: Any) -> Reading:
    """EXTENDED_SYS_STATE: ``landed_state`` to True (on the ground), False (in
    the air, taking off, landing) or None (undefined). ``vtol_state`` is not used."""
    return Reading("EXTENDED_SYS_STATE", None, landed=_LANDED.get(int(msg.landed_state)))


_DECODERS: dict[str, Callable[[Any], Reading | Drop]] = {
    "ATTITUDE": decode_attitude,
    "ATTITUDE_QUATERNION": decode_attitude_quaternion,
    "HIL_STATE_QUATERNION": decode_hil_state_quaternion,
    "AHRS2": decode_ahrs2,
    "HIGHRES_IMU": decode_highres_imu,
    "SCALED_IMU": decode_scaled_imu,
    "SCALED_IMU2": decode_scaled_imu2,
    "SCALED_IMU3": decode_scaled_imu3,
    "RAW_IMU": decode_raw_imu,
    "SIM_STATE": decode_sim_state,
    "LOCAL_POSITION_NED": decode_local_position_ned,
    "EXTENDED_SYS_STATE": decode_extended_sys_state,
}


def decode(msg: Any) -> Reading | Drop | None:
    """Decode a motion message; None for a message type that carries no motion."""
    decoder = _DECODERS.get(msg.get_type())
    if decoder is None:
        return None
    return decoder(msg)
