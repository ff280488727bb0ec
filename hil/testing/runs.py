"""What a test or the fault harness reads off a run's summary."""

from __future__ import annotations

from typing import Any

# The master's own tick this late means the host held its whole process (drives included).
HOST_HELD_MS = 10.0


def host_held_ms(summary: dict[str, Any]) -> float | None:
    """How long (ms) a thread of the chain was held, if a wall-clock run with in-process
    drives stopped on TPDO time-outs (0x8250) alone with the master (its tick's start or
    its send) or the drives' own thread held that long; else None. The soak asks its host
    probe instead; here the threads' own lateness says it (one vCPU can be taken from
    the drives' thread while the master's runs on)."""
    faults = summary.get("faults") or []
    if not faults or not all("0x8250" in f for f in faults):
        return None
    backend = summary.get("backend_summary") or {}
    late = max(float(summary.get("late_max_ms") or 0.0),
               float(summary.get("sent_late_max_ms") or 0.0),
               float(backend.get("drive_tick_late_max_ms") or 0.0))
    return late if late >= HOST_HELD_MS else None
