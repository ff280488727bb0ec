"""The "master killed outright" scenario, run inside a private network namespace.

    python -m hil.testing.killpeer kill OUT_DIR              drives + master, master SIGKILLed
    python -m hil.testing.killpeer drives OUT_JSON SECONDS   (internal) drives that report

The fault harness starts this under ``unshare -n`` with loopback multicast up, so
udp_multicast traffic never leaves the namespace. The drives run in their own
process (as real drives would), so the master's death leaves them to their
heartbeat consumers alone.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from hil.testing.netns import GROUP

_SAMPLE_S = 0.01
_MOTION_ROWS = 60  # > 1 s of motion at 50 Hz (telemetry is flushed in 64 KiB blocks: later)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "hil.cli", *args]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONUNBUFFERED="1")


def drives(out_json: str, seconds: float) -> int:
    """Six virtual drives; at the end their states, codes and positions, with times."""
    import can  # lazy: python-can, only in the drives' process (not kill's)

    from firmware_proto import DriveGroup  # lazy: drive-core, only in the drives' process

    bus = can.Bus(interface="udp_multicast", channel=GROUP)
    group = DriveGroup(bus)
    group.start(tick_s=0.001)
    trail: list[tuple[float, list[float], list[str]]] = []
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            time.sleep(_SAMPLE_S)
            trail.append((time.monotonic(), group.plant.positions_m(),
                          [d.state.name for d in group.drives.values()]))
    finally:
        group.stop()
        bus.shutdown()
    moving = [p for _, p, states in trail if "OPERATION_ENABLED" in states]
    first_fault = next((t for t, _, states in trail if all(s == "FAULT" for s in states)), None)
    report: dict[str, Any] = {
        "states": [d.state.name for d in group.drives.values()],
        "error_codes": [d.core.read(0x603F) for d in group.drives.values()],
        "pulse_ns": [d.core.pulse_ns for d in group.drives.values()],
        "positions_at_fault": next((p for t, p, _ in trail if t == first_fault), None),
        "positions_end": group.plant.positions_m(),
        "max_position_seen": max(max(p) for _, p, _ in trail),
        "min_position_seen": min(min(p) for _, p, _ in trail),
        "max_position_enabled": max((max(p) for p in moving), default=None),
        "first_all_fault_monotonic": first_fault,
    }
    Path(out_json).write_text(json.dumps(report))
    return 0


def kill(out_dir: str) -> int:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = out / "drives.json"
    telemetry = out / "telemetry.csv"
    # A previous run's files in the same folder would be read as this one's: its telemetry as
    # motion already under way (the master killed before it enabled), its report as the result.
    for old in (report, telemetry):
        old.unlink(missing_ok=True)
    peer = subprocess.Popen([sys.executable, "-m", "hil.testing.killpeer", "drives", str(report), "14"],
                            env=_env())
    time.sleep(1.0)  # the drives' socket must be open before the master's first NMT
    err = (out / "master.stderr.txt").open("wb")
    master = subprocess.Popen(
        _cli("run", "test2", "--backend", "can", "--interface", "udp_multicast", "--channel", GROUP,
             "--drives", "external", "--clock", "wall", "--out", str(out), "--quiet"),
        env=_env(), stdout=subprocess.DEVNULL, stderr=err)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and master.poll() is None:
        if telemetry.exists() and telemetry.read_bytes().count(b"\n") > _MOTION_ROWS:
            break
        time.sleep(0.02)
    killed_at = time.monotonic()
    master.send_signal(signal.SIGKILL)
    rc = master.wait(timeout=10)
    err.close()
    peer.wait(timeout=60)
    if not report.exists():
        return 1
    rep = json.loads(report.read_text())
    first = rep.get("first_all_fault_monotonic")
    rep["master_returncode"] = rc
    rep["killed_at_monotonic"] = killed_at
    rep["fault_after_kill_s"] = None if first is None else first - killed_at
    report.write_text(json.dumps(rep, indent=2))
    return 0


if __name__ == "__main__":
    mode = sys.argv[1] if len(sys.argv) > 1 else ""
    if mode == "drives":
        sys.exit(drives(sys.argv[2], float(sys.argv[3])))
    if mode == "kill":
        sys.exit(kill(sys.argv[2]))
    sys.exit("usage: python -m hil.testing.killpeer kill OUT_DIR | drives OUT_JSON SECONDS; "
             f"got {mode!r}")
