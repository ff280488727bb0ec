"""Reader and replayer for the shared frame vectors (``vectors/frames.txt``).

The C tests replay the same file (tests/test_vectors.c); the format is
described at the top of the file itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from firmware_proto.binding import DriveCore
from firmware_proto.frames import Frame

VECTORS_PATH = Path(__file__).resolve().parent / "vectors" / "frames.txt"


@dataclass
class Step:
    line: int
    op: str  # init, pos, rx, time, expect
    args: tuple[int, ...] = ()
    frame: Frame | None = None
    sent: list[Frame] = field(default_factory=list)  # the tx lines that follow


@dataclass
class Case:
    name: str
    steps: list[Step] = field(default_factory=list)


def _frame(words: list[str]) -> Frame:
    return Frame(int(words[0], 16), bytes(int(w, 16) for w in words[1:]))


def parse(text: str) -> list[Case]:
    cases: list[Case] = []
    for no, raw in enumerate(text.splitlines(), 1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        op, rest = words[0], words[1:]
        if op == "case":
            cases.append(Case(rest[0]))
            continue
        if not cases:
            raise ValueError(f"line {no}: {op} before any case")
        steps = cases[-1].steps
        if op == "tx":
            if not steps:
                raise ValueError(f"line {no}: tx before anything could send it")
            steps[-1].sent.append(_frame(rest))
        elif op == "rx":
            steps.append(Step(no, op, frame=_frame(rest)))
        elif op == "init":
            steps.append(Step(no, op, (int(rest[0]), int(rest[1], 16))))
        elif op in ("pos", "time"):
            steps.append(Step(no, op, (int(rest[0]),)))
        elif op == "expect":
            steps.append(Step(no, op, tuple(int(w, 16) for w in rest)))
        else:
            raise ValueError(f"line {no}: unknown command {op!r}")
    return cases


def load(path: Path = VECTORS_PATH) -> list[Case]:
    return parse(path.read_text())


def replay(case: Case) -> list[str]:
    """Run one case on a fresh core; the list of mismatches (empty = pass)."""
    problems: list[str] = []
    core: DriveCore | None = None
    for s in case.steps:
        if s.op == "init":
            core = DriveCore(s.args[0], s.args[1])
        elif core is None:
            problems.append(f"line {s.line}: {s.op} before init")
            break
        elif s.op == "pos":
            core.set_position_counts(s.args[0])
        elif s.op == "time":
            core.process(s.args[0])
        elif s.op == "rx" and s.frame is not None:
            core.rx(s.frame)
        elif s.op == "expect":
            got = core.read(s.args[0], s.args[1])
            if got != s.args[2]:
                problems.append(f"line {s.line}: 0x{s.args[0]:04X}:{s.args[1]} = 0x{got:X}, "
                                f"want 0x{s.args[2]:X}")
        sent = core.pop_tx() if core is not None else []
        if sent != s.sent:
            problems.append(f"line {s.line}: sent {[str(f) for f in sent]}, "
                            f"want {[str(f) for f in s.sent]}")
    return problems
