"""Euler-angle rotations, vectorized over poses, and their derivatives.

``zyx``: R = Rz(yaw)·Ry(pitch)·Rx(roll) (aerospace, MAVLink ATTITUDE).
``xyz``: R = Rx(roll)·Ry(pitch)·Rz(yaw) (the paper's code). R maps the
platform frame to the base frame.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hil.platformconfig import EulerOrder

Array = npt.NDArray[np.float64]


def _elementary(angles: Array) -> tuple[Array, Array, Array, Array, Array, Array]:
    """Rx, Ry, Rz and their derivatives for (N, 3) angles (roll, pitch, yaw)."""
    n = angles.shape[0]
    c = np.cos(angles)
    s = np.sin(angles)
    one = np.ones(n)
    zero = np.zeros(n)
    cx, cy, cz = c[:, 0], c[:, 1], c[:, 2]
    sx, sy, sz = s[:, 0], s[:, 1], s[:, 2]

    def m(*rows: Array) -> Array:
        return np.stack(rows, axis=-1).reshape(n, 3, 3)

    rx = m(one, zero, zero, zero, cx, -sx, zero, sx, cx)
    ry = m(cy, zero, sy, zero, one, zero, -sy, zero, cy)
    rz = m(cz, -sz, zero, sz, cz, zero, zero, zero, one)
    drx = m(zero, zero, zero, zero, -sx, -cx, zero, cx, -sx)
    dry = m(-sy, zero, cy, zero, zero, zero, -cy, zero, -sy)
    drz = m(-sz, -cz, zero, cz, -sz, zero, zero, zero, zero)
    return rx, ry, rz, drx, dry, drz


def rotation_matrices(angles: Array, order: EulerOrder = "zyx") -> Array:
    """(N, 3) roll, pitch, yaw → (N, 3, 3) rotation matrices."""
    a = np.asarray(angles, dtype=np.float64)
    c = np.cos(a)
    s = np.sin(a)
    cr, cp, cy = c[:, 0], c[:, 1], c[:, 2]
    sr, sp, sy = s[:, 0], s[:, 1], s[:, 2]
    out = np.empty((a.shape[0], 3, 3))
    if order == "zyx":
        out[:, 0, 0] = cy * cp
        out[:, 0, 1] = cy * sp * sr - sy * cr
        out[:, 0, 2] = cy * sp * cr + sy * sr
        out[:, 1, 0] = sy * cp
        out[:, 1, 1] = sy * sp * sr + cy * cr
        out[:, 1, 2] = sy * sp * cr - cy * sr
        out[:, 2, 0] = -sp
        out[:, 2, 1] = cp * sr
        out[:, 2, 2] = cp * cr
    else:
        out[:, 0, 0] = cp * cy
        out[:, 0, 1] = -cp * sy
        out[:, 0, 2] = sp
        out[:, 1, 0] = cr * sy + sr * sp * cy
        out[:, 1, 1] = cr * cy - sr * sp * sy
        out[:, 1, 2] = -sr * cp
        out[:, 2, 0] = sr * sy - cr * sp * cy
        out[:, 2, 1] = sr * cy + cr * sp * sy
        out[:, 2, 2] = cr * cp
    return out


def rotation_derivatives(angles: Array, order: EulerOrder = "zyx") -> tuple[Array, Array]:
    """R and dR/d(roll, pitch, yaw): shapes (N, 3, 3) and (N, 3, 3, 3), last index = angle."""
    a = np.asarray(angles, dtype=np.float64)
    rx, ry, rz, drx, dry, drz = _elementary(a)
    if order == "zyx":
        r = rz @ ry @ rx
        d = (rz @ ry @ drx, rz @ dry @ rx, drz @ ry @ rx)
    else:
        r = rx @ ry @ rz
        d = (drx @ ry @ rz, rx @ dry @ rz, rx @ ry @ drz)
    return r, np.stack(d, axis=-1)


def angular_velocity(
    angles: Array, rates: Array, order: EulerOrder = "zyx", accels: Array | None = None
) -> tuple[Array, Array]:
    """Base-frame angular velocity ω and acceleration α from Euler angles, rates, accelerations.

    ω is the sum of each rate about its (moving) axis; α adds the rate at which
    those axes turn, so no finite differences are needed.
    """
    a = np.asarray(angles, dtype=np.float64)
    w = np.asarray(rates, dtype=np.float64)
    acc = np.zeros_like(w) if accels is None else np.asarray(accels, dtype=np.float64)
    rx, ry, rz, _, _, _ = _elementary(a)
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.array([0.0, 1.0, 0.0])
    ez = np.array([0.0, 0.0, 1.0])
    n = a.shape[0]
    if order == "zyx":
        # ω = ψ̇ z + θ̇ Rz y + φ̇ Rz Ry x
        a1 = np.broadcast_to(ez, (n, 3))
        a2 = rz @ ey
        a3 = (rz @ ry) @ ex
        r1, r2, r3 = w[:, 2], w[:, 1], w[:, 0]
        q1, q2, q3 = acc[:, 2], acc[:, 1], acc[:, 0]
    else:
        # ω = φ̇ x + θ̇ Rx y + ψ̇ Rx Ry z
        a1 = np.broadcast_to(ex, (n, 3))
        a2 = rx @ ey
        a3 = (rx @ ry) @ ez
        r1, r2, r3 = w[:, 0], w[:, 1], w[:, 2]
        q1, q2, q3 = acc[:, 0], acc[:, 1], acc[:, 2]
    w1 = r1[:, None] * a1
    w12 = w1 + r2[:, None] * a2
    omega = w12 + r3[:, None] * a3
    # d/dt of the second axis is (first rate × it); of the third, (ω of the first two × it).
    alpha = (
        q1[:, None] * a1
        + q2[:, None] * a2
        + q3[:, None] * a3
        + r2[:, None] * np.cross(w1, a2)
        + r3[:, None] * np.cross(w12, a3)
    )
    return omega, alpha
