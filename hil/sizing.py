"""The paper's actuator sizing, recomputed, beside the Jacobian statics.

The paper sizes each actuator for 34 kg moved, a 63.94° leg angle, μ = 0.4,
19 mm/s and a 5 mm lead with a safety factor of 4. Its arithmetic slips are
shown, not copied: the torque T = F·p/2π for 60 N and 5 mm is 0.048 N·m (it
prints 0.024), the friction term it writes with cos 90° is zero, and its two
speeds (19 mm/s, and 0.19 m in 20 s) disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.geometry import Platform
from hil.kinematics import leg_vectors
from hil.platformconfig import PlatformSections
from hil.statics import MassModel, static_leg_forces

PAPER_MASS_KG = 34.0
PAPER_LEG_ANGLE_DEG = 63.94
PAPER_MU = 0.4
PAPER_SPEED_M_S = 0.019
PAPER_LEAD_M = 0.005
PAPER_SAFETY = 4.0
PAPER_FORCE_FOR_TORQUE_N = 60.0
PAPER_TORQUE_NM = 0.024  # what the paper prints for 60 N and 5 mm
PAPER_TOTAL_FORCE_N = 360.0  # the paper's "≈ 360 N"


@dataclass(frozen=True)
class Row:
    quantity: str
    paper: str
    here: str
    note: str


def _leg_elevation_deg(platform: Platform, pose: np.ndarray) -> float:
    v = leg_vectors(platform, pose)[0]
    return float(np.degrees(np.arcsin(v[:, 2] / np.linalg.norm(v, axis=1))).mean())


def sizing_rows(config: PlatformSections, platform: Platform) -> list[Row]:
    g = config.payload.gravity_m_s2
    w = PAPER_MASS_KG * g
    th = math.radians(PAPER_LEG_ANGLE_DEG)
    per_leg = w / (6 * math.sin(th))
    friction = PAPER_MU * w * math.cos(th)
    incline = w * math.sin(th) + friction
    torque = PAPER_FORCE_FOR_TORQUE_N * PAPER_LEAD_M / (2 * math.pi)
    rev_s = PAPER_SPEED_M_S / PAPER_LEAD_M
    home = np.zeros(6)
    neutral = platform.neutral_pose
    mass = MassModel.from_sections(
        config.payload.__class__(
            platform_mass_kg=PAPER_MASS_KG,
            payload_mass_kg=0.0,
            com_offset_m=(0.0, 0.0, 0.0),
            gravity_m_s2=g,
        ),
        config.actuator,
        config.geometry.platform_radius_m,
    )
    f_home = static_leg_forces(platform, mass, home)[0]
    f_neutral = static_leg_forces(platform, mass, neutral)[0]
    f_jac = float(f_home.max())
    t_jac = f_jac * PAPER_LEAD_M / (2 * math.pi)
    fmax = config.actuator.max_force_n
    return [
        Row("moved mass", f"{PAPER_MASS_KG:g} kg", f"{PAPER_MASS_KG:g} kg (W = {w:.1f} N)",
            "14 kg top + 20 kg payload"),
        Row("leg angle to the base", f"{PAPER_LEG_ANGLE_DEG:.2f}°",
            f"{_leg_elevation_deg(platform, home):.2f}° home, "
            f"{_leg_elevation_deg(platform, neutral):.2f}° neutral", "from this geometry"),
        Row("static load per leg W/(6·sinθ)", "—", f"{per_leg:.1f} N", "at the paper's angle"),
        Row("Jacobian statics per leg", "—",
            f"{f_home.max():.1f} N home, {f_neutral.max():.1f} N neutral",
            "virtual work, same 34 kg, leg masses from [actuator]"),
        Row("friction μ·F_N·cos 90° (as written)", "in ≈360 N", f"{0.0:.1f} N",
            "cos 90° = 0: the term vanishes"),
        Row("friction μ·W·cosθ", "—", f"{friction:.1f} N", "the term that makes ≈360 N work"),
        Row("inclined-plane force W·sinθ + μ·W·cosθ", f"≈{PAPER_TOTAL_FORCE_N:g} N",
            f"{incline:.1f} N", "a single-slope model, far above the per-leg load"),
        Row("screw torque T = F·p/2π (F = 60 N)", f"{PAPER_TORQUE_NM:.3f} N·m",
            f"{torque:.4f} N·m", "the paper's value is half the formula's"),
        Row(f"  × safety factor {PAPER_SAFETY:g}", f"{PAPER_TORQUE_NM * PAPER_SAFETY:.3f} N·m",
            f"{torque * PAPER_SAFETY:.3f} N·m", ""),
        Row("screw torque from Jacobian load", "—",
            f"{t_jac:.4f} N·m (×{PAPER_SAFETY:g}: {t_jac * PAPER_SAFETY:.3f})", "ideal screw"),
        Row("leg speed", "19 mm/s; 0.19 m in 20 s", f"{PAPER_SPEED_M_S * 1000:.1f} mm/s vs "
            f"{0.19 / 20 * 1000:.1f} mm/s", "the paper's two speeds disagree"),
        Row("motor speed at 19 mm/s", "—", f"{rev_s:.2f} rev/s = {rev_s * 60:.0f} rpm", "5 mm lead"),
        Row("actuator force limit", f"{fmax:g} N", f"{fmax / f_jac:.1f}× the static load",
            "margin at home"),
    ]


def paper_figures() -> dict[str, float]:
    """The recomputed figures, for tests and JSON."""
    w = PAPER_MASS_KG * 9.81
    th = math.radians(PAPER_LEG_ANGLE_DEG)
    return {
        "weight_n": w,
        "per_leg_static_n": w / (6 * math.sin(th)),
        "friction_as_written_n": PAPER_MU * w * math.cos(math.pi / 2),
        "friction_mu_w_cos_n": PAPER_MU * w * math.cos(th),
        "torque_60n_nm": PAPER_FORCE_FOR_TORQUE_N * PAPER_LEAD_M / (2 * math.pi),
    }
