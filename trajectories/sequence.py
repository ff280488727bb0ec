"""User sequences from TOML: a list of segments, each a pose and a duration or "fastest".

Format (docs/planner.md)::

    name = "demo"          # optional, default: the file name
    degrees = true         # angles in degrees; default false (radians)

    [[segment]]
    pose = [0.0, 0.0, 0.1, 0.0, 0.0, 30.0]   # x, y, z (m, from home), roll, pitch, yaw
    duration_s = 4.0                          # or: fastest = true
    label = "yaw 30"                          # optional

    [[segment]]
    rotation = [0.0, 20.0, 0.0]               # roll, pitch, yaw at the neutral translation
    fastest = true

Every error names the file, the segment number (from 1) and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.errors import InputError
from trajectories.planner import MAX_SEGMENT_DURATION_S, SegmentSpec

TOP_KEYS = ("name", "degrees", "segment")
SEGMENT_KEYS = ("pose", "rotation", "duration_s", "fastest", "label")
# A 3-DOF sequence's translation must be the neutral one; float noise is not a translation.
TRANSLATION_TOLERANCE_M = 1e-9


@dataclass(frozen=True)
class SequenceFile:
    name: str
    segments: tuple[SegmentSpec, ...]


def _numbers(value: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(f"{where}: must be a list of {n} numbers, got {value!r}")
    out = []
    for i, v in enumerate(value, start=1):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise InputError(f"{where}: value {i} = {v!r} is not a number")
        if not math.isfinite(v):
            raise InputError(f"{where}: value {i} = {v!r} must be finite")
        out.append(float(v))
    return tuple(out)


def _segment(
    raw: Any, k: int, file: str, degrees: bool, neutral: tuple[float, ...], dof: int
) -> SegmentSpec:
    where = f"{file}: segment {k}"
    if not isinstance(raw, dict):
        raise InputError(f"{where}: must be a table ([[segment]])")
    unknown = sorted(set(raw) - set(SEGMENT_KEYS))
    if unknown:
        raise InputError(
            f"{where}: unknown key {unknown[0]!r}; allowed keys: {', '.join(SEGMENT_KEYS)}"
        )
    if ("pose" in raw) == ("rotation" in raw):
        raise InputError(f"{where}: give exactly one of 'pose' (6 values) or 'rotation' (3)")
    scale = math.pi / 180.0 if degrees else 1.0
    if "pose" in raw:
        values = _numbers(raw["pose"], 6, f"{where}: key 'pose'")
        translation = values[:3]
        if dof == 3 and any(
            abs(a - b) > TRANSLATION_TOLERANCE_M for a, b in zip(translation, neutral, strict=True)
        ):
            raise InputError(
                f"{where}: key 'pose' translates to {list(translation)} m; with --dof 3 the "
                f"translation is locked at the neutral {list(neutral)} (use 'rotation')"
            )
        rotation = values[3:]
    else:
        translation = neutral
        rotation = _numbers(raw["rotation"], 3, f"{where}: key 'rotation'")
    fastest = raw.get("fastest", False)
    if not isinstance(fastest, bool):
        raise InputError(f"{where}: key 'fastest' = {fastest!r}: must be true or false")
    has_duration = "duration_s" in raw
    if has_duration == fastest:
        raise InputError(f"{where}: give exactly one of 'duration_s' or 'fastest = true'")
    duration: float | None = None
    if has_duration:
        d = raw["duration_s"]
        if (isinstance(d, bool) or not isinstance(d, int | float) or not math.isfinite(d)
                or not 0 < d <= MAX_SEGMENT_DURATION_S):
            raise InputError(f"{where}: key 'duration_s' = {d!r}: must be a number of seconds in "
                             f"(0, {MAX_SEGMENT_DURATION_S:g}]")
        duration = float(d)
    label = raw.get("label", f"segment {k}")
    if not isinstance(label, str):
        raise InputError(f"{where}: key 'label' = {label!r}: must be a string")
    pose = tuple(translation) + tuple(r * scale for r in rotation)
    return SegmentSpec(pose, duration, label)


def parse_sequence(
    text: str, file: str, *, neutral_translation: tuple[float, ...], dof: int = 6
) -> SequenceFile:
    if dof not in (3, 6):
        raise InputError(f"dof {dof!r}: must be 3 (rotations only) or 6")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message carries "(at line L, column C)".
        raise InputError(f"{file}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise InputError(f"{file}: unknown key {unknown[0]!r}; allowed: {', '.join(TOP_KEYS)}")
    degrees = data.get("degrees", False)
    if not isinstance(degrees, bool):
        raise InputError(f"{file}: key 'degrees' = {degrees!r}: must be true or false")
    name = data.get("name", Path(file).stem)
    if not isinstance(name, str) or not name:
        raise InputError(f"{file}: key 'name' = {name!r}: must be a non-empty string")
    raw_segments = data.get("segment")
    if not isinstance(raw_segments, list) or not raw_segments:
        raise InputError(f"{file}: needs at least one [[segment]] table")
    specs = tuple(
        _segment(raw, k, file, degrees, neutral_translation, dof)
        for k, raw in enumerate(raw_segments, start=1)
    )
    return SequenceFile(name, specs)


def load_sequence(path: str | Path, *, neutral_translation: tuple[float, ...], dof: int = 6) -> SequenceFile:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read sequence {p}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text file (sequence files are UTF-8 TOML)") from None
    return parse_sequence(text, str(p), neutral_translation=neutral_translation, dof=dof)
