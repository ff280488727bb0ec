"""Coordinate frames of the MAVLink feed: NED/FRD to the platform's, rotations, gravity.

MAVLink states attitude in the local NED frame with a body FRD frame (x forward,
y right, z down), Euler ZYX (yaw, then pitch, then roll). The platform works in
a base frame with z up; its body frame is FLU (x forward, y left, z up).
Converting FRD to FLU is the 180° rotation about x, ``diag(1, -1, -1)``:
vectors map as (x, y, z) → (x, -y, -z); Euler angles as roll → roll,
pitch → -pitch, yaw → -yaw (a nose-up vehicle pitch is a negative platform
pitch).

Pure math on tuples: nothing here knows a message (those are :mod:`hil.mavlink.decode`).
"""

from __future__ import annotations

import math

G0_M_S2 = 9.80665  # standard gravity: the unit of SCALED_IMU's mG and of "10 g"

Vec3 = tuple[float, float, float]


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


def _quaternion_product(a: tuple[float, float, float, float],
                        b: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def body_rates_between(prev: Vec3, att: Vec3, dt_s: float) -> Vec3:
    """Body FRD rates (p, q, r) that turn ZYX attitude ``prev`` into ``att`` in ``dt_s``.

    Through the relative rotation, not Euler-angle differences: a yaw or roll
    crossing ±π and pitch near ±90° (where roll and yaw trade off) need no
    special case. The rate is the constant one that does the turn, the shorter
    way round.
    """
    q0 = euler_to_quaternion(*prev)
    q1 = euler_to_quaternion(*att)
    w, x, y, z = _quaternion_product((q0[0], -q0[1], -q0[2], -q0[3]), q1)
    if w < 0.0:  # q and -q are the same rotation; take the shorter way
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (0.0, 0.0, 0.0)
    k = 2.0 * math.atan2(s, w) / (s * dt_s)
    return (x * k, y * k, z * k)


def specific_force_from_velocity(
    att: Vec3, v_prev_ned: Vec3, v_ned: Vec3, dt_s: float
) -> Vec3:
    """Body FRD specific force from two NED velocities: f = R^T (dv/dt - g)."""
    a = tuple((b - p) / dt_s for p, b in zip(v_prev_ned, v_ned, strict=True))
    return ned_to_body(att, (a[0], a[1], a[2] - G0_M_S2))
