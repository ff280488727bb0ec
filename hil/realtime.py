"""Real-time scheduling for a process on the wall clock: SCHED_FIFO and locked memory.

A 50 Hz loop with a 16 ms TPDO deadline shares the host with everything else on
it; under load the kernel may hold a normal process off for tens of milliseconds,
and the master then quick-stops, as it must. A hardware-in-the-loop process runs
at a real-time priority instead (as ros2_control's controller manager does). Set
before any thread starts: threads inherit the policy of the thread that made them.
"""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys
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
