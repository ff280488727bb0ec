"""What a command reads and where it writes: the config (limits scaled), numbers and pose
CSVs parsed, output paths made and checked before anything runs."""

from __future__ import annotations

import argparse
import csv
import math
import os
from pathlib import Path

from hil.config import Config, load_config
from hil.errors import InputError
from hil.geometry import Platform


def config_and_platform(args: argparse.Namespace, euler: str | None = None) -> tuple[Config, Platform]:
    config = load_config(getattr(args, "config", None))
    if euler is not None:
        config = config.replace("geometry", euler=euler)
    scale = getattr(args, "limits_scale", None)
    if scale is not None:
        config = scaled_limits(config, scale)
    return config, Platform.from_config(config)


_SCALED_LIMITS = ("max_linear_velocity_m_s", "max_linear_acceleration_m_s2", "max_linear_jerk_m_s3",
                  "max_angular_velocity_rad_s", "max_angular_acceleration_rad_s2",
                  "max_angular_jerk_rad_s3", "max_leg_speed_m_s", "max_leg_acceleration_m_s2",
                  "max_leg_jerk_m_s3")


def scaled_limits(config: Config, scale: float) -> Config:
    """The planner's speed, acceleration and jerk limits times ``scale`` (0, 1]: a first run on
    new hardware moves slower and softer, with the same paths."""
    if not (math.isfinite(scale) and 0.0 < scale <= 1.0):
        raise InputError(f"--limits-scale {scale:g}: must be in (0, 1] (e.g. 0.25 for a first run)")
    if scale == 1.0:
        return config
    p = config.planner
    changes: dict[str, object] = {}
    for key in _SCALED_LIMITS:
        v = getattr(p, key)
        changes[key] = tuple(x * scale for x in v) if isinstance(v, tuple) else v * scale
    return config.replace("planner", **changes)


def _make_dir(path: Path) -> str | None:
    """Make ``path`` (and its parents); what is wrong with it, or None."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot create the directory: {exc.strerror or exc}"
    if not os.access(path, os.W_OK | os.X_OK):
        return "the directory is not writable"
    return None


def output_dir(value: str | os.PathLike[str], flag: str = "--out") -> Path:
    """Create the output directory now, before anything runs or moves: a run that can
    only find out at its end that its figures have nowhere to go has been run for nothing."""
    path = Path(value)
    problem = _make_dir(path)
    if problem:
        raise InputError(f"{flag} {path}: {problem}")
    return path


def output_file(value: str | os.PathLike[str], flag: str) -> Path:
    """A file to be written at the end, its directory made and checked now."""
    path = Path(value)
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a directory; give a file name")
    problem = _make_dir(path.parent)
    if problem:
        raise InputError(f"{flag} {path}: {problem} ({path.parent})")
    return path


def parse_numbers(text: str, count: int, what: str) -> list[float]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != count:
        raise InputError(f"{what}: expected {count} comma-separated numbers, got {len(parts)}")
    out = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise InputError(f"{what}: {p!r} is not a number") from None
        if not math.isfinite(v):
            raise InputError(f"{what}: {p!r} is not finite")
        out.append(v)
    return out


def read_pose_csv(path: str) -> list[list[float]]:
    """Rows of x,y,z,roll,pitch,yaw; a header row of names is allowed."""
    try:
        with Path(path).open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (expected CSV rows x,y,z,roll,pitch,yaw)") from None
    except csv.Error as exc:
        raise InputError(f"{path}: not CSV rows x,y,z,roll,pitch,yaw ({exc})") from None
    poses = []
    for n, row in enumerate(rows, start=1):
        if not row or row[0].strip().startswith("#"):
            continue
        if n == 1 and not _is_number(row[0]):
            continue
        poses.append(parse_numbers(",".join(row), 6, f"{path} line {n}"))
    if not poses:
        raise InputError(f"{path}: no poses (expected rows x,y,z,roll,pitch,yaw)")
    return poses


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
