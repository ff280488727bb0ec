"""What went over the wire against what the run sent: lost, duplicated or wrong setpoints.

Pure: frames in (arbitration id, data), setpoints in (one tuple of six target
counts per tick, in leg order), a verdict out. A cycle is the RPDOs before a
SYNC; the run's ticks are found in the cycles by their first distinct
setpoint, so bring-up and shutdown cycles around them are not counted as
errors, only reported.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

SYNC_ID = 0x080
RPDO1_BASE = 0x200
_RPDO = struct.Struct("<Hi")


@dataclass
class WireCheck:
    ticks: int = 0  # setpoints the run sent
    cycles: int = 0  # SYNC cycles on the wire
    matched: int = 0
    lost: int = 0  # ticks whose cycle never appeared
    duplicated: int = 0  # cycles that repeat a tick
    wrong: int = 0  # cycles whose targets differ from the tick's
    lost_frames: int = 0  # an RPDO missing from a cycle
    duplicated_frames: int = 0  # a node's RPDO twice in one cycle
    extra_cycles_before: int = 0
    extra_cycles_after: int = 0
    first_problem: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return (self.lost == self.duplicated == self.wrong == 0
                and self.lost_frames == self.duplicated_frames == 0 and self.matched == self.ticks)


def cycles_from_frames(frames: Iterable[tuple[int, bytes]], nodes: Sequence[int],
                       check: WireCheck) -> list[tuple[int | None, ...]]:
    """Each SYNC cycle's target per node (None if its RPDO was missing)."""
    index = {RPDO1_BASE + n: i for i, n in enumerate(nodes)}
    out: list[tuple[int | None, ...]] = []
    current: list[int | None] = [None] * len(nodes)
    seen = [0] * len(nodes)
    for cob, data in frames:
        if cob == SYNC_ID:
            if any(seen):  # a SYNC with no RPDOs before it is not a setpoint cycle
                check.lost_frames += sum(1 for s in seen if s == 0)
                out.append(tuple(current))
            current = [None] * len(nodes)
            seen = [0] * len(nodes)
            continue
        i = index.get(cob)
        if i is None or len(data) < _RPDO.size:
            continue
        _, target = _RPDO.unpack_from(data)
        seen[i] += 1
        if seen[i] > 1:
            check.duplicated_frames += 1
        current[i] = target
    return out


def compare(frames: Iterable[tuple[int, bytes]], sent: Sequence[tuple[int, ...]],
            nodes: Sequence[int]) -> WireCheck:
    check = WireCheck(ticks=len(sent))
    cycles = cycles_from_frames(frames, nodes, check)
    check.cycles = len(cycles)
    if not sent:
        return check
    # Anchor on the first tick that differs from the first (the start pose is held
    # during bring-up too, so equal cycles there are ambiguous).
    j = next((k for k, s in enumerate(sent) if s != sent[0]), 0)
    start = next((c for c, cyc in enumerate(cycles) if cyc == sent[j]), None)
    if start is None:
        check.lost = len(sent)
        check.first_problem = f"tick {j}'s setpoint never appears on the wire"
        return check
    offset = start - j
    if offset < 0:
        check.notes.append(f"{-offset} early ticks precede the first logged cycle")
    c = offset
    for i, s in enumerate(sent):
        if 0 <= c < len(cycles) and cycles[c] == s:
            check.matched += 1
            c += 1
            continue
        if 0 <= c + 1 < len(cycles) and cycles[c + 1] == s:
            check.duplicated += 1
            check.first_problem = check.first_problem or f"an extra cycle before tick {i}"
            check.matched += 1
            c += 2
            continue
        if i + 1 < len(sent) and 0 <= c < len(cycles) and cycles[c] == sent[i + 1]:
            check.lost += 1
            check.first_problem = check.first_problem or f"tick {i}'s cycle is missing"
            continue
        if c >= len(cycles):
            check.lost += 1
            check.first_problem = check.first_problem or f"the wire ends before tick {i}"
            continue
        check.wrong += 1
        check.first_problem = check.first_problem or f"tick {i}: wire {cycles[c]} sent {s}"
        c += 1
    check.extra_cycles_before = max(0, offset)
    check.extra_cycles_after = max(0, len(cycles) - c)
    return check
