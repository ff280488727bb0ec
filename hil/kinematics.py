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


@dataclass(frozen=True)
class LegFrames:
    """Per pose and leg what the workspace check and the leg speeds share: :func:`leg_frames`.

    Legs are the last axis. ``jac_t`` holds, per pose, the transpose of
    :func:`twist_jacobian` with its rotational part divided by the platform's
    characteristic length L, as :func:`condition_numbers` scales it: rows u_x,
    u_y, u_z, then ((R·P_i) × u_i)/L.
    """

    rows: Array  # (N, 9, 6): jac_t, cos_base, cos_platform, length, one row each per leg
    rates_to_omega: Array  # (N, 3, 3) L·E: ω·L = L·E·(roll, pitch, yaw rates), ω in the base frame

    @property
    def jac_t(self) -> Array:
        """(N, 6, 6) the scaled twist Jacobian, transposed (legs in columns)."""
        return self.rows[:, :6]

    @property
    def cos_base(self) -> Array:
        """(N, 6) u_i · a_i: the leg to its home axis a_i, at the base."""
        return self.rows[:, 6]

    @property
    def cos_platform(self) -> Array:
        """(N, 6) (Rᵀu_i) · a_i: the same in the platform frame."""
        return self.rows[:, 7]

    @property
    def length(self) -> Array:
        """(N, 6) |l_i|."""
        return self.rows[:, 8]

    @property
    def checked(self) -> Array:
        """(N, 3, 6) what the workspace limits bound: cos_base, cos_platform, length."""
        return self.rows[:, 6:]

    @property
    def unit(self) -> Array:
        """(N, 3, 6) u_i = l_i / |l_i|."""
        return self.jac_t[:, :3]

    def leg_rates(self, velocities: Array) -> Array:
        """(N, 6) signed l̇_i = u_i·ṗ + ((R·P_i) × u_i)·ω for pose velocities (N, 6):
        ``pose_jacobian(...)[1] @ q̇`` to rounding, without the Jacobian's derivatives."""
        n = velocities.shape[0]
        twist = np.empty((n, 1, 6))  # (ṗ, L·ω) per pose
        twist[:, 0, :3] = velocities[:, :3]
        np.matmul(self.rates_to_omega, velocities[:, 3:, None], out=twist[:, :, 3:].transpose(0, 2, 1))
        out: Array = (twist @ self.jac_t)[:, 0]
        return out


def leg_frames(platform: Platform, q: Array) -> LegFrames:
    """:class:`LegFrames` of (N, 6) poses, which the caller has validated (``as_poses``).

    The same quantities as ``twist_jacobian`` and ``hil.workspace.evaluate``'s
    cones, to rounding, in about a dozen numpy calls whatever N (numpy's cost per
    call, not the arithmetic, is what a tick's few poses pay): the follower's
    per-tick path. Every entry of R is a sum of products of one of (1, cos, sin) of
    each angle, and a leg l_i = R·P_i + p + (0, 0, h) − B_i adds p linearly; so
    l_i, l_i·a_i, l_i·(R·a_i), (R·P_i) × l_i and the Euler rates' axes are,
    for all poses at once, one matrix product of the products of those
    triples (the few of the 27 that these use) and (1, x, y, z) with constant
    coefficients (:func:`_frame_coefficients`). Dividing by |l_i| gives the
    unit-vector quantities.
    """
    n = q.shape[0]
    coefficients, used = _frame_coefficients(platform)
    trig = np.ones((n, 13))
    np.cos(q[:, 3:], out=trig[:, 1:9:3])
    np.sin(q[:, 3:], out=trig[:, 2:9:3])
    trig[:, 10:] = q[:, :3]
    rot = (trig[:, 0:3, None] * trig[:, None, 3:6]).reshape(n, 9, 1) * trig[:, None, 6:9]
    mono = rot.reshape(n, 27)[:, used, None] * trig[:, None, 9:]
    big = mono.reshape(n, 4 * len(used)) @ coefficients
    legs = big[:, :18].reshape(n, 3, 6)
    rows = np.empty((n, 9, 6))
    length = rows[:, 8]
    np.sqrt(np.einsum("nci,nci->ni", legs, legs), out=length)
    np.divide(big[:, :48].reshape(n, 8, 6), length[:, None, :], out=rows[:, :8])
    return LegFrames(rows, big[:, 48:].reshape(n, 3, 3))


def _elementary_coefficients(axis: int) -> Array:
    """(3, 3, 3): the rotation about ``axis`` as coefficients of (1, cos, sin)."""
    e = np.zeros((3, 3, 3))
    a, b = [(1, 2), (2, 0), (0, 1)][axis]
    e[axis, axis, 0] = 1.0
    e[a, a, 1] = e[b, b, 1] = 1.0
    e[b, a, 2] = 1.0
    e[a, b, 2] = -1.0
    return e


def _rotation_coefficients(order: str) -> Array:
    """(27, 3, 3): R as coefficients of trig[roll] ⊗ trig[pitch] ⊗ trig[yaw]."""
    ex, ey, ez = (_elementary_coefficients(k) for k in range(3))
    if order == "zyx":  # R = Rz·Ry·Rx
        r = np.einsum("ikc,klb,lja->abcij", ez, ey, ex)
    else:  # R = Rx·Ry·Rz
        r = np.einsum("ika,klb,ljc->abcij", ex, ey, ez)
    out: Array = r.reshape(27, 3, 3)
    return out


def _rate_axes(order: str) -> Array:
    """(27, 3, 3): E with ω = E·(roll, pitch, yaw rates), as coefficients like R's."""
    ex, ez = _elementary_coefficients(0), _elementary_coefficients(2)
    unit = np.eye(3)
    e = np.zeros((27, 3, 3))
    if order == "zyx":
        # ω = ψ̇ z + θ̇ Rz·y + φ̇ Rz·Ry·x
        e[:, :, 0] = _rotation_coefficients(order)[:, :, 0]  # Rz·Ry·Rx·x = Rz·Ry·x
        e[[0, 1, 2], :, 1] = np.einsum("ikc,k->ci", ez, unit[1])  # products 1·1·(1, c, s) of yaw
        e[0, :, 2] = unit[2]
    else:
        # ω = φ̇ x + θ̇ Rx·y + ψ̇ Rx·Ry·z
        e[0, :, 0] = unit[0]
        e[[0, 9, 18], :, 1] = np.einsum("ika,k->ai", ex, unit[1])  # (1, c, s) of roll·1·1
        e[:, :, 2] = _rotation_coefficients(order)[:, :, 2]  # Rx·Ry·Rz·z = Rx·Ry·z
    return e


def _frame_coefficients(platform: Platform) -> tuple[Array, npt.NDArray[np.intp]]:
    """(4·M, 57) coefficients and the M products trig[roll]·trig[pitch]·trig[yaw] (of 27)
    that they use: from those times (1, x, y, z) to l_i (3 × 6), ((R·P_i) × l_i)/L
    (3 × 6), l_i·a_i (6), l_i·(R·a_i) (6) and L·E (3 × 3), rows of 6 legs (cached on the
    platform)."""
    cached: tuple[Array, npt.NDArray[np.intp]] | None = platform.__dict__.get("_frame_coefficients")
    if cached is None:
        r = _rotation_coefficients(platform.euler)  # (27, 3, 3)
        arm = np.einsum("mij,kj->mik", r, platform.plat)  # (27, 3 xyz, 6 legs): R·P_i
        rax = np.einsum("mij,kj->mik", r, platform.home_axis)  # R·a_i
        const = (np.array([0.0, 0.0, platform.home_height_m]) - platform.base).T  # (3, 6)
        one = np.zeros(27)
        one[0] = 1.0  # the product 1·1·1
        # l_i = R·P_i + (0, 0, h) − B_i + p: per (trig product m, pose factor f), (3, 6).
        legs = np.zeros((27, 4, 3, 6))
        legs[:, 0] = arm + one[:, None, None] * const
        for k in range(3):
            legs[0, 1 + k, k, :] = 1.0
        # (R·P_i) × l_i is bilinear in R, so products of two trig terms would appear;
        # but (R·P_i) × (R·P_i) = 0, leaving (R·P_i) × ((0, 0, h) − B_i + p): linear.
        moment = np.zeros((27, 4, 3, 6))
        moment[:, 0] = np.cross(arm, const[None], axis=1)
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1.0
            moment[:, 1 + k] = np.cross(arm, e[None, :, None], axis=1)
        moment /= platform.char_length_m
        # l_i·a_i and l_i·(R·a_i) = P_i·a_i + ((0, 0, h) − B_i + p)·(R·a_i) (R is orthogonal).
        dot_base = np.einsum("mfci,ic->mfi", legs, platform.home_axis)
        dot_plat = np.zeros((27, 4, 6))
        dot_plat[:, 0] = (np.einsum("ij,ij->i", platform.plat, platform.home_axis)[None] * one[:, None]
                          + np.einsum("mci,ci->mi", rax, const))
        dot_plat[:, 1:] = rax
        rates = np.zeros((27, 4, 9))
        rates[:, 0] = _rate_axes(platform.euler).reshape(27, 9) * platform.char_length_m
        blocks = [legs.reshape(27, 4, 18), moment.reshape(27, 4, 18), dot_base, dot_plat, rates]
        table = np.concatenate(blocks, axis=2)
        used = np.flatnonzero(np.abs(table).reshape(27, -1).sum(axis=1) > 0)
        cached = (np.ascontiguousarray(table[used].reshape(4 * len(used), 57)), used)
        object.__setattr__(platform, "_frame_coefficients", cached)
    return cached
