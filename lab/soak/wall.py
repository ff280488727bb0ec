"""A wall-clock soak part that the host interrupted: the stop, its cause, and the rest of the time.

The master stops all six drives when a TPDO misses its deadline (16 ms at 50 Hz),
as it must. On a shared, virtualised, non-PREEMPT_RT host everything, even a
SCHED_FIFO process, is now and then held for longer than that (the host probe,
at a priority above the chain's, sees it). Such a stop is the chain working, not
failing, but it ends the run early. So a wall-clock part whose run ends in a
TPDO fault while the probe saw the host stall past the deadline in its last
seconds is run again for the time left, as a new segment, and the stop is listed
with its stall. Any other ending (another fault, a violation, a stop with no
stall behind it) ends the part as it is and fails the soak.
"""

from __future__ import annotations

from typing import Any

from hil.testing.runs import only_pdo_timeouts
from lab.soak.run import Part, run_part

# A stall at least this long in the master's last seconds explains a missed TPDO deadline.
HOST_STALL_MS = 10.0
MIN_SEGMENT_S = 20.0  # less time left than this is not worth another bring-up
MAX_SEGMENTS = 20


def stopped_by_host(r: dict[str, Any]) -> float | None:
    """The host stall (ms) behind a run's TPDO stop, or None if that is not how it ended."""
    if r.get("exit_code") != 1 or not only_pdo_timeouts(r.get("fault_records") or []):
        return None
    if r.get("limit_violations") != 0:
        return None
    stalls = [ms for _, ms in (r.get("host") or {}).get("final_stalls_s_ms", []) if ms >= HOST_STALL_MS]
    return max(stalls) if stalls else None


def run_wall_part(part: Part, timeout_s: float) -> dict[str, Any]:
    """Run ``part`` for its seconds, in segments if the host stopped it; one combined result."""
    segments = [run_part(part, timeout_s)]
    stops: list[dict[str, Any]] = []
    done_s = 0.0
    while len(segments) < MAX_SEGMENTS:
        r = segments[-1]
        stall = stopped_by_host(r)
        done_s += float(r.get("duration_s") or 0.0)
        left = (part.seconds or 0.0) - done_s
        if stall is None:
            break
        stops.append({"after_s": round(done_s, 2), "fault": r["faults"][0], "host_stall_ms": stall})
        if left < MIN_SEGMENT_S or part.remake is None:
            break
        segments.append(run_part(part.remake(left, len(segments) + 1), timeout_s))
    return combine(part.name, segments, stops)


def _sum(segments: list[dict[str, Any]], key: str) -> Any:
    vals = [s.get(key) for s in segments]
    return None if any(v is None for v in vals) else sum(vals)


def _max(segments: list[dict[str, Any]], key: str) -> Any:
    vals = [s[key] for s in segments if s.get(key) is not None]
    return max(vals) if vals else None


def _max_by_phase(segments: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for seg in segments:
        for phase, err in (seg.get("max_err_by_phase") or {}).items():
            m = out.setdefault(phase, {"mm": 0.0, "deg": 0.0})
            m["mm"], m["deg"] = max(m["mm"], err["mm"]), max(m["deg"], err["deg"])
    return out


def combine(name: str, segments: list[dict[str, Any]], stops: list[dict[str, Any]]) -> dict[str, Any]:
    last = segments[-1]
    ok_end = last.get("exit_code") == 0 or stopped_by_host(last) is not None
    earlier_ok = all(stopped_by_host(s) is not None for s in segments[:-1])
    out: dict[str, Any] = dict(last)
    out.update({
        "part": name,
        "exit_code": 0 if ok_end and earlier_ok else last.get("exit_code"),
        "segments": len(segments),
        "host_stops": stops,
        "wall_s": _sum(segments, "wall_s"),
        "ticks": _sum(segments, "ticks"),
        "duration_s": _sum(segments, "duration_s"),
        "overruns": _sum(segments, "overruns"),
        "skipped": _sum(segments, "skipped"),
        "limit_violations": _sum(segments, "limit_violations"),
        "guard_refusals": _sum(segments, "guard_refusals"),
        "late_p50_ms": _max(segments, "late_p50_ms"),
        "late_p99_ms": _max(segments, "late_p99_ms"),
        "late_max_ms": _max(segments, "late_max_ms"),
        "max_err_mm": _max(segments, "max_err_mm"),
        "max_err_deg": _max(segments, "max_err_deg"),
        "max_err_by_phase": _max_by_phase(segments),
        "faults": [f for s in segments for f in (s.get("faults") or [])],
        "rss_start_mb": segments[0].get("rss_start_mb"),
        "drives_rss_start_mb": segments[0].get("drives_rss_start_mb"),
        "each": segments,
    })
    if all("wire" in s for s in segments):
        wires = [s["wire"] for s in segments]
        out["wire"] = {k: sum(w[k] for w in wires) for k in ("ticks", "matched", "lost", "duplicated",
                                                             "wrong", "lost_frames", "duplicated_frames")}
        out["wire"]["ok"] = all(w["ok"] for w in wires)
    twins = [r["twin"] for r in (s.get("drives_report") for s in segments) if r and r.get("twin")]
    if twins and out.get("drives_report"):
        # Each segment's drives are a process of their own: the twin's worst of them all.
        out["drives_report"] = {**out["drives_report"], "twin": {
            **out["drives_report"].get("twin", {}),
            "peak_force_n": max(t["peak_force_n"] for t in twins),
            "saturated_steps": sum(t.get("saturated_steps") or 0 for t in twins)}}
    hosts = [s["host"] for s in segments if s.get("host")]
    if hosts:
        out["host"] = {
            "worst_ms": max(h["worst_ms"] for h in hosts),
            "stalls_over_threshold": sum(h["stalls_over_threshold"] for h in hosts),
            "threshold_ms": hosts[0]["threshold_ms"],
            "steal_s": _sum(hosts, "steal_s"),
            "longest_ms": sorted((ms for h in hosts for ms in h["longest_ms"]), reverse=True)[:5],
        }
    return out
