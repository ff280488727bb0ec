"""What a test or the fault harness reads off a run's summary."""

from __future__ import annotations

from typing import Any

from hil.canmaster.cycle import CODE_PDO_TIMEOUT


def only_pdo_timeouts(records: list[dict[str, Any]]) -> bool:
    """Whether a run's ``fault_records`` are drives' PDO time-outs (0x8250) and nothing
    else: the fields, not the texts."""
    return bool(records) and all(r.get("kind") == "drive" and r.get("code") == CODE_PDO_TIMEOUT
                                 for r in records)


def fault_kinds(summary: dict[str, Any]) -> set[str]:
    """The kinds of the faults a run recorded (:class:`hil.errors.FaultRecord`)."""
    return {str(r.get("kind")) for r in summary.get("fault_records") or []}

# The master's own tick this late means the host held its whole process (drives included).
HOST_HELD_MS = 10.0


def host_held_ms(summary: dict[str, Any]) -> float | None:
    """How long (ms) a thread of the chain was held, if a wall-clock run with in-process
    drives stopped on TPDO time-outs (0x8250) alone with the master (its tick's start or
    its send) or the drives' own thread held that long; else None. The soak asks its host
    probe instead; here the threads' own lateness says it (one vCPU can be taken from
    the drives' thread while the master's runs on)."""
    if not only_pdo_timeouts(summary.get("fault_records") or []):
        return None
    backend = summary.get("backend_summary") or {}
    late = max(float(summary.get("late_max_ms") or 0.0),
               float(summary.get("sent_late_max_ms") or 0.0),
               float(backend.get("drive_tick_late_max_ms") or 0.0))
    return late if late >= HOST_HELD_MS else None
