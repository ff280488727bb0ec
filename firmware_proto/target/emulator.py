"""Build the replay for the host and the Cortex-M4, run both, read what the board measured.

The Cortex-M4 image (``build/target/replay_m4.elf``: the core built as ``make cross``
builds it, with ``target/replay.c`` and ``target/board_m4.c``) runs on QEMU's
``netduinoplus2`` (an STM32F405 at 168 MHz) with ``-icount shift=ICOUNT_SHIFT``: each
instruction advances the virtual clock by 2^shift ns, so the SysTick the board reads
counts instructions (QEMU models no cycles: the figures are instructions, not time).
Files go through semihosting. The host build is the same replay with ASan and UBSan.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FW_DIR = Path(__file__).resolve().parent.parent
BUILD = FW_DIR / "build" / "target"
ELF = BUILD / "replay_m4.elf"
HOST = BUILD / "replay_host"
VECTORS = FW_DIR / "vectors" / "frames.txt"
QEMU = "qemu-system-arm"
MACHINE = "netduinoplus2"
ICOUNT_SHIFT = 6
CPU_HZ = 168_000_000  # the STM32F405/407's top core clock, and netduinoplus2's
CYCLE_BUDGET_US = 1000.0  # drive_process is called at ~1 kHz
TIMEOUT_S = 120.0


def tools_missing() -> str | None:
    """Why the emulated run cannot be made here, or None."""
    for tool, package in ((QEMU, "qemu-system-arm"), ("arm-none-eabi-gcc", "gcc-arm-none-eabi"),
                          ("make", "make"), ("cc", "gcc")):
        if shutil.which(tool) is None:
            return f"{tool} not installed (Debian: apt-get install {package}; make sysdeps)"
    return None


def build() -> None:
    """``make -C firmware_proto target-build`` (the image, the host replay, .su and .ci)."""
    p = subprocess.run(["make", "-s", "-C", str(FW_DIR), "target-build"], capture_output=True,
                       text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"make target-build failed:\n{p.stdout}\n{p.stderr}")


@dataclass
class Run:
    """One replay: its log (compared byte for byte), stat lines, exit status, messages."""

    where: str
    log: bytes
    stats: list[str]
    returncode: int
    messages: str


def _outputs(where: str, script: Path, workdir: Path) -> tuple[Path, Path]:
    workdir.mkdir(parents=True, exist_ok=True)
    return workdir / f"{script.stem}.{where}.log", workdir / f"{script.stem}.{where}.stat"


def _result(where: str, p: subprocess.CompletedProcess[str], log: Path, stat: Path) -> Run:
    return Run(where, log.read_bytes() if log.exists() else b"",
               stat.read_text().splitlines() if stat.exists() else [], p.returncode,
               (p.stdout + p.stderr).strip())


def qemu_command(script: Path, log: Path, stat: Path, elf: Path = ELF) -> list[str]:
    for p in (script, log, stat):
        if " " in str(p) or "," in str(p):
            raise ValueError(f"{p}: the semihosting command line takes no spaces or commas")
    return [QEMU, "-M", MACHINE, "-nographic", "-monitor", "none", "-serial", "none",
            "-icount", f"shift={ICOUNT_SHIFT}",
            "-semihosting-config", f"enable=on,target=native,arg=replay_m4,arg={script},arg={log},"
            f"arg={stat}", "-kernel", str(elf)]


def run_m4(script: Path, workdir: Path, elf: Path = ELF) -> Run:
    log, stat = _outputs("m4", script, workdir)
    p = subprocess.run(qemu_command(script.resolve(), log.resolve(), stat.resolve(), elf),
                       capture_output=True, text=True, timeout=TIMEOUT_S, stdin=subprocess.DEVNULL)
    return _result("m4", p, log, stat)


def run_host(script: Path, workdir: Path, exe: Path = HOST) -> Run:
    log, stat = _outputs("host", script, workdir)
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1")
    p = subprocess.run([str(exe), str(script), str(log), str(stat)], capture_output=True, text=True,
                       timeout=TIMEOUT_S, env=env)
    return _result("host", p, log, stat)


def first_difference(a: bytes, b: bytes) -> str | None:
    """None if identical, else where two logs first differ (line number and both lines)."""
    if a == b:
        return None
    la, lb = a.split(b"\n"), b.split(b"\n")
    for i, (x, y) in enumerate(zip(la, lb, strict=False), 1):
        if x != y:
            return f"line {i}: {x.decode(errors='replace')!r} vs {y.decode(errors='replace')!r}"
    shorter = min(len(la), len(lb))
    return f"line {shorter + 1}: one log ends after {shorter} lines, the other has {max(len(la), len(lb))}"


# -- the measurements ------------------------------------------------------------------------
def frame_kind(cob_id: int, node: int) -> str:
    if cob_id == 0x000:
        return "NMT"
    if cob_id == 0x080:
        return "SYNC"
    if cob_id == 0x200 + node:
        return "RPDO1"
    if cob_id == 0x600 + node:
        return "SDO request"
    if 0x701 <= cob_id <= 0x77F:
        return "heartbeat"
    return "not for this node"


@dataclass
class Stat:
    n: int = 0
    total: int = 0
    max: int = 0
    stack_max: int = 0

    def add(self, insns: int, stack: int) -> None:
        self.n += 1
        self.total += insns
        self.max = max(self.max, insns)
        self.stack_max = max(self.stack_max, stack)

    @property
    def mean(self) -> float:
        return self.total / self.n if self.n else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"calls": self.n, "mean": round(self.mean, 1), "max": self.max}


@dataclass
class Costs:
    """What the board measured over one script: instructions per call, by kind."""

    cal_insns: int
    cal_ticks: int
    empty_ticks: int
    init: Stat = field(default_factory=Stat)
    process: Stat = field(default_factory=Stat)
    frames: Stat = field(default_factory=Stat)
    by_kind: dict[str, Stat] = field(default_factory=dict)
    # A tick: the frames handled since the last drive_process, and that call; by the script's
    # phase ("# phase: NAME" comments; "" without them).
    ticks: dict[str, Stat] = field(default_factory=dict)

    def worst_tick(self, skip: Iterable[str] = ()) -> int:
        return max((s.max for p, s in self.ticks.items() if p not in set(skip)), default=0)

    @property
    def ticks_per_insn(self) -> float:
        return self.cal_ticks / self.cal_insns

    @property
    def stack_max(self) -> int:
        return max(self.init.stack_max, self.process.stack_max, self.frames.stack_max)


def image_size(elf: Path) -> tuple[int, int]:
    """Flash and static RAM of an image, as ``make cross`` counts them."""
    out = subprocess.run(["arm-none-eabi-size", "-A", str(elf)], check=True, capture_output=True,
                         text=True).stdout
    flash = ram = 0
    for line in out.splitlines():
        w = line.split()
        if len(w) >= 2 and w[1].isdigit():
            if w[0] in (".isr_vector", ".text", ".ARM.exidx", ".data"):
                flash += int(w[1])
            if w[0] in (".data", ".bss"):
                ram += int(w[1])
    return flash, ram


def us_at_cpu(insns: float) -> float:
    """The time ``insns`` instructions take at one per cycle at CPU_HZ (a lower bound: loads,
    branches and flash wait states take more cycles on the chip)."""
    return insns / (CPU_HZ / 1e6)


def command_phases(script: str) -> list[str]:
    """The phase of each measured command (init, rx, time) of a script, in order."""
    phase = ""
    out = []
    for line in script.splitlines():
        if line.startswith("# phase:"):
            phase = line.split(":", 1)[1].strip()
        words = line.split("#", 1)[0].split()
        if words and words[0] in ("init", "rx", "time"):
            out.append(phase)
    return out


def costs(stats: Iterable[str], phases: list[str] | None = None) -> Costs:
    """Parse the stat lines of a Cortex-M4 run (format in target/replay.h); ``phases``: the
    phase of each measured command (:func:`command_phases` of the script replayed)."""
    c: Costs | None = None
    node = 0
    pending = 0  # instructions of the frames since the last drive_process
    k = 0  # measured commands so far
    for line in stats:
        w = line.split()
        if not w:
            continue
        if w[0] == "cal":
            c = Costs(int(w[1]), int(w[2]), int(w[3]))
            continue
        if c is None or w[0] in ("c", "wrapped"):
            continue
        phase = phases[k] if phases is not None and k < len(phases) else ""
        k += 1
        if w[0] == "i":
            node = int(w[1])
            c.init.add(int(w[2]), int(w[3]))
            pending = 0
        elif w[0] == "p":
            insns = int(w[2])
            c.process.add(insns, int(w[3]))
            c.ticks.setdefault(phase, Stat()).add(pending + insns, 0)
            pending = 0
        elif w[0] == "r":
            insns, stack = int(w[3]), int(w[4])
            c.frames.add(insns, stack)
            c.by_kind.setdefault(frame_kind(int(w[1], 16), node), Stat()).add(insns, stack)
            pending += insns
    if c is None:
        raise ValueError("no calibration line: not the stat file of a Cortex-M4 run")
    if phases is not None and k != len(phases):
        raise ValueError(f"{k} measured calls for {len(phases)} commands of the script")
    return c
