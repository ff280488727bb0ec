"""Inverse and forward kinematics and the Jacobians: pure functions of the geometry.

A pose is (x, y, z, roll, pitch, yaw): translation in metres from the home
position, angles in radians. Leg vector l_i = p + R·P_i − B_i with
p = (x, y, home_height + z). Lengths are absolute, never deltas.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hil.errors import ConvergenceError, InputError
from hil.geometry import Platform
from hil.rotation import rotation_derivatives, rotation_matrices

Array = npt.NDArray[np.float64]

FK_TOLERANCE_M = 1e-9
FK_MAX_ITERATIONS = 50
POLISH_BELOW_M = 1e-13


def as_poses(poses: object, name: str = "pose") -> Array:
    """(6,) or (N, 6) finite floats → (N, 6); anything else is refused in one line."""
    try:
        arr = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be numbers x,y,z,roll,pitch,yaw") from None
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise InputError(f"{name}: must have 6 values (x,y,z,roll,pitch,yaw), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise InputError(f"{name}: row {bad} has NaN or inf; every value must be finite")
    return arr


def as_legs(lengths: object) -> Array:
    try:
        arr = np.asarray(lengths, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("legs: must be six numbers (m)") from None
    if arr.shape != (6,):
        raise InputError(f"legs: must be six lengths in metres, got shape {arr.shape}")
    if not np.isfinite(arr).all() or (arr <= 0).any():
        raise InputError("legs: every length must be finite and > 0 (m)")
    return arr


def leg_vectors(platform: Platform, poses: object) -> Array:
    """(N, 6) poses → (N, 6, 3) leg vectors from base anchor to platform anchor."""
    q = as_poses(poses)
    r = rotation_matrices(q[:, 3:], platform.euler)
    p = q[:, :3].copy()
    p[:, 2] += platform.home_height_m
    out: Array = p[:, None, :] + np.einsum("nij,kj->nki", r, platform.plat) - platform.base[None]
    return out


def _first_columns(q: Array, order: str) -> tuple[Array, ...]:
    """The six entries of R's first two columns, each (N, 1): all IK needs (anchors have z = 0)."""
    c = np.cos(q[:, 3:])
    s = np.sin(q[:, 3:])
    cr, cp, cy = c[:, 0:1], c[:, 1:2], c[:, 2:3]
    sr, sp, sy = s[:, 0:1], s[:, 1:2], s[:, 2:3]
    if order == "zyx":
        spsr = sp * sr
        return cy * cp, cy * spsr - sy * cr, sy * cp, sy * spsr + cy * cr, -sp, cp * sr
    srsp = sr * sp
    crsp = cr * sp
    return (cp * cy, -cp * sy, cr * sy + srsp * cy, cr * cy - srsp * sy,
            sr * sy - crsp * cy, sr * cy + crsp * sy)


def inverse_kinematics(platform: Platform, poses: object) -> Array:
    """(N, 6) or (6,) poses → (N, 6) leg lengths (m). No Python loop over poses."""
    q = as_poses(poses)
    r00, r01, r10, r11, r20, r21 = _first_columns(q, platform.euler)
    P = platform.plat
    B = platform.base
    lx = (q[:, 0:1] - B[:, 0]) + r00 * P[:, 0] + r01 * P[:, 1]
    ly = (q[:, 1:2] - B[:, 1]) + r10 * P[:, 0] + r11 * P[:, 1]
    lz = (q[:, 2:3] + (platform.home_height_m - B[:, 2])) + r20 * P[:, 0] + r21 * P[:, 1]
    lx *= lx
    ly *= ly
    lz *= lz
    lx += ly
    lx += lz
    out: Array = np.sqrt(lx, out=lx)
    return out


def ik_one(platform: Platform, pose: tuple[float, ...] | list[float]) -> list[float]:
    """Single-pose IK in plain floats: the per-tick path, no array overhead.

    The caller guarantees six finite floats (the run loop has validated them).
    """
    x, y, z, roll, pitch, yaw = pose
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    if platform.euler == "zyx":
        r00, r01 = cy * cp, cy * sp * sr - sy * cr
        r10, r11 = sy * cp, sy * sp * sr + cy * cr
        r20, r21 = -sp, cp * sr
    else:
        r00, r01 = cp * cy, -cp * sy
        r10, r11 = cr * sy + sr * sp * cy, cr * cy - sr * sp * sy
        r20, r21 = sr * sy - cr * sp * cy, sr * cy + cr * sp * sy
    z += platform.home_height_m
    out = []
    for (px, py, _), (bx, by, bz) in zip(_plat_list(platform), _base_list(platform), strict=True):
        lx = x + r00 * px + r01 * py - bx
        ly = y + r10 * px + r11 * py - by
        lz = z + r20 * px + r21 * py - bz
        out.append(math.sqrt(lx * lx + ly * ly + lz * lz))
    return out


def _plat_list(platform: Platform) -> list[tuple[float, float, float]]:
    cached: list[tuple[float, float, float]] | None = platform.__dict__.get("_plat_list")
    if cached is None:
        cached = [tuple(map(float, row)) for row in platform.plat]  # type: ignore[misc]
        object.__setattr__(platform, "_plat_list", cached)
    return cached


def _base_list(platform: Platform) -> list[tuple[float, float, float]]:
    cached: list[tuple[float, float, float]] | None = platform.__dict__.get("_base_list")
    if cached is None:
        cached = [tuple(map(float, row)) for row in platform.base]  # type: ignore[misc]
        object.__setattr__(platform, "_base_list", cached)
    return cached


def pose_jacobian(platform: Platform, poses: object) -> tuple[Array, Array]:
    """Leg lengths (N, 6) and J = ∂l/∂pose (N, 6, 6): rows legs, columns x, y, z, roll, pitch, yaw."""
    q = as_poses(poses)
    r, dr = rotation_derivatives(q[:, 3:], platform.euler)
    p = q[:, :3].copy()
    p[:, 2] += platform.home_height_m
    rp = np.einsum("nij,kj->nki", r, platform.plat)
    legs = p[:, None, :] + rp - platform.base[None]
    length = np.linalg.norm(legs, axis=2)
    u = legs / length[..., None]
    drp = np.einsum("nija,kj->nkia", dr, platform.plat)  # (N, 6, 3, 3 angles)
    jac = np.empty((q.shape[0], 6, 6))
    jac[:, :, :3] = u
    jac[:, :, 3:] = np.einsum("nki,nkia->nka", u, drp)
    return length, jac


def twist_jacobian(platform: Platform, poses: object) -> Array:
    """J with rows [u_i, (R·P_i) × u_i]: leg rates from the platform twist (v, ω), (N, 6, 6)."""
    q = as_poses(poses)
    r = rotation_matrices(q[:, 3:], platform.euler)
    p = q[:, :3].copy()
    p[:, 2] += platform.home_height_m
    rp = np.einsum("nij,kj->nki", r, platform.plat)
    legs = p[:, None, :] + rp - platform.base[None]
    u = legs / np.linalg.norm(legs, axis=2)[..., None]
    return np.concatenate([u, np.cross(rp, u)], axis=2)


def condition_numbers(platform: Platform, poses: object) -> Array:
    """Condition number of the twist Jacobian with rotations scaled by the platform radius."""
    jac = twist_jacobian(platform, poses)
    jac[:, :, 3:] /= platform.char_length_m
    sv = np.linalg.svd(jac, compute_uv=False)
    with np.errstate(divide="ignore"):
        out: Array = sv[:, 0] / sv[:, -1]
    return out


@dataclass(frozen=True)
class FkResult:
    """The outcome of forward kinematics; ``pose`` is only meaningful when converged."""

    pose: Array
    converged: bool
    iterations: int  # Newton steps taken
    residual_m: float  # largest leg residual at the last evaluation (before a final polish)


def _rotation_stack(angles: Array, order: str) -> Array:
    """(4, 3, 2): the first two columns of R, ∂R/∂roll, ∂R/∂pitch, ∂R/∂yaw for one pose.

    Platform anchors lie in the platform's z = 0 plane, so the third column never
    matters; writing the entries out is ~10× cheaper than multiplying matrices.
    """
    cr, sr = math.cos(angles[0]), math.sin(angles[0])
    cp, sp = math.cos(angles[1]), math.sin(angles[1])
    cy, sy = math.cos(angles[2]), math.sin(angles[2])
    if order == "zyx":
        flat = [
            cy * cp, cy * sp * sr - sy * cr, sy * cp, sy * sp * sr + cy * cr, -sp, cp * sr,
            0.0, cy * sp * cr + sy * sr, 0.0, sy * sp * cr - cy * sr, 0.0, cp * cr,
            -cy * sp, cy * cp * sr, -sy * sp, sy * cp * sr, -cp, -sp * sr,
            -sy * cp, -sy * sp * sr - cy * cr, cy * cp, cy * sp * sr - sy * cr, 0.0, 0.0,
        ]
    else:
        flat = [
            cp * cy, -cp * sy, cr * sy + sr * sp * cy, cr * cy - sr * sp * sy,
            sr * sy - cr * sp * cy, sr * cy + cr * sp * sy,
            0.0, 0.0, -sr * sy + cr * sp * cy, -sr * cy - cr * sp * sy,
            cr * sy + sr * sp * cy, cr * cy - sr * sp * sy,
            -sp * cy, sp * sy, sr * cp * cy, -sr * cp * sy, -cr * cp * cy, cr * cp * sy,
            -cp * sy, -cp * cy, cr * cy - sr * sp * sy, -cr * sy - sr * sp * cy,
            sr * cy + cr * sp * sy, -sr * sy + cr * sp * cy,
        ]
    return np.array(flat).reshape(4, 3, 2)


def forward_kinematics_result(
    platform: Platform,
    lengths: object,
    guess: object | None = None,
    *,
    tol_m: float = FK_TOLERANCE_M,
    max_iterations: int = FK_MAX_ITERATIONS,
) -> FkResult:
    """Newton–Raphson on the leg residual with the analytic Jacobian ∂l/∂pose.

    ``guess`` warm-starts from the last pose (default: the neutral pose). This
    is the per-tick path for one pose, so it avoids the batched helpers' overhead.
    """
    target = as_legs(lengths)
    q = platform.neutral_pose if guess is None else as_poses(guess, "guess")[0].copy()
    pt = platform.plat[:, :2].T  # (2, 6): anchors have z = 0
    bt = platform.base.T
    lift = np.array([0.0, 0.0, platform.home_height_m])
    jac = np.empty((6, 6))
    residual = math.inf
    steps = 0  # Newton steps taken
    for it in range(max_iterations + 1):
        rot = _rotation_stack(q[3:], platform.euler)
        rp = rot @ pt  # (4, 3, 6): R·P_i and its derivatives
        legs = rp[0] + (q[:3] + lift)[:, None] - bt
        length = np.sqrt((legs * legs).sum(axis=0))
        err = length - target
        residual = float(np.abs(err).max())
        done = residual <= tol_m
        if done and residual <= POLISH_BELOW_M:
            return FkResult(q, True, it, residual)
        if it == max_iterations and not done:
            break
        u = legs / length
        jac[:, :3] = u.T
        jac[:, 3:] = (u[None] * rp[1:]).sum(axis=1).T
        try:
            step = np.linalg.solve(jac, err)
        except np.linalg.LinAlgError:
            break
        q = q - step
        steps = it + 1
        if done:
            # One more Newton step from inside the tolerance costs no extra evaluation
            # and, converging quadratically, takes the pose error from ~1e-9 to ~1e-16.
            return FkResult(q, True, it + 1, residual)
        if not np.isfinite(q).all() or np.abs(q[3:]).max() > 4 * math.pi:
            break
    return FkResult(q, False, steps, residual)


def forward_kinematics(platform: Platform, lengths: object, guess: object | None = None) -> Array:
    """The pose for six leg lengths; raises ConvergenceError rather than return a non-pose."""
    res = forward_kinematics_result(platform, lengths, guess)
    if not res.converged:
        legs = as_legs(lengths)
        lo, hi = platform.home_leg_m, platform.home_leg_m + platform.stroke_m
        outside = [f"leg {i + 1} = {v:.4f} m" for i, v in enumerate(legs)
                   if not lo[i] - FK_TOLERANCE_M <= v <= hi[i] + FK_TOLERANCE_M]
        hint = (f"; {', '.join(outside)} outside the actuators' {lo.min():.4f}–{hi.max():.4f} m"
                if outside else "")
        raise ConvergenceError(
            f"forward kinematics did not converge after {res.iterations} Newton "
            f"step{'' if res.iterations == 1 else 's'} "
            f"(leg residual {res.residual_m:.3g} m > {FK_TOLERANCE_M:g} m): "
            f"these lengths do not close the platform{hint}"
        )
    return res.pose
