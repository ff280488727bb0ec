"""Named trajectories (the paper's tests, the spiral) and user sequence files.

``build(name_or_path, config, platform)`` is what ``check`` and ``run`` call.
Every trajectory starts and ends at the neutral pose, at rest; "home" in the
paper's tests is that neutral pose (+100 mm), not the retracted end stop: going
down 100 mm in 1 s would need more than the actuators' top speed.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from hil.errors import InputError
from hil.geometry import Platform
from trajectories.planner import plan_sequence
from trajectories.sequence import SequenceFile, load_sequence, parse_sequence
from trajectories.shapes import SpiralParams
from trajectories.spiral import build_spiral
from trajectories.trajectory import PoseTrajectory

SEQUENCES = ("test1", "test1-fit", "test2")
SEQUENCE_DIR = Path(__file__).resolve().parent / "sequences"
NAMES: tuple[str, ...] = (*SEQUENCES, "spiral")


def _neutral_translation(platform: Platform) -> tuple[float, ...]:
    return tuple(float(x) for x in platform.neutral_pose[:3])


def shipped_sequence(name: str, platform: Platform, dof: int = 6) -> SequenceFile:
    # Beside this file, not importlib.resources: under an editable install a
    # tests/trajectories directory on sys.path can shadow the package's name.
    text = (SEQUENCE_DIR / f"{name}.toml").read_text(encoding="utf-8")
    return parse_sequence(
        text, f"{name}.toml", neutral_translation=_neutral_translation(platform), dof=dof
    )


def _is_path(name: str) -> bool:
    return name.endswith(".toml") or "/" in name or Path(name).is_file()


def build(
    name_or_path: str,
    config: Any,
    platform: Platform,
    *,
    dof: int = 6,
    rate_hz: float = 50.0,
    spiral: SpiralParams | None = None,
    slowdown: float = 1.0,
) -> PoseTrajectory:
    """``slowdown`` >= 1 stretches every timed segment (and the spiral) by that factor: with
    the limits scaled down for a first run, the same paths at a pace the limits allow."""
    if dof not in (3, 6):
        raise InputError(f"dof {dof!r}: must be 3 (rotations only) or 6")
    limits = config.planner
    start = platform.neutral_pose
    if name_or_path == "spiral":
        if dof == 3:
            raise InputError("spiral translates the platform; it cannot run with --dof 3")
        params = spiral or getattr(config, "spiral", None) or SpiralParams()
        if slowdown != 1.0:
            params = dataclasses.replace(params, duration_s=params.duration_s * slowdown)
        return build_spiral(params, limits, centre=start, rate_hz=rate_hz, platform=platform)
    if name_or_path in SEQUENCES:
        seq = shipped_sequence(name_or_path, platform, dof)
    elif _is_path(name_or_path):
        seq = load_sequence(
            name_or_path, neutral_translation=_neutral_translation(platform), dof=dof
        )
    else:
        raise InputError(
            f"unknown trajectory {name_or_path!r}; allowed: {', '.join(NAMES)} "
            "or a path to a sequence .toml file"
        )
    segments = seq.segments
    if slowdown != 1.0:
        segments = tuple(dataclasses.replace(g, duration_s=None if g.duration_s is None
                                             else g.duration_s * slowdown) for g in segments)
    return plan_sequence(seq.name, start, segments, limits, rate_hz=rate_hz, platform=platform)
