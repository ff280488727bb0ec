"""The drive core on an emulated Cortex-M4 (QEMU netduinoplus2, an STM32F405) against the
host build: the shared vectors and the master's scripted CSP run replayed on both, the
logs (every command, every HAL call, every frame out) compared byte for byte; the
instructions per call the board measured; the worst-case stack against its budget;
cppcheck; the warning-clean builds. See firmware_proto/README.md, "On a Cortex-M4".
"""

from __future__ import annotations

import re
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from firmware_proto import vectors
from firmware_proto.target import emulator, stack
from hil.canmaster import objects as od
from hil.canmaster.bringup import leg_plan
from hil.canmaster.plan import Identity, Kind, configuration_steps
from hil.config import load_config
from hil.testing import cspscript

STACK_BUDGET_BYTES = 512  # the core's worst case, HAL included: a quarter of a 2 KB main stack
TICK_BUDGET_SHARE = 0.10  # the worst 1 ms tick at 168 MHz, one instruction per cycle
FW = emulator.FW_DIR
README = FW / "README.md"

MISSING = emulator.tools_missing()
needs_qemu = pytest.mark.skipif(MISSING is not None, reason=f"emulated Cortex-M4 not run: {MISSING}")
needs_arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                               reason="arm-none-eabi-gcc not installed (make sysdeps)")


@dataclass
class Pair:
    script: Path
    m4: emulator.Run
    host: emulator.Run


@pytest.fixture(scope="module")
def built() -> None:
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("make") is None:
        pytest.skip("arm-none-eabi-gcc not installed (make sysdeps)")
    emulator.build()


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("m4")


@pytest.fixture(scope="module")
def recording() -> cspscript.Recording:
    return cspscript.record()


@pytest.fixture(scope="module")
def csp_script(recording: cspscript.Recording, work: Path) -> Path:
    path = work / "csp_run.txt"
    path.write_text(recording.text())
    return path


def _pair(script: Path, work: Path) -> Pair:
    return Pair(script, emulator.run_m4(script, work), emulator.run_host(script, work))


@pytest.fixture(scope="module")
def vector_pair(built: None, work: Path) -> Iterator[Pair]:
    yield _pair(emulator.VECTORS, work)


@pytest.fixture(scope="module")
def csp_pair(built: None, work: Path, csp_script: Path) -> Iterator[Pair]:
    yield _pair(csp_script, work)


def _lines(log: bytes, op: str) -> list[str]:
    return [ln for ln in log.decode().splitlines() if ln.split(" ", 1)[0] == op]


def _script_lines(path: Path, op: str) -> list[str]:
    out = []
    for raw in path.read_text().splitlines():
        words = raw.split("#", 1)[0].split()
        if words and words[0] == op:
            out.append(" ".join([words[0], *(f"{int(w, 16):0{3 if i == 0 else 2}X}"
                                             for i, w in enumerate(words[1:]))]))
    return out


def _check_pair(p: Pair) -> None:
    assert p.host.returncode == 0, p.host.messages
    assert p.m4.returncode == 0, p.m4.messages
    assert emulator.first_difference(p.m4.log, p.host.log) is None, \
        emulator.first_difference(p.m4.log, p.host.log)
    last = p.m4.log.decode().rstrip("\n").rsplit("\n", 1)[-1]
    assert re.fullmatch(r"end cases \d+ checks \d+ failures 0", last), last
    # Every frame in and every frame out is in the log, as the script lists them.
    assert _lines(p.m4.log, "rx") == _script_lines(p.script, "rx")
    assert _lines(p.m4.log, "tx") == _script_lines(p.script, "tx")


# -- the same behaviour on the Cortex-M4 ----------------------------------------------------
@needs_qemu
def test_vectors_replay_identically_on_the_m4(vector_pair: Pair) -> None:
    _check_pair(vector_pair)
    assert len(_lines(vector_pair.m4.log, "tx")) >= 80


@needs_qemu
def test_csp_run_replays_identically_on_the_m4(csp_pair: Pair, recording: cspscript.Recording) -> None:
    _check_pair(csp_pair)
    log = csp_pair.m4.log.decode()
    assert log.count("\npwm ") >= 100 and "\nfault 1\n" in log and "\nread " in log  # the HAL calls
    # The Python binding of the host library agrees with it too.
    (case,) = vectors.load(csp_pair.script)
    assert vectors.replay(case) == []


@needs_qemu
def test_a_corrupted_expectation_fails_on_the_m4(vector_pair: Pair, work: Path) -> None:
    text = emulator.VECTORS.read_text()
    good = "tx 585 43 00 10 00 92 01 02 00"
    assert good in text
    bad = work / "corrupted.txt"
    bad.write_text(text.replace(good, "tx 585 43 00 10 00 92 01 02 01", 1))
    run = emulator.run_m4(bad, work)
    assert run.returncode == 1
    assert "FAIL line" in run.log.decode() and "failures 1" in run.log.decode()
    # The comparison is exact: one byte of the host's log changed is found, where it is.
    log = bytearray(vector_pair.host.log)
    at = log.index(b"tx 585 43 00 10 00 92 01 02 00") + len(b"tx 585 43 00 10 00 92 01 02 0")
    log[at] = ord("1")
    diff = emulator.first_difference(vector_pair.m4.log, bytes(log))
    assert diff is not None and "92 01 02 00" in diff and "92 01 02 01" in diff


# -- the scripted run is the master's --------------------------------------------------------
def _phased(path: Path) -> list[tuple[str, list[str]]]:
    phase, out = "", []
    for raw in path.read_text().splitlines():
        if raw.startswith("# phase:"):
            phase = raw.split(":", 1)[1].strip()
        words = raw.split("#", 1)[0].split()
        if words:
            out.append((phase, words))
    return out


def _data(words: list[str]) -> bytes:
    return bytes(int(w, 16) for w in words[2:])


def test_csp_script_is_the_masters_run(recording: cspscript.Recording, csp_script: Path) -> None:
    node = cspscript.NODE
    assert recording.syncs["test2"] == cspscript.CYCLES == 1000
    assert list(recording.syncs) == list(cspscript.PHASES)
    steps = _phased(csp_script)
    # Boot-up: the master's reset communication, answered by a boot-up message.
    i = steps.index(("bring-up", ["rx", "000", "82", f"{node:02X}"]))
    assert ("bring-up", ["tx", f"{0x700 + node:03X}", "00"]) in steps[i:i + 3]
    # The SDO configuration: every write of the master's plan, in its order, each answered.
    config = load_config().replace("scheduler", rate_hz=cspscript.RATE_HZ)
    plan = leg_plan(config, node - 1, 1.0 / cspscript.RATE_HZ)
    ident = Identity(0x00020192, od.OWN_VENDOR_ID, od.OWN_PRODUCT_CODE, 0x00010000, 0x53480000 + node)
    want = [(s.index, s.sub, s.value & ((1 << (8 * s.size)) - 1))
            for s in configuration_steps(plan, ident) if s.kind is Kind.WRITE and s.value is not None]
    downloads, answers = [], []
    for k, (_, w) in enumerate(steps):
        if w[0] == "rx" and int(w[1], 16) == 0x600 + node and int(w[2], 16) in (0x23, 0x27, 0x2B, 0x2F):
            d = _data(w)
            n = 4 - ((d[0] >> 2) & 3)
            downloads.append((d[1] | d[2] << 8, d[3], int.from_bytes(d[4:4 + n], "little")))
            answers.append(next(v for _, v in steps[k + 1:] if v[0] == "tx")[1:3])
    assert len(want) >= 25
    it = iter(downloads)
    assert all(any(d == s for d in it) for s in want), "the plan's writes are not in the script in order"
    assert all(a == [f"{0x580 + node:03X}", "60"] for a in answers)  # every download confirmed
    # test2: one TPDO per SYNC, every one in OPERATION ENABLED.
    tpdo = [(ph, int.from_bytes(_data(w)[:2], "little")) for ph, w in steps
            if w[0] == "tx" and int(w[1], 16) == 0x180 + node]
    run = [od.decode_statusword(sw) for ph, sw in tpdo if ph == "test2"]
    assert len(run) == 1000 and set(run) == {od.State402.OPERATION_ENABLED}
    # The fault (a jump: EMCY 0x8611, reason 1), its reset (EMCY 0x0000), the quick stop.
    emcy = [(ph, _data(w)) for ph, w in steps if w[0] == "tx" and int(w[1], 16) == 0x80 + node]
    assert [(ph, d[0] | d[1] << 8, d[3]) for ph, d in emcy] == [("fault", 0x8611, 1), ("fault-reset", 0, 0)]
    states = {ph: [od.decode_statusword(sw) for p, sw in tpdo if p == ph] for ph in cspscript.PHASES}
    assert od.State402.FAULT in states["fault"]
    assert states["fault-reset"][-1] is od.State402.OPERATION_ENABLED
    assert states["quick-stop"][-1] is od.State402.QUICK_STOP_ACTIVE
    assert states["disable"][-1] is od.State402.SWITCH_ON_DISABLED
    # The quick stop ramped: the position still moved after the quick stop came.
    pos = [int.from_bytes(_data(w)[2:6], "little", signed=True) for ph, w in steps
           if ph == "quick-stop" and w[0] == "tx" and int(w[1], 16) == 0x180 + node]
    assert pos[1] != pos[0] and pos[-1] == pos[-2]


# -- what it costs on the Cortex-M4 ---------------------------------------------------------
@needs_qemu
def test_instruction_counts(csp_pair: Pair) -> None:
    c = emulator.costs(csp_pair.m4.stats, emulator.command_phases(csp_pair.script.read_text()))
    # The board's own calibration agrees with -icount: 2^shift ns per instruction at 168 MHz.
    assert c.ticks_per_insn == pytest.approx(2**emulator.ICOUNT_SHIFT * emulator.CPU_HZ / 1e9, rel=1e-4)
    assert "wrapped 0" in csp_pair.m4.stats
    script = csp_pair.script.read_text()
    assert c.process.n == len(_script_lines(csp_pair.script, "time")) == script.count("\ntime ")
    assert c.frames.n == len(_script_lines(csp_pair.script, "rx"))
    assert {"SYNC", "RPDO1", "SDO request", "NMT", "heartbeat", "not for this node"} <= set(c.by_kind)
    assert 0 < c.process.mean <= c.process.max and c.by_kind["SYNC"].mean > 0
    worst = c.worst_tick(skip=("bring-up",))
    assert emulator.us_at_cpu(worst) < TICK_BUDGET_SHARE * emulator.CYCLE_BUDGET_US
    assert c.process.max < 2**24 / c.ticks_per_insn / 4  # far inside what SysTick can time


# -- the stack -------------------------------------------------------------------------------
@needs_arm
def test_stack_worst_case_within_budget(built: None) -> None:
    r = stack.analyse(emulator.BUILD)
    assert r.problems == []
    assert set(r.depth) == set(stack.ENTRIES)
    assert r.checked >= 60  # compiled functions whose disassembly matched the .su
    assert {"__aeabi_ldivmod", "__udivmoddi4"} <= set(r.library)  # the 64-bit division is counted
    assert 0 < r.worst <= STACK_BUDGET_BYTES
    stated = re.search(r"worst-case stack depth \*\*(\d+) B\*\*", README.read_text())
    assert stated is not None and int(stated.group(1)) == r.worst, "firmware_proto/README.md's figure"


@needs_qemu
def test_stack_the_run_used_is_within_the_worst_case(vector_pair: Pair, csp_pair: Pair) -> None:
    worst = stack.analyse(emulator.BUILD).worst
    for p in (vector_pair, csp_pair):
        used = emulator.costs(p.m4.stats).stack_max
        assert 0 < used <= worst


@needs_arm
def test_stack_analysis_refuses_recursion_and_function_pointers(tmp_path: Path) -> None:
    (tmp_path / "obj").mkdir()
    src = tmp_path / "bad.c"
    src.write_text("typedef void (*hook)(void);\nhook the_hook;\n"
                   "int drive_rx(int n) { return n > 0 ? 3 * drive_rx(n - 1) + n : 0; }\n"
                   "void drive_process(void) { the_hook(); }\n"
                   "int drive_init(void) { return drive_rx(4); }\n")
    obj = tmp_path / "obj" / "bad.o"
    flags = ["-mcpu=cortex-m4", "-mthumb", "-O0", "-fstack-usage", "-fcallgraph-info=su"]
    subprocess.run(["arm-none-eabi-gcc", *flags, "-c", str(src), "-o", str(obj)], check=True)
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-nostdlib", "-Wl,-e,drive_init",
                    str(obj), "-o", str(tmp_path / stack.IMAGE)], check=True)
    r = stack.analyse(tmp_path)
    assert any(p.startswith("recursion: drive_rx > drive_rx") for p in r.problems), r.problems
    assert any("drive_process: an indirect call" in p for p in r.problems), r.problems
    assert stack.main([str(tmp_path)]) == 1


@needs_arm
def test_core_has_no_floating_point(built: None) -> None:
    objdump = shutil.which("arm-none-eabi-objdump") or "arm-none-eabi-objdump"
    for obj in sorted((emulator.BUILD / "obj").glob("*.o")):
        if obj.stem in ("replay", "board_m4"):
            continue
        out = subprocess.run([objdump, "-d", "--no-show-raw-insn", str(obj)], check=True,
                             capture_output=True, text=True).stdout
        fpu = [ln for ln in out.splitlines() if re.match(r"^\s+[0-9a-f]+:\s+v[a-z]", ln)]
        assert fpu == [], f"{obj.name}: {fpu[:3]}"


# -- static analysis and warnings ---------------------------------------------------------------
@pytest.mark.skipif(shutil.which("cppcheck") is None, reason="cppcheck not installed (make sysdeps)")
def test_cppcheck_is_clean() -> None:
    p = subprocess.run(["make", "-s", "-C", str(FW), "cppcheck"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "clean" in p.stdout
    # No suppression without its reason on the same line.
    for src in sorted((FW / "core").rglob("*.[ch]")):
        for no, line in enumerate(src.read_text().splitlines(), 1):
            if "cppcheck-suppress" in line:
                assert re.search(r"cppcheck-suppress\s+\S+\s*;\s*\S", line), f"{src.name}:{no}"


@pytest.mark.parametrize(("compiler", "flags"), [
    ("cc", ["-O1"]), ("cc", ["-O2"]), ("cc", ["-O1", "-fsanitize=undefined"]),
    ("arm-none-eabi-gcc", ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-Os"]),
    ("arm-none-eabi-gcc", ["-mcpu=cortex-m4", "-mthumb", "-O2"]),
])
def test_core_builds_warning_clean(compiler: str, flags: list[str], tmp_path: Path) -> None:
    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} not installed (make sysdeps)")
    sources = sorted(str(p) for p in (FW / "core" / "src").glob("*.c"))
    p = subprocess.run([compiler, "-std=c99", "-Wall", "-Wextra", "-Werror", "-Wshadow", "-Wconversion",
                        *flags, "-I", str(FW / "core" / "include"), "-c", *sources],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
