"""Which stops of a wall-clock soak part the host caused, and how segments add up."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from lab.soak.wall import HOST_STALL_MS, combine, stopped_by_host
from tests.lab.records import records_of

TPDO = "node 1: fault 0x8250 (TPDO1 for SYNC 11601 late: sent after 16.0 ms (node(s) 1, 2, 3, 4, 5, 6))"


def seg(exit_code: int = 0, faults: list[str] | None = None, stalls: list[list[float]] | None = None,
        ticks: int = 100, **extra: Any) -> dict[str, Any]:
    r: dict[str, Any] = {
        "part": "wall-spiral", "exit_code": exit_code, "faults": faults or [],
        "fault_records": records_of(faults or []), "wall_s": ticks / 50 + 1,
        "ticks": ticks, "duration_s": ticks / 50, "overruns": 1, "skipped": 0, "limit_violations": 0,
        "guard_refusals": 0, "late_p99_ms": 0.1, "late_max_ms": 3.0, "max_err_mm": 1.0, "max_err_deg": 0.1,
        "rss_start_mb": 50.0, "rss_end_mb": 50.5,
        "wire": {"ok": True, "ticks": ticks, "matched": ticks, "lost": 0, "duplicated": 0, "wrong": 0,
                 "lost_frames": 0, "duplicated_frames": 0},
        "host": {"worst_ms": max([ms for _, ms in stalls or []] + [2.0]),
                 "stalls_over_threshold": len(stalls or []),
                 "threshold_ms": 5.0, "steal_s": 0.01, "longest_ms": [ms for _, ms in stalls or []],
                 "final_stalls_s_ms": stalls or []},
    }
    r.update(extra)
    return r


def test_a_tpdo_stop_in_a_host_stall_is_the_host() -> None:
    assert stopped_by_host(seg(1, [TPDO], [[1.2, 23.0], [8.0, 6.0]])) == 23.0


def test_other_endings_are_not_the_host() -> None:
    assert stopped_by_host(seg(0)) is None  # completed
    assert stopped_by_host(seg(1, [TPDO], [[1.0, HOST_STALL_MS - 1]])) is None  # no stall long enough
    assert stopped_by_host(seg(1, [TPDO])) is None  # nothing seen on the host
    guard = "guard at t=277.220 s: leg 3 stroke_min = -0.10 mm (limit 0.00 mm, over by 0.10 mm); nothing sent"
    assert stopped_by_host(seg(1, [guard], [[1.0, 30.0]])) is None  # another fault
    assert stopped_by_host(seg(1, [TPDO, guard], [[1.0, 30.0]])) is None
    assert stopped_by_host(seg(1, [TPDO], [[1.0, 30.0]], limit_violations=1)) is None


def test_segments_add_up_and_pass_only_if_every_stop_was_the_host() -> None:
    first = seg(1, [TPDO], [[1.0, 25.0]], ticks=5000)
    stop = {"after_s": 100.0, "fault": TPDO, "host_stall_ms": 25.0}
    good = combine("wall-spiral", [first, seg(0, ticks=10000)], [stop])
    assert good["exit_code"] == 0 and good["segments"] == 2
    assert good["ticks"] == 15000 and good["wire"]["matched"] == 15000 and good["wire"]["ok"]
    assert good["duration_s"] == 300.0 and good["faults"] == [TPDO]
    assert good["host"]["worst_ms"] == 25.0 and good["host_stops"] == [stop]
    # Per phase, the worst of all segments (not the last segment's alone).
    a = seg(1, [TPDO], [[1.0, 25.0]], max_err_by_phase={"ramp-in": {"mm": 0.2, "deg": 0.01},
                                                         "run": {"mm": 0.5, "deg": 0.02}})
    b = seg(0, max_err_by_phase={"ramp-in": {"mm": 0.1, "deg": 0.03}, "run": {"mm": 0.4, "deg": 0.04}})
    assert combine("wall-spiral", [a, b], [stop])["max_err_by_phase"] == {
        "ramp-in": {"mm": 0.2, "deg": 0.03}, "run": {"mm": 0.5, "deg": 0.04}}
    # The twin's peak force and steps at the limit over every segment's drives.
    twin_a = seg(1, [TPDO], [[1.0, 25.0]],
                 drives_report={"twin": {"peak_force_n": 240.0, "saturated_steps": 2}})
    twin_b = seg(0, drives_report={"twin": {"peak_force_n": 150.0, "saturated_steps": 1}})
    twin = combine("wall-spiral", [twin_a, twin_b], [stop])["drives_report"]["twin"]
    assert twin == {"peak_force_n": 240.0, "saturated_steps": 3}
    bad = combine("wall-spiral", [first, seg(1, ["node 3: fault 0x8611 (following error)"])], [stop])
    assert bad["exit_code"] == 1
    lost = dict(seg(0), wire={**seg(0)["wire"], "ok": False, "lost": 1})
    assert combine("wall-spiral", [first, lost], [stop])["wire"]["ok"] is False


def _catches(pid: int, sig: int) -> bool:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    return False


def test_host_probe_reports_its_wakes(tmp_path: Path) -> None:
    out = tmp_path / "probe.json"
    proc = subprocess.Popen([sys.executable, "-m", "lab.hostprobe", str(out)])
    # A busy host can take more than a second to start it: SIGTERM only once the probe
    # catches it (its bit in /proc's SigCgt), else it would die of it, exit -15.
    end = time.monotonic() + 60.0
    while not _catches(proc.pid, signal.SIGTERM) and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    rep = json.loads(out.read_text())
    assert rep["wakes"] > 100 and rep["duration_s"] > 0.5 and rep["realtime"] == {"policy": "normal"}
    assert rep["stalls_over_threshold"] == len(rep["stalls"])
    assert all(d > rep["threshold_ms"] / 1000 for _, d in rep["stalls"])
