"""How still the host holds: a process that sleeps 1 ms at a time and records when it woke late.

    python -m hil.reliability.hostprobe OUT_JSON [--rt-priority N] [--threshold-ms 5]

Runs until SIGTERM/SIGINT, then writes every wake-up later than the threshold
(CLOCK_MONOTONIC start and length), the largest, and the CPU time the
hypervisor took from this machine meanwhile (``steal`` in /proc/stat). A soak
runs it beside each wall-clock part: when the master stops on a late TPDO, a
stall seen here at the same moment, by a process that shares nothing with the
chain but the host, says the host held everything, not that the chain was slow.
"""

from __future__ import annotations

import argparse
import json
import signal
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

_SLEEP_S = 0.001
MAX_STALLS = 10_000


def steal_s() -> float | None:
    """All CPUs' steal time so far (s), or None where /proc/stat has none."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
    except OSError:
        return None
    if fields[0] != "cpu" or len(fields) < 9:
        return None
    return int(fields[8]) / 100.0  # USER_HZ is 100 on Linux


def stalls_near(report: dict[str, Any], t_monotonic: float, window_s: float = 1.0) -> list[list[float]]:
    """The stalls of a probe report that began within ``window_s`` of ``t_monotonic``."""
    return [s for s in report.get("stalls", []) if abs(s[0] - t_monotonic) <= window_s]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.reliability.hostprobe")
    p.add_argument("out")
    p.add_argument("--rt-priority", type=int, default=0)
    p.add_argument("--threshold-ms", type=float, default=5.0)
    args = p.parse_args(argv)
    from hil import realtime

    rt = realtime.enter(args.rt_priority)
    stop = [False]

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    threshold = args.threshold_ms / 1000.0
    stalls: list[list[float]] = []
    worst = 0.0
    wakes = 0
    steal0 = steal_s()
    t0 = last = time.monotonic()
    while not stop[0]:
        time.sleep(_SLEEP_S)
        now = time.monotonic()
        late = now - last - _SLEEP_S
        wakes += 1
        worst = max(worst, late)
        if late > threshold and len(stalls) < MAX_STALLS:
            stalls.append([last, late])
        last = now
    steal1 = steal_s()
    report = {
        "realtime": rt,
        "duration_s": last - t0,
        "wakes": wakes,
        "threshold_ms": args.threshold_ms,
        "stalls": stalls,
        "stalls_over_threshold": len(stalls),
        "worst_ms": 1000.0 * worst,
        "steal_s": None if steal0 is None or steal1 is None else steal1 - steal0,
    }
    Path(args.out).write_text(json.dumps(report) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
