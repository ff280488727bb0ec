"""``stewart-hil bench`` section "firmware": the drive core on the emulated Cortex-M4.

Builds the image, records the scripted CSP run from the master (:mod:`.cspscript`),
replays it and the shared vectors on QEMU and on the host, and reports what the board
measured: instructions per ``drive_process()`` call and per frame handled, the worst
1 ms tick once the drive runs (the frames since the last call plus the call), and the time they imply at
168 MHz at one instruction per cycle (a lower bound: QEMU counts instructions, not
cycles) beside the 1 ms cycle; the stack (worst case from the call graph, and the
deepest the run went) and the size probe's flash and RAM. Nothing here is a constant:
every figure comes from this run.
"""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path
from typing import Any

from firmware_proto.target import emulator, stack
from hil.config import Config
from hil.geometry import Platform
from hil.testing import cspscript


def _kinds(c: emulator.Costs) -> dict[str, Any]:
    return {k: {**s.as_dict(), "max_us": round(emulator.us_at_cpu(s.max), 2)}
            for k, s in sorted(c.by_kind.items())}


def run_bench(config: Config, platform: Platform) -> dict[str, Any]:
    del config, platform  # the firmware's own run: the master's default config, at 100 Hz
    missing = emulator.tools_missing()
    if missing is not None:
        return {"skipped": missing}
    emulator.build()
    subprocess.run(["make", "-s", "-C", str(emulator.FW_DIR), "cross"], check=True, capture_output=True)
    flash, ram = emulator.image_size(emulator.FW_DIR / "build" / "drive_m4.elf")
    with tempfile.TemporaryDirectory(prefix="fw-bench-") as tmp:
        work = Path(tmp)
        script = work / "csp_run.txt"
        rec = cspscript.record()
        script.write_text(rec.text())
        identical = {}
        runs = {}
        for name, path in (("vectors", emulator.VECTORS), ("csp_run", script)):
            m4, host = emulator.run_m4(path, work), emulator.run_host(path, work)
            if m4.returncode != 0 or host.returncode != 0:
                raise RuntimeError(f"{name}: replay failed: Cortex-M4 exit {m4.returncode} "
                                   f"({m4.messages[-300:]}), host exit {host.returncode}")
            identical[name] = emulator.first_difference(m4.log, host.log) is None
            runs[name] = m4
        c = emulator.costs(runs["csp_run"].stats, emulator.command_phases(script.read_text()))
    st = stack.analyse(emulator.BUILD)
    # The bring-up's SDO exchanges come with no time between them in lockstep: not a tick.
    worst = c.worst_tick(skip=("bring-up",))
    worst_us = emulator.us_at_cpu(worst)
    return {
        "emulator": f"QEMU {emulator.MACHINE} (Cortex-M4), -icount shift={emulator.ICOUNT_SHIFT}, "
                    f"{c.ticks_per_insn:.3f} SysTick ticks per instruction",
        "script": f"{cspscript.CASE}: {c.frames.n} frames, {c.process.n} drive_process calls, "
                  f"{sum(rec.syncs.values())} SYNCs ({rec.syncs.get('test2', 0)} of test2)",
        "logs_identical_host_vs_m4": identical,
        "drive_process_insns": c.process.as_dict(),
        "drive_process_us_at_168mhz": {"mean": round(emulator.us_at_cpu(c.process.mean), 2),
                                       "max": round(emulator.us_at_cpu(c.process.max), 2)},
        "frame_insns": c.frames.as_dict(),
        "frame_us_at_168mhz": {"mean": round(emulator.us_at_cpu(c.frames.mean), 2),
                               "max": round(emulator.us_at_cpu(c.frames.max), 2)},
        "frame_insns_by_kind": _kinds(c),
        "drive_init_insns": c.init.max,
        "worst_1ms_tick_insns": worst,
        "worst_1ms_tick_by_phase_insns": {p: s.max for p, s in c.ticks.items()},
        "worst_1ms_tick_us_at_168mhz": round(worst_us, 2),
        "cycle_budget_us": emulator.CYCLE_BUDGET_US,
        "worst_tick_share_of_budget_pct": round(100.0 * worst_us / emulator.CYCLE_BUDGET_US, 2),
        "stack_worst_case_bytes": st.worst if not st.problems else None,
        "stack_worst_case_path": " > ".join(st.path.get(st.worst_entry, [])),
        "stack_deepest_in_run_bytes": c.stack_max,
        "stack_problems": st.problems,
        "size_probe_flash_bytes": flash,
        "size_probe_ram_bytes": ram,
    }
