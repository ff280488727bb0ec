"""Real-time behaviour of a process on the wall clock: SCHED_FIFO, locked memory, short GC pauses.

A 50 Hz loop with a 16 ms TPDO deadline shares the host with everything else on
it; under load the kernel may hold a normal process off for tens of milliseconds,
and the master then quick-stops, as it must. A hardware-in-the-loop process runs
at a real-time priority instead (as ros2_control's controller manager does). Set
before any thread starts: threads inherit the policy of the thread that made them.
"""

from __future__ import annotations

import ctypes
import gc
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from hil.errors import InputError

_MCL_CURRENT, _MCL_FUTURE = 1, 2


def priority_range() -> tuple[int, int]:
    return os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)


def enter(priority: int) -> dict[str, Any]:
    """SCHED_FIFO at ``priority`` for this process (0: leave it as it is), memory locked if allowed.

    Returns what was set, for the summary. Refused (nothing changed) when the
    priority is out of range or the process may not use real-time scheduling.
    """
    if priority == 0:
        return {"policy": "normal"}
    lo, hi = priority_range()
    if not lo <= priority <= hi:
        raise InputError(f"--rt-priority {priority}: must be 0 (off) or {lo}..{hi}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError as exc:
        raise InputError(f"--rt-priority {priority}: SCHED_FIFO not permitted here ({exc.strerror}); "
                         "needs root, CAP_SYS_NICE or an rtprio limit (ulimit -r)") from None
    # Paging in the middle of a cycle is a late cycle; where the memlock limit refuses,
    # the run goes on with the priority alone (and says so).
    libc = ctypes.CDLL(None, use_errno=True)
    locked = libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0
    return {"policy": "SCHED_FIFO", "priority": priority, "memory_locked": locked}


def problem() -> str | None:
    """Why SCHED_FIFO cannot be had here, or None (tried in a child: this process is unchanged)."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["?"])[-1]
        return f"SCHED_FIFO not permitted: {last}"
    return None


class GcPauses:
    """The longest garbage-collection pause per generation while it is installed (ms)."""

    def __init__(self) -> None:
        self.max_ms = [0.0, 0.0, 0.0]
        self.count = [0, 0, 0]
        self._t0 = 0.0

    def __call__(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        g = info.get("generation", 2)
        self.count[g] += 1
        self.max_ms[g] = max(self.max_ms[g], 1000.0 * (time.perf_counter() - self._t0))

    def as_dict(self) -> dict[str, Any]:
        return {"max_pause_ms": {f"gen{g}": round(v, 3) for g, v in enumerate(self.max_ms)},
                "collections": {f"gen{g}": n for g, n in enumerate(self.count)}}


@contextmanager
def frozen_heap() -> Iterator[GcPauses]:
    """While a loop runs, full collections walk only what it allocated since it began.

    A full (generation 2) collection walks every tracked object with the
    interpreter lock held: with numpy, canopen, ruckig and the twin loaded, 5 to
    9 ms on this machine idle (``stewart-hil bench --only gc``), more when it is
    busy; long enough for a late TPDO from drives in Python or a late tick in the
    master. ``gc.freeze`` moves what exists
    now out of the collector's sight; call it again once set-up is done to add
    what set-up made. Undone at the end, so a long-lived caller (a test process)
    collects it all again.
    """
    pauses = GcPauses()
    gc.collect()
    gc.freeze()
    gc.callbacks.append(pauses)
    try:
        yield pauses
    finally:
        gc.callbacks.remove(pauses)
        gc.unfreeze()
