"""A pose trajectory in time: Ruckig pieces laid end to end, sampled anywhere.

Each piece is a Ruckig trajectory used over ``[start, start + length]``; a
planned move is one piece, a tracked path (the spiral) one piece per tick.
Every piece starts from the exact state its predecessor ends in, so position,
velocity and acceleration are continuous across pieces and segments.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import ruckig

Array = npt.NDArray[np.float64]
State = tuple[Array, Array, Array]


@dataclass(frozen=True)
class Segment:
    """One labelled part of a trajectory, for reports: ``[start_s, end_s]``."""

    start_s: float
    end_s: float
    label: str
    kind: str = "move"  # "move" (planned to a pose), "hold", "track" (followed path)
    requested_s: float | None = None  # the duration asked for, None for "fastest"
    straight: bool | None = None  # a straight line in pose space (moves from rest)

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True)
class Piece:
    start_s: float
    length_s: float
    traj: ruckig.Trajectory


def state_at(traj: ruckig.Trajectory, t: float) -> State:
    p, v, a = traj.at_time(t)
    return np.array(p), np.array(v), np.array(a)


class PoseTrajectory:
    """Poses in time; ``sample`` clamps t to ``[0, duration_s]``."""

    def __init__(
        self,
        name: str,
        pieces: Sequence[Piece],
        segments: Sequence[Segment],
        rate_hz: float,
    ) -> None:
        if not pieces:
            raise ValueError("a trajectory needs at least one piece")
        self.name = name
        self.rate_hz = rate_hz
        self._pieces = list(pieces)
        self._starts = [p.start_s for p in self._pieces]
        self.segments: tuple[Segment, ...] = tuple(segments)
        last = self._pieces[-1]
        self.duration_s: float = last.start_s + last.length_s

    @property
    def pieces(self) -> tuple[Piece, ...]:
        return tuple(self._pieces)

    def sample(self, t_s: float) -> State:
        t = min(max(float(t_s), 0.0), self.duration_s)
        i = max(bisect.bisect_right(self._starts, t) - 1, 0)
        piece = self._pieces[i]
        local = min(max(t - piece.start_s, 0.0), piece.length_s)
        return state_at(piece.traj, local)

    def sample_many(self, times: Iterable[float] | Array) -> State:
        ts = np.asarray(list(times) if not isinstance(times, np.ndarray) else times, dtype=float)
        n = ts.shape[0]
        pos = np.empty((n, 6))
        vel = np.empty((n, 6))
        acc = np.empty((n, 6))
        clamped = np.clip(ts, 0.0, self.duration_s)
        idx = np.maximum(np.searchsorted(self._starts, clamped, side="right") - 1, 0)
        for k in range(n):
            piece = self._pieces[int(idx[k])]
            local = min(max(float(clamped[k]) - piece.start_s, 0.0), piece.length_s)
            p, v, a = piece.traj.at_time(local)
            pos[k], vel[k], acc[k] = p, v, a
        return pos, vel, acc

    def tick_times(self, rate_hz: float | None = None) -> Array:
        """Every tick from 0 to the end, the end itself included."""
        rate = self.rate_hz if rate_hz is None else rate_hz
        n = int(np.floor(self.duration_s * rate + 1e-9))
        times = np.arange(n + 1) / rate
        if self.duration_s - times[-1] > 1e-9:
            times = np.append(times, self.duration_s)
        return times

    @property
    def start_state(self) -> State:
        return self.sample(0.0)

    @property
    def end_state(self) -> State:
        return self.sample(self.duration_s)

    def segment_at(self, t_s: float) -> Segment | None:
        for seg in self.segments:
            if seg.start_s <= t_s <= seg.end_s:
                return seg
        return None

    def __repr__(self) -> str:
        return (
            f"PoseTrajectory({self.name!r}, {self.duration_s:.3f} s, "
            f"{len(self.segments)} segments, {len(self._pieces)} pieces)"
        )


def concatenate(name: str, parts: Sequence[PoseTrajectory]) -> PoseTrajectory:
    """Lay trajectories end to end; each must start where the previous one ends."""
    pieces: list[Piece] = []
    segments: list[Segment] = []
    offset = 0.0
    for k, part in enumerate(parts):
        if k:
            prev = parts[k - 1].end_state
            here = part.start_state
            gap = max(float(np.max(np.abs(a - b))) for a, b in zip(prev, here, strict=True))
            if gap > 1e-9:
                raise ValueError(f"part {k + 1} does not start where part {k} ends (gap {gap:.3g})")
        for piece in part.pieces:
            pieces.append(Piece(piece.start_s + offset, piece.length_s, piece.traj))
        for seg in part.segments:
            segments.append(
                Segment(seg.start_s + offset, seg.end_s + offset, seg.label, seg.kind,
                        seg.requested_s, seg.straight)
            )
        offset += part.duration_s
    return PoseTrajectory(name, pieces, segments, parts[0].rate_hz)
