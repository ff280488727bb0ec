"""Fault records for synthetic summaries, as the run loop makes them from its faults."""

from __future__ import annotations

from typing import Any


def records_of(texts: list[str]) -> list[dict[str, Any]]:
    """A drive's record for each "node N: fault 0xCCCC (...)" text, a stall's for any other."""
    out: list[dict[str, Any]] = []
    for f in texts:
        if f.startswith("node ") and "fault 0x" in f:
            out.append({"kind": "drive", "node": int(f.split(":")[0].split()[1]),
                        "code": int(f.split("fault ")[1][:6], 16), "text": f})
        else:
            out.append({"kind": "stall", "node": None, "code": None, "text": f})
    return out
