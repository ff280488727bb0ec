"""The workspace: stroke, joint cone angles and distance from singularity.

:func:`evaluate` is vectorized over whole trajectories and returns margins for
every pose and leg; :func:`violations` turns them into records naming the
leg, quantity, value, limit and margin. A margin < 0 is a violation.
:func:`reachable` (and :class:`Reachability`, which keeps its SVD references
between calls) gives ``evaluate(...).ok`` alone, without an SVD per pose: the
follower's per-tick path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hil.errors import WorkspaceError
from hil.geometry import Platform
from hil.kinematics import LegFrames, as_poses, inverse_kinematics, leg_frames, leg_vectors, twist_jacobian
from hil.rotation import rotation_matrices

Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

# Home is exactly the retracted end stop, so float noise there is not a violation.
STROKE_TOLERANCE_M = 1e-9
# The fast path's values differ from evaluate's by rounding (~1e-15): a margin it finds
# within this of zero (metres, cosines, singular values alike) is left to evaluate, so
# every decision it takes itself is evaluate's.
DECISION_GUARD = 1e-9
# Reachability keeps this many SVD references: a follower going round the same region
# then takes no more SVDs (the planner bench's 2000-tick circle takes 3).
REFERENCES_KEPT = 16


@dataclass(frozen=True)
class Violation:
    index: int  # which pose (row) of the input
    leg: int | None  # 1..6, None for the whole platform (condition number)
    quantity: str  # "stroke_min", "stroke_max", "base_cone", "platform_cone", "condition"
    value: float
    limit: float
    margin: float  # limit distance; negative = by how much the limit is exceeded
    unit: str

    def describe(self) -> str:
        who = f"leg {self.leg}" if self.leg is not None else "platform"
        scale, unit = (1000.0, "mm") if self.unit == "m" else (1.0, self.unit)
        return (
            f"{who} {self.quantity} = {self.value * scale:.2f} {unit} "
            f"(limit {self.limit * scale:.2f} {unit}, over by {-self.margin * scale:.2f} {unit})"
        )


@dataclass(frozen=True)
class WorkspaceReport:
    lengths_m: Array  # (N, 6)
    stroke_m: Array  # (N, 6) actuator position, 0 = retracted
    base_cone_deg: Array  # (N, 6)
    platform_cone_deg: Array  # (N, 6)
    condition: Array  # (N,)
    margins: dict[str, Array]  # quantity → (N, 6) or (N,) margins
    limits: dict[str, float]

    @property
    def ok(self) -> Array:
        """(N,) True where the pose is inside every limit."""
        good = np.ones(self.condition.shape[0], dtype=bool)
        for m in self.margins.values():
            good &= (m >= 0).all(axis=1) if m.ndim == 2 else m >= 0
        return good

    def min_margins(self) -> dict[str, float]:
        return {k: float(np.min(v)) for k, v in self.margins.items()}

    def values(self) -> dict[str, Array]:
        """Per quantity (the keys of ``margins``), the value its margin is measured on."""
        return {"stroke_min": self.stroke_m, "stroke_max": self.stroke_m,
                "base_cone": self.base_cone_deg, "platform_cone": self.platform_cone_deg,
                "condition": self.condition}


_UNITS = {
    "stroke_min": "m",
    "stroke_max": "m",
    "base_cone": "deg",
    "platform_cone": "deg",
    "condition": "",
}


def _angle_deg(a: Array, b: Array) -> Array:
    cos = np.clip(np.einsum("...i,...i->...", a, b), -1.0, 1.0)
    out: Array = np.degrees(np.arccos(cos))
    return out


def evaluate(platform: Platform, poses: object) -> WorkspaceReport:
    q = as_poses(poses)
    lengths = inverse_kinematics(platform, q)
    stroke = lengths - platform.home_leg_m
    legs = leg_vectors(platform, q)
    u = legs / lengths[..., None]
    base_cone = _angle_deg(u, platform.home_axis[None])
    r = rotation_matrices(q[:, 3:], platform.euler)
    u_plat = np.einsum("nji,nkj->nki", r, u)  # leg direction in the platform frame
    plat_cone = _angle_deg(u_plat, platform.home_axis[None])
    jac = twist_jacobian(platform, q)
    jac[:, :, 3:] /= platform.char_length_m
    sv = np.linalg.svd(jac, compute_uv=False)
    with np.errstate(divide="ignore"):
        cond = np.where(sv[:, -1] > 0, sv[:, 0] / np.maximum(sv[:, -1], 1e-300), np.inf)
    base_lim = float(np.degrees(platform.base_cone_rad))
    plat_lim = float(np.degrees(platform.platform_cone_rad))
    margins = {
        "stroke_min": stroke + STROKE_TOLERANCE_M,
        "stroke_max": platform.stroke_m + STROKE_TOLERANCE_M - stroke,
        "base_cone": base_lim - base_cone,
        "platform_cone": plat_lim - plat_cone,
        "condition": platform.max_condition - cond,
    }
    limits = {
        "stroke_min": 0.0,
        "stroke_max": platform.stroke_m,
        "base_cone": base_lim,
        "platform_cone": plat_lim,
        "condition": platform.max_condition,
    }
    return WorkspaceReport(lengths, stroke, base_cone, plat_cone, cond, margins, limits)


def violations(report: WorkspaceReport, first_only: bool = False) -> list[Violation]:
    """Every violation in pose order (then by quantity and leg); optionally just the first."""
    values = report.values()
    found: list[Violation] = []
    bad_rows = np.flatnonzero(np.logical_not(report.ok))
    for row in bad_rows:
        for qty, m in report.margins.items():
            if m.ndim == 1:
                if m[row] < 0:
                    found.append(
                        Violation(int(row), None, qty, float(values[qty][row]),
                                  report.limits[qty], float(m[row]), _UNITS[qty])
                    )
                continue
            for leg in np.flatnonzero(m[row] < 0):
                found.append(
                    Violation(int(row), int(leg) + 1, qty, float(values[qty][row, leg]),
                              report.limits[qty], float(m[row, leg]), _UNITS[qty])
                )
        if first_only and found:
            return found[:1]
    return found


def check_pose(platform: Platform, pose: object) -> list[Violation]:
    return violations(evaluate(platform, pose))


def require_reachable(platform: Platform, poses: object) -> WorkspaceReport:
    """Raise WorkspaceError naming the first violation; return the report otherwise."""
    report = evaluate(platform, poses)
    first = violations(report, first_only=True)
    if first:
        v = first[0]
        raise WorkspaceError(f"pose {v.index}: {v.describe()}")
    return report


def first_violation_one(platform: Platform, pose: list[float]) -> Violation | None:
    """The first violation of one pose (same order and values as :func:`violations`), or None.

    The per-tick guard's path: the same checks as :func:`evaluate` without the
    batch machinery, ~4× cheaper for a single pose.
    """
    q = np.asarray(pose, dtype=np.float64)
    r = rotation_matrices(q[None, 3:], platform.euler)[0]
    rp = platform.plat @ r.T  # (6, 3): R·P_i
    p = q[:3] + np.array([0.0, 0.0, platform.home_height_m])
    legs = p + rp - platform.base
    length = np.sqrt((legs * legs).sum(axis=1))
    stroke = length - platform.home_leg_m
    u = legs / length[:, None]
    axis = platform.home_axis
    base_cone = np.degrees(np.arccos(np.clip((u * axis).sum(axis=1), -1.0, 1.0)))
    plat_cone = np.degrees(np.arccos(np.clip(((u @ r) * axis).sum(axis=1), -1.0, 1.0)))
    # (R·P_i) × u_i written out: np.cross costs ~50 µs for six rows.
    jac = np.empty((6, 6))
    jac[:, :3] = u
    jac[:, 3] = (rp[:, 1] * u[:, 2] - rp[:, 2] * u[:, 1]) / platform.char_length_m
    jac[:, 4] = (rp[:, 2] * u[:, 0] - rp[:, 0] * u[:, 2]) / platform.char_length_m
    jac[:, 5] = (rp[:, 0] * u[:, 1] - rp[:, 1] * u[:, 0]) / platform.char_length_m
    sv = np.linalg.svd(jac, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    base_lim = float(np.degrees(platform.base_cone_rad))
    plat_lim = float(np.degrees(platform.platform_cone_rad))
    checks: list[tuple[str, np.ndarray, np.ndarray, float]] = [
        ("stroke_min", stroke, stroke + STROKE_TOLERANCE_M, 0.0),
        ("stroke_max", stroke, platform.stroke_m + STROKE_TOLERANCE_M - stroke, platform.stroke_m),
        ("base_cone", base_cone, base_lim - base_cone, base_lim),
        ("platform_cone", plat_cone, plat_lim - plat_cone, plat_lim),
    ]
    for qty, value, margin, limit in checks:
        bad = np.flatnonzero(margin < 0)
        if bad.size:
            leg = int(bad[0])
            return Violation(0, leg + 1, qty, float(value[leg]), limit, float(margin[leg]), _UNITS[qty])
    if not platform.max_condition - cond >= 0:
        return Violation(0, None, "condition", cond, platform.max_condition,
                         platform.max_condition - cond, "")
    return None


class Reachability:
    """``evaluate(platform, poses).ok``, exactly, for a fraction of the cost.

    Strokes and cones are compared on the same geometry as :func:`evaluate`
    (``hil.kinematics.leg_frames``; the cones as cosines, so no arccos); a
    pose with any margin within ``DECISION_GUARD`` of zero is left to
    :func:`evaluate` itself. The condition number needs no SVD per pose: by
    Weyl's inequality |σ_i(A) − σ_i(B)| ≤ ‖A − B‖₂ ≤ ‖A − B‖_F, so with the
    singular values of a reference pose's Jacobian, cond ≤ (σmax₀ + d)/(σmin₀ − d)
    at every pose whose Jacobian is d away (Frobenius), which is within
    ``max_condition`` C while d ≤ (C·σmin₀ − σmax₀)/(1 + C). A pose farther
    than that from every kept reference gets a new one (one SVD), and if that
    does not clear it either, :func:`evaluate`. References are kept between
    calls (the last ``REFERENCES_KEPT``): they change what costs an SVD,
    never a result.
    """

    def __init__(self, platform: Platform) -> None:
        self.platform = platform
        # Per leg: cos of the base cone, of the platform cone, and the leg length, each
        # between these bounds (the cosines have no upper one).
        self._low = np.array([[math.cos(platform.base_cone_rad)] * 6,
                              [math.cos(platform.platform_cone_rad)] * 6,
                              platform.home_leg_m - STROKE_TOLERANCE_M])
        self._high = np.array([[math.inf] * 6, [math.inf] * 6,
                               platform.home_leg_m + (platform.stroke_m + STROKE_TOLERANCE_M)])
        # Jacobianᵀ of each reference pose, and the largest d² each clears.
        self._refs = np.empty((0, 6, 6))
        self._radius2 = np.empty(0)
        self.svds = 0  # reference SVDs taken
        self.fallbacks = 0  # poses left to evaluate

    def _margins(self, f: LegFrames) -> Array:
        """(N, 3, 6) the cone (cosine) and stroke (m) margins of every leg."""
        x = f.checked
        out: Array = np.minimum(x - self._low, self._high - x)
        return out

    def _reference(self, jt: Array) -> None:
        """Keep a new reference at the pose of Jacobianᵀ ``jt`` (6, 6): one SVD."""
        sv = np.linalg.svd(jt, compute_uv=False)
        c = self.platform.max_condition
        reach = (c * float(sv[-1]) - float(sv[0])) / (1.0 + c) - DECISION_GUARD
        radius2 = reach * reach if reach > 0.0 else -1.0
        if len(self._refs) < REFERENCES_KEPT:
            self._refs = np.concatenate([self._refs, jt[None]])
            self._radius2 = np.append(self._radius2, radius2)
        else:  # the oldest goes
            slot = self.svds % REFERENCES_KEPT
            self._refs[slot] = jt
            self._radius2[slot] = radius2
        self.svds += 1

    def _clears(self, jt: Array) -> BoolArray:
        """(N,) whether Weyl's bound around some kept reference keeps each pose's
        condition number within the limit."""
        diff = jt[:, None] - self._refs[None]
        d2 = np.einsum("nkij,nkij->nk", diff, diff)
        out: BoolArray = (d2 <= self._radius2).any(axis=1)
        return out

    def _decide(self, q: Array, f: LegFrames, margin: Array) -> BoolArray:
        """(N,) the decision for every pose, given its smallest stroke or cone ``margin``."""
        good = margin > DECISION_GUARD
        rows = np.flatnonzero(good)
        if rows.size:
            jt = f.jac_t[rows]
            clear = self._clears(jt)
            if not clear.all():
                rest = np.flatnonzero(~clear)
                self._reference(jt[rest[len(rest) // 2]])
                clear[rest] = self._clears(jt[rest])
            good[rows] = clear
        unsure = np.flatnonzero(~good & (margin >= -DECISION_GUARD))
        if unsure.size:
            self.fallbacks += int(unsure.size)
            good[unsure] = evaluate(self.platform, q[unsure]).ok
        return good

    def ok(self, poses: object, frames: LegFrames | None = None) -> BoolArray:
        """(N,) exactly ``evaluate(platform, poses).ok``; ``frames`` if already made for ``poses``."""
        q = as_poses(poses)
        f = leg_frames(self.platform, q) if frames is None else frames
        margin = self._margins(f).min(axis=(1, 2))
        if float(margin.min()) > DECISION_GUARD:
            clear = self._clears(f.jac_t)
            if bool(clear.all()):
                return clear
        return self._decide(q, f, margin)

    def all_ok(self, poses: object, frames: LegFrames | None = None) -> bool:
        """``bool(evaluate(platform, poses).ok.all())``, stopping at the first sure violation."""
        q = as_poses(poses)
        f = leg_frames(self.platform, q) if frames is None else frames
        margins = self._margins(f)
        low = float(margins.min())
        if low < -DECISION_GUARD:
            return False
        # The usual case: every pose clear by a margin and by the kept reference.
        if low > DECISION_GUARD and bool(self._clears(f.jac_t).all()):
            return True
        return bool(self._decide(q, f, margins.min(axis=(1, 2))).all())


def reachable(platform: Platform, poses: object) -> BoolArray:
    """(N,) bools, exactly ``evaluate(platform, poses).ok`` (see :class:`Reachability`)."""
    return Reachability(platform).ok(poses)
