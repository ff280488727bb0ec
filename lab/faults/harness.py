"""The fault-injection harness (``stewart-hil faults``, ``make faults``).

Each scenario runs a trajectory through the real chain, injects one fault at a
known time, and checks the reaction against the documented safe state
(docs/bridge.md, docs/can.md). Two kinds:

* **lockstep** (``Runner`` in this process, ``can`` backend, six in-process drives,
  ``SteppedClock``): CAN faults and the injected stall. Deterministic: the same
  fault lands on the same SYNC every run.
* **wall clock** (the real command line in a child process): signals, a CPU hog,
  the MAVLink feed, and the master killed outright (external drives in another
  process, over udp_multicast in a private network namespace).

Every scenario also reads the strokes actually sent (``cmd_stroke*_m`` in the
telemetry) and reports the largest excursion outside ``[0, stroke]``, beside the
run loop's own ``limit_violations``; both must be 0.

Time to a safe state, per class (docs/reliability.md):

* CAN faults: from the tick the fault was injected to the tick whose exchange
  detected it, at which the backend quick-stops all six drives.
* Returns home (stall, signals): from the injection tick to the last tick, where the
  command is at home (every stroke 0) and at rest; then the drives are disabled.
* Feed lost: from the last valid packet to the tick the platform is at neutral and at
  rest (the follower's own ``silence_to_neutral_s``).
* Master killed: from the SIGKILL to the first sample with all six drives in FAULT
  (their heartbeat consumers tripped), measured by the drives' process.
"""


from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from hil.config import Config
from hil.geometry import Platform
from hil.testing.runs import only_pdo_timeouts
from lab.faults.base import Result
from lab.faults.lockstep import (
    sc_bus_error,
    sc_bus_error_recv,
    sc_drive_reboot,
    sc_drive_silent,
    sc_emcy,
    sc_following_error,
    sc_stall,
    sc_tpdo_delayed,
    sc_tpdo_dropped,
)
from lab.faults.wall import (
    sc_cpu_hog,
    sc_feed_flood,
    sc_feed_garbage,
    sc_feed_stop,
    sc_master_killed,
    sc_second_signal,
    sc_sigint,
    sc_sigterm,
)
from lab.hostprobe import Probe

# -- the registry -------------------------------------------------------------------------------

Scenario = Callable[[Config, Platform, Path], Result]

SCENARIOS: dict[str, tuple[Scenario, bool]] = {  # name -> (scenario, fast lockstep)
    "drive-silent": (sc_drive_silent, True),
    "tpdo-dropped": (sc_tpdo_dropped, True),
    "tpdo-delayed": (sc_tpdo_delayed, True),
    "emcy": (sc_emcy, True),
    "following-error": (sc_following_error, True),
    "drive-reboot": (sc_drive_reboot, True),
    "bus-error": (sc_bus_error, True),
    "bus-error-recv": (sc_bus_error_recv, True),
    "stall-200ms": (sc_stall, True),
    "cpu-hog": (sc_cpu_hog, False),
    "sigint": (sc_sigint, False),
    "sigterm": (sc_sigterm, False),
    "second-signal": (sc_second_signal, False),
    "feed-stop": (sc_feed_stop, False),
    "feed-flood": (sc_feed_flood, False),
    "feed-garbage": (sc_feed_garbage, False),
    "master-killed": (sc_master_killed, False),
}


# The wall-clock scenarios keep six drives in the master's interpreter, on a shared,
# virtualised host that now and then holds one CPU, or the process, past the TPDO deadline
# (the soak's host probe: up to 46 ms). None of them expects a TPDO stop; one that fails on
# TPDO time-outs alone while the probe beside it saw the host stall has not tested the
# scenario, and runs again: at most WALL_ATTEMPTS in all, each such attempt listed.
WALL_ATTEMPTS = 3
HOST_STALL_MS = 10.0


def _once(fn: Scenario, name: str, config: Config, platform: Platform, out: Path) -> Result:
    try:
        return fn(config, platform, out)
    except Exception as exc:  # a broken scenario is a failed row, not a crashed harness
        res = Result(name, "", "", observed=f"harness error: {type(exc).__name__}: {exc}")
        return res.finish(ran=False)


def stopped_by_host(res: Result, host_worst_ms: float | None) -> bool:
    """A failed wall-clock attempt that the host, not the scenario, ended."""
    return (not res.ok and only_pdo_timeouts(res.fault_records)
            and host_worst_ms is not None and host_worst_ms >= HOST_STALL_MS)


def run_scenario(name: str, config: Config, platform: Platform, out: Path) -> Result:
    fn, lockstep = SCENARIOS[name]
    t0 = time.monotonic()
    if lockstep:
        res = _once(fn, name, config, platform, out / name)
    else:
        reruns: list[str] = []
        for attempt in range(1, WALL_ATTEMPTS + 1):
            where = out / name if attempt == 1 else out / name / f"attempt{attempt}"
            with Probe(out / name / f"hostprobe{attempt}.json") as probe:
                res = _once(fn, name, config, platform, where)
            if attempt == WALL_ATTEMPTS or not stopped_by_host(res, probe.worst_ms):
                break
            reruns.append(f"attempt {attempt}: {res.faults[0]}, host stall {probe.worst_ms:.0f} ms")
        res.host_reruns = reruns
        res.detail = [f"run again after {r}" for r in reruns] + res.detail
    res.wall_s = time.monotonic() - t0
    return res


def all_ok(results: list[Result]) -> bool:
    ran = [r for r in results if r.skipped is None]
    return bool(ran) and all(r.ok for r in ran)


def fmt_time(v: float | None) -> str:
    return "n/a" if v is None else f"{v * 1000:.0f} ms" if v < 10 else f"{v:.1f} s"


def fmt_limits(r: Result) -> str:
    lv = "n/a" if r.limit_violations is None else str(r.limit_violations)
    mo = "n/a" if r.max_outside_m is None else f"{r.max_outside_m * 1000:.3g} mm"
    return f"{lv} / {mo}"


def markdown(results: list[Result]) -> str:
    lines = ["| fault | expected reaction | observed | time to safe state | limit violations / "
             "max outside [0, stroke] | ok |", "|---|---|---|---|---|---|"]
    for r in results:
        ok = "skipped: " + r.skipped if r.skipped else ("yes" if r.ok else "**NO**: " + ", ".join(
            k for k, v in r.checks.items() if not v))
        if r.host_reruns:
            ok += f" (attempt {len(r.host_reruns) + 1}: " + "; ".join(r.host_reruns) + ")"
        obs = r.observed.replace("|", "/")
        lines.append(f"| **{r.name}**: {r.fault} | {r.expected} | {obs} | {fmt_time(r.time_to_safe_s)} | "
                     f"{fmt_limits(r)} | {ok} |")
    return "\n".join(lines) + "\n"
