"""How still the host holds: a process that sleeps 1 ms at a time and records when it woke late.

    python -m lab.hostprobe OUT_JSON [--rt-priority N] [--threshold-ms 5]

One process pinned to each CPU. Runs until SIGTERM/SIGINT, then writes every
wake-up later than the threshold (CLOCK_MONOTONIC start and length, any CPU),
the largest, and the CPU time the
hypervisor took from this machine meanwhile (``steal`` in /proc/stat). A soak
runs it beside each wall-clock part: when the master stops on a late TPDO, a
stall seen here at the same moment, by a process that shares nothing with the
chain but the host, says the host held everything, not that the chain was slow.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from hil import realtime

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


def _probe(threshold_s: float, stop: list[bool]) -> dict[str, Any]:
    stalls: list[list[float]] = []
    worst = 0.0
    wakes = 0
    t0 = last = time.monotonic()
    while not stop[0]:
        time.sleep(_SLEEP_S)
        now = time.monotonic()
        late = now - last - _SLEEP_S
        wakes += 1
        worst = max(worst, late)
        if late > threshold_s and len(stalls) < MAX_STALLS:
            stalls.append([last, late])
        last = now
    return {"duration_s": last - t0, "wakes": wakes, "stalls": stalls, "worst_ms": 1000.0 * worst}


def _merge(parts: list[dict[str, Any]]) -> dict[str, Any]:
    stalls = sorted(s for p in parts for s in p["stalls"])
    return {"duration_s": max(p["duration_s"] for p in parts), "wakes": sum(p["wakes"] for p in parts),
            "stalls": stalls, "worst_ms": max(p["worst_ms"] for p in parts),
            "per_cpu_worst_ms": {str(p["cpu"]): p["worst_ms"] for p in parts}}


class Probe:
    """The probe in child processes while a run goes on (``start``/``stop``, or ``with``);
    its report after. At SCHED_FIFO ``rt_priority`` where that is allowed (above what it
    watches, so that the chain cannot hold it off); 0: normal scheduling.
    """

    def __init__(self, out: Path, rt_priority: int = 60, threshold_ms: float = 5.0) -> None:
        self.out = out
        rt = ["--rt-priority", str(rt_priority)] if rt_priority and realtime.problem() is None else []
        self._argv = [sys.executable, "-m", "lab.hostprobe", str(out),
                      "--threshold-ms", str(threshold_ms), *rt]
        self._proc: subprocess.Popen[bytes] | None = None
        self.report: dict[str, Any] | None = None

    def start(self) -> Probe:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.out.unlink(missing_ok=True)
        self._proc = subprocess.Popen(self._argv)
        return self

    def stop(self) -> dict[str, Any] | None:
        assert self._proc is not None
        self._proc.send_signal(signal.SIGTERM)
        try:
            self._proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        try:
            self.report = json.loads(self.out.read_text())
        except (OSError, ValueError):
            self.report = None
        return self.report

    def __enter__(self) -> Probe:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def worst_ms(self) -> float | None:
        return None if self.report is None else float(self.report["worst_ms"])


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lab.hostprobe")
    p.add_argument("out")
    p.add_argument("--rt-priority", type=int, default=0)
    p.add_argument("--threshold-ms", type=float, default=5.0)
    p.add_argument("--cpu", type=int, default=None,
                   help="probe this CPU only (default: one pinned child process per CPU, merged)")
    args = p.parse_args(argv)
    stop = [False]

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    out = Path(args.out)
    if args.cpu is not None:
        # On a kernel without full preemption a long kernel path holds one CPU even from a
        # SCHED_FIFO task: only a probe on that CPU sees it.
        os.sched_setaffinity(0, {args.cpu})
        rt = realtime.enter(args.rt_priority)
        rep = _probe(args.threshold_ms / 1000.0, stop)
        out.write_text(json.dumps({**rep, "cpu": args.cpu, "realtime": rt}) + "\n")
        return 0
    steal0 = steal_s()
    cpus = sorted(os.sched_getaffinity(0))
    children = [subprocess.Popen([sys.executable, "-m", "lab.hostprobe", f"{out}.cpu{c}",
                                  "--cpu", str(c), "--rt-priority", str(args.rt_priority),
                                  "--threshold-ms", str(args.threshold_ms)]) for c in cpus]
    while not stop[0] and all(c.poll() is None for c in children):
        time.sleep(0.1)
    for c in children:
        c.send_signal(signal.SIGTERM)
    parts = []
    for c, cpu in zip(children, cpus, strict=True):
        c.wait(timeout=10)
        part_path = Path(f"{out}.cpu{cpu}")
        if part_path.exists():
            parts.append(json.loads(part_path.read_text()))
            part_path.unlink()
    if not parts:
        return 1
    steal1 = steal_s()
    report = {**_merge(parts), "cpus": cpus, "realtime": parts[0]["realtime"],
              "threshold_ms": args.threshold_ms,
              "steal_s": None if steal0 is None or steal1 is None else steal1 - steal0}
    report["stalls_over_threshold"] = len(report["stalls"])
    out.write_text(json.dumps(report) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
