"""Worst-case stack depth of the drive core on the Cortex-M4 build.

Reads what GCC wrote beside the objects of ``make target-build`` (``-fstack-usage``:
``*.su``, each function's frame; ``-fcallgraph-info=su``: ``*.ci``, its calls) and the
linked image's disassembly (``arm-none-eabi-objdump -d``), which adds what the compiler's
call graph cannot show: the frames and calls of library code it calls (libgcc's 64-bit
division, newlib's memcpy) and any call it emitted late. The depth of an entry point is
its frame plus the deepest of its callees', along every path; a cycle (recursion), an
indirect call (a function pointer), a frame of dynamic size, or a function with no known
frame is a problem, and no figure is given then.

Entry points are the core's three calls (``drive_init``, ``drive_rx``,
``drive_process``); the HAL they call is the test board's (``target/replay.c``), whose
frames are counted, and shown apart (a real board's HAL has frames of its own).

The disassembly's frame of each compiled function is checked against its ``.su`` figure
(it must not be smaller), which is what vouches for it on the library code.

Runs as a script too, with the standard library only: ``python3 target/stack.py
build/target [--budget BYTES] [--json FILE]``; exit 1 on a problem or over the budget.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ENTRIES = ("drive_init", "drive_rx", "drive_process")
HAL = ("hal_can_send", "hal_pwm_set_pulse_ns", "hal_position_read", "hal_fault_output")
INDIRECT = "__indirect_call"
IMAGE = "replay_m4.elf"

_NODE = re.compile(r'^node: \{ title: "([^"]*)" label: "([^"]*)"')
_EDGE = re.compile(r'^edge: \{ sourcename: "([^"]*)" targetname: "([^"]*)"')
_FRAME = re.compile(r"(\d+) bytes \(([^)]*)\)")
_SU = re.compile(r"^(.*):\d+:\d+:(\S+)\t(\d+)\t(\S+)$")
_FUNC = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_INSN = re.compile(r"^\s*([0-9a-f]+):\s+(\S+)\s*(.*)$")
_TARGET = re.compile(r"^[0-9a-f]+ <([^>+]+)>")
_BRANCH = re.compile(r"^b(eq|ne|cs|cc|hs|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al)?(\.w|\.n)?$")
_REGLIST = re.compile(r"\{([^}]*)\}")
_SUB_SP = re.compile(r"^sp, (?:sp, )?#(\d+)")
_PREDEC_SP = re.compile(r"\[sp, #-(\d+)\]!")


@dataclass
class Function:
    """One function: its frame in bytes, where that figure comes from, and its calls."""

    key: str  # the call graph's title: "file:name" for a static function, else the name
    name: str
    file: str
    frame: int | None
    origin: str  # "su" (GCC's -fstack-usage), "disassembly" (library code), "unknown"
    qualifier: str = "static"
    calls: set[str] = field(default_factory=set)
    indirect: bool = False


@dataclass
class Report:
    depth: dict[str, int]  # entry -> worst-case bytes, HAL frames included
    path: dict[str, list[str]]
    core_depth: dict[str, int]  # the same with the HAL's frames (and below) not counted
    problems: list[str]
    functions: dict[str, Function]
    checked: int  # compiled functions whose disassembly frame matched (or exceeded) the .su
    library: list[str]  # reached functions whose frame comes from the disassembly

    @property
    def worst(self) -> int:
        return max(self.depth.values()) if self.depth else 0

    @property
    def worst_entry(self) -> str:
        return max(self.depth, key=lambda k: self.depth[k]) if self.depth else ""

    def as_dict(self) -> dict[str, Any]:
        return {"worst_bytes": self.worst, "worst_entry": self.worst_entry,
                "depth_bytes": self.depth, "core_only_bytes": self.core_depth,
                "path": {k: " > ".join(v) for k, v in self.path.items()},
                "problems": self.problems, "functions_checked_against_disassembly": self.checked,
                "library_functions": sorted(self.library)}


def _plain(key: str) -> str:
    return key.rsplit(":", 1)[-1]


def _regs(text: str) -> int:
    """Registers in an ARM register list such as ``{r4, r5, r6, lr}`` or ``{d8-d9}``."""
    m = _REGLIST.search(text)
    if not m:
        return 0
    n = 0
    for part in m.group(1).split(","):
        part = part.strip()
        if "-" in part:
            lo, hi = part.split("-")
            n += int(hi.strip()[1:]) - int(lo.strip()[1:]) + 1
        elif part:
            n += 1
    return n


def read_callgraph(obj_dir: Path) -> tuple[dict[str, Function], list[str]]:
    """Functions and calls from every ``*.ci`` (frames checked against ``*.su``)."""
    funcs: dict[str, Function] = {}
    problems: list[str] = []
    su: dict[tuple[str, str], tuple[int, str]] = {}
    for path in sorted(obj_dir.glob("*.su")):
        for line in path.read_text().splitlines():
            m = _SU.match(line)
            if m:
                su[(m.group(1), m.group(2))] = (int(m.group(3)), m.group(4))
    edges: list[tuple[str, str]] = []
    for path in sorted(obj_dir.glob("*.ci")):
        for line in path.read_text().splitlines():
            if m := _NODE.match(line):
                title, label = m.group(1), m.group(2).split("\\n")
                frame = _FRAME.search(label[-1])
                if frame is None:
                    continue  # a declaration: defined elsewhere (or a library function)
                where = label[1].split(":")[0] if len(label) > 1 else ""
                # The title's name is the symbol's (a clone's label drops the ".0" of it).
                f = Function(title, _plain(title), where, int(frame.group(1)), "su", frame.group(2))
                recorded = su.get((where, label[0]))  # the .su uses the label's name
                if recorded is not None and recorded != (f.frame, f.qualifier):
                    problems.append(f"{title}: .ci says {f.frame} B ({f.qualifier}), .su {recorded}")
                funcs[title] = f
            elif m := _EDGE.match(line):
                edges.append((m.group(1), m.group(2)))
    for src, dst in edges:
        caller = funcs.get(src)
        if caller is None:
            continue
        if dst == INDIRECT:
            caller.indirect = True
        else:
            caller.calls.add(dst)
    return funcs, problems


Insn = tuple[int, str, str]  # address, mnemonic, operands


def _disassembly(elf: Path, objdump: str) -> dict[str, list[Insn]]:
    out = subprocess.run([objdump, "-d", "--no-show-raw-insn", str(elf)], check=True,
                         capture_output=True, text=True).stdout
    bodies: dict[str, list[Insn]] = {}
    current: list[Insn] | None = None
    for line in out.splitlines():
        if m := _FUNC.match(line):
            # A static name defined twice: both bodies under one name, a conservative union.
            current = bodies.setdefault(m.group(2), [])
        elif current is not None and (m := _INSN.match(line)):
            current.append((int(m.group(1), 16), m.group(2), m.group(3)))
    return bodies


def _jump_table(body: list[Insn], i: int) -> bool:
    """``ldr pc, [ip, rN, lsl #2]`` followed by its table: a switch, if every entry of the
    table lands in this same function."""
    lo, hi = body[0][0], body[-1][0]
    entries = []
    for _, op, args in body[i + 1:]:
        if op != ".word":
            break
        entries.append(int(args.split()[0], 16) & ~1)
    return bool(entries) and all(lo <= a <= hi for a in entries)


def frame_and_calls(name: str, body: list[Insn]) -> tuple[int, set[str], bool]:
    """Bytes the body can push or allocate (their sum: an upper bound if paths differ), the
    functions it calls or tail-calls, and whether it makes an indirect call (a jump through
    a register that is not a return or a switch's table within the function)."""
    frame = 0
    calls: set[str] = set()
    indirect = False
    for i, (_, op, args) in enumerate(body):
        base = op.split(".")[0]
        if base in ("push", "vpush") or (base == "stmdb" and args.startswith("sp!")):
            frame += _regs(args) * (8 if "{d" in args else 4)
        elif (base in ("sub", "subw") and (m := _SUB_SP.match(args))) or (m := _PREDEC_SP.search(args)):
            frame += int(m.group(1))
        if base in ("bl", "blx") or _BRANCH.match(op):
            t = _TARGET.match(args)
            if t is not None and t.group(1) != name and (base == "bl" or "+" not in args.split("<")[1]):
                calls.add(t.group(1))
            elif t is None and base in ("blx", "bl"):
                indirect = True
        elif base == "bx" and args.strip() != "lr":
            indirect = True
        elif base in ("mov", "ldr") and args.startswith("pc,") and "[sp]" not in args:
            indirect |= not _jump_table(body, i)
    return frame, calls, indirect


def analyse(build_dir: Path, objdump: str | None = None) -> Report:
    obj_dir = build_dir / "obj"
    funcs, problems = read_callgraph(obj_dir)
    by_name: dict[str, list[str]] = {}
    for key, f in funcs.items():
        by_name.setdefault(f.name, []).append(key)
    tool = objdump or shutil.which("arm-none-eabi-objdump") or "arm-none-eabi-objdump"
    bodies = _disassembly(build_dir / IMAGE, tool)
    checked = 0
    library: list[str] = []

    def resolve(caller: str, callee: str) -> str:
        if callee in funcs:
            return callee
        keys = by_name.get(_plain(callee), [])
        if len(keys) == 1:
            return keys[0]
        caller_file = funcs[caller].file if caller in funcs else ""
        same_file = [k for k in keys if funcs[k].file == caller_file]
        if same_file:
            return same_file[0]
        globals_ = [k for k in keys if ":" not in k]
        if globals_:
            return globals_[0]
        if _plain(callee) not in funcs and _plain(callee) in bodies:
            return _plain(callee)  # library code: taken from the disassembly below
        return callee

    # The disassembly's calls of compiled code (e.g. a memcpy the back end emitted), and its
    # frames checked against the .su: it must never find less than the compiler says.
    for key, f in list(funcs.items()):
        body = bodies.get(f.name)
        if body is None or len(by_name[f.name]) > 1:
            continue  # inlined everywhere or dropped, or a static name in several files
        frame, calls, indirect = frame_and_calls(f.name, body)
        f.calls |= calls
        f.indirect |= indirect
        if f.frame is not None and frame < f.frame:
            problems.append(f"{key}: the disassembly finds {frame} B, the .su {f.frame} B")
        else:
            checked += 1

    memo: dict[str, tuple[int, int, list[str]]] = {}
    hal = set(HAL)

    def visit(key: str, on_path: list[str]) -> tuple[int, int, list[str]]:
        """(worst bytes, worst bytes without the HAL's frames, path) below and at ``key``."""
        if key in memo:
            return memo[key]
        if key in on_path:
            problems.append("recursion: " + " > ".join([*on_path[on_path.index(key):], key]))
            return 0, 0, [key]
        f = funcs.get(key)
        if f is None:
            body = bodies.get(key)
            if body is None:
                problems.append(f"{key}: no frame known (called from {on_path[-1] if on_path else '?'})")
                return 0, 0, [key]
            frame, calls, indirect = frame_and_calls(key, body)
            f = funcs[key] = Function(key, key, "", frame, "disassembly", "asm", calls, indirect)
            library.append(key)
        if f.indirect:
            problems.append(f"{key}: an indirect call (function pointer)")
        if f.qualifier != "static" and f.origin == "su":
            problems.append(f"{key}: frame of {f.qualifier} size")
        frame = f.frame or 0
        best, best_core, best_path = 0, 0, []
        for callee in sorted(f.calls):
            d, dc, p = visit(resolve(key, callee), [*on_path, key])
            if d > best:
                best, best_path = d, p
            best_core = max(best_core, dc)
        own_core = 0 if f.name in hal else frame
        core = 0 if f.name in hal else own_core + best_core
        result = (frame + best, core, [f.name, *best_path])
        memo[key] = result
        return result

    depth: dict[str, int] = {}
    core_depth: dict[str, int] = {}
    paths: dict[str, list[str]] = {}
    for entry in ENTRIES:
        if entry not in funcs:
            problems.append(f"{entry}: not in the call graph")
            continue
        d, dc, p = visit(entry, [])
        depth[entry], core_depth[entry], paths[entry] = d, dc, p
    for key, f in funcs.items():
        if f.indirect and f.origin == "su" and key.startswith("core/"):
            problems.append(f"{key}: an indirect call in the core")
    return Report(depth, paths, core_depth, sorted(set(problems)), funcs, checked, library)


def describe(r: Report, budget: int | None = None) -> str:
    lines = []
    for entry in ENTRIES:
        if entry in r.depth:
            lines.append(f"  {entry:<14} {r.depth[entry]:>4} B  (core alone {r.core_depth[entry]:>4} B)  "
                         + " > ".join(r.path[entry]))
    head = f"stack: worst case {r.worst} B ({r.worst_entry})"
    if budget is not None:
        head += f", budget {budget} B: " + ("within" if r.worst <= budget else "OVER")
    lines.insert(0, head)
    lines.append(f"  {len(r.functions)} functions: frames from -fstack-usage ({r.checked} checked against "
                 f"the disassembly), library code from the disassembly ({', '.join(sorted(r.library))})")
    lines.append("  no recursion, no indirect call, no dynamic frame" if not r.problems
                 else "  PROBLEMS:\n" + "\n".join(f"    {p}" for p in r.problems))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("build_dir", type=Path, help="the target build directory (build/target)")
    ap.add_argument("--budget", type=int, help="fail above this many bytes")
    ap.add_argument("--json", type=Path, help="write the report as JSON")
    ap.add_argument("--objdump", help="arm-none-eabi-objdump to use")
    a = ap.parse_args(argv)
    r = analyse(a.build_dir, a.objdump)
    print(describe(r, a.budget))
    if a.json is not None:
        a.json.write_text(json.dumps(r.as_dict(), indent=2) + "\n")
    return 1 if r.problems or (a.budget is not None and r.worst > a.budget) else 0


if __name__ == "__main__":
    sys.exit(main())
