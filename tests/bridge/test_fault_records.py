"""Faults as records (``summary["fault_records"]``): what reads a summary compares the
fields. Synthetic summaries; the run loop's own records are checked where its faults
are (tests/bridge/test_runloop.py, tests/can/test_can_faults.py)."""

from __future__ import annotations

from typing import Any

from hil.errors import DriveFault, FaultRecord
from hil.testing.runs import fault_kinds, host_held_ms, only_pdo_timeouts


def _summary(*records: FaultRecord, late_ms: float = 0.0) -> dict[str, Any]:
    return {"faults": [r.text for r in records], "fault_records": [r.to_json() for r in records],
            "late_max_ms": late_ms}


def _records(*records: FaultRecord) -> list[dict[str, Any]]:
    return [r.to_json() for r in records]


def test_a_drive_fault_records_its_node_and_code() -> None:
    rec = DriveFault(4, 0x8250, "TPDO1 missing 3 cycles in a row").record()
    assert rec == FaultRecord("drive", "node 4: fault 0x8250 (TPDO1 missing 3 cycles in a row)", 4, 0x8250)
    assert rec.to_json() == {"kind": "drive", "node": 4, "code": 0x8250, "text": rec.text, "link": None}


def test_pdo_time_outs_alone_are_told_by_their_fields_not_their_text() -> None:
    timeout = DriveFault(2, 0x8250, "TPDO1 missing").record()
    assert only_pdo_timeouts(_records(timeout, DriveFault(5, 0x8250, "RPDO time-out").record()))
    assert not only_pdo_timeouts(_records(timeout, DriveFault(3, 0x8611, "following error").record()))
    assert not only_pdo_timeouts(_records())
    # A text that merely names the code is not a drive's time-out.
    assert not only_pdo_timeouts(_records(FaultRecord("backend", "bring-up: 0x8250 seen at boot")))
    # Nor a summary with texts and no records (written before records existed).
    assert host_held_ms({"faults": [timeout.text], "late_max_ms": 25.0}) is None


def test_host_held_needs_the_time_outs_and_the_lateness() -> None:
    timeout = DriveFault(2, 0x8250, "TPDO1 missing").record()
    assert host_held_ms(_summary(timeout, late_ms=25.0)) == 25.0
    assert host_held_ms(_summary(timeout, late_ms=3.0)) is None
    assert host_held_ms(_summary(FaultRecord("stall", "scheduler stalled"), late_ms=25.0)) is None
    assert fault_kinds(_summary(timeout, FaultRecord("stall", "x"))) == {"drive", "stall"}
