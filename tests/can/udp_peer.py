"""Run inside a network namespace made by tests/can/test_can_transports.py (udp_multicast).

    python tests/can/udp_peer.py run OUT_DIR SEQUENCE     drives and master, two processes
    python tests/can/udp_peer.py kill OUT_DIR             the master killed mid-run
    python tests/can/udp_peer.py drives OUT_JSON SECONDS  (internal) drives that report

Everything here talks over IPv4 multicast on the namespace's own loopback.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can

GROUP = "239.74.163.2"
ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def _cli(*args: str) -> list[str]:
    return [PY, "-m", "hil.cli", *args]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


def drives(out_json: str, seconds: float) -> int:
    """Six virtual drives; at the end, their states, error codes and positions as JSON."""
    from firmware_proto import DriveGroup

    bus = can.Bus(interface="udp_multicast", channel=GROUP)
    group = DriveGroup(bus)
    group.start(tick_s=0.001)
    trail: list[tuple[float, list[float], list[str]]] = []
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            time.sleep(0.05)
            trail.append((time.monotonic(), group.plant.positions_m(),
                          [d.state.name for d in group.drives.values()]))
    finally:
        group.stop()
        bus.shutdown()
    first_fault = next((t for t, _, states in trail if all(s == "FAULT" for s in states)), None)
    report = {
        "states": [d.state.name for d in group.drives.values()],
        "error_codes": [d.core.read(0x603F) for d in group.drives.values()],
        "pulse_ns": [d.core.pulse_ns for d in group.drives.values()],
        "positions_at_fault": next((p for t, p, _ in trail if t == first_fault), None),
        "positions_end": group.plant.positions_m(),
        "max_position_seen": max(max(p) for _, p, _ in trail),
        "faulted_after_s": None if first_fault is None else first_fault - trail[0][0],
    }
    Path(out_json).write_text(json.dumps(report))
    return 0


def _master(out: Path, trajectory: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        _cli("run", trajectory, "--backend", "can", "--interface", "udp_multicast", "--channel", GROUP,
             "--drives", "external", "--clock", "wall", "--out", str(out), "--can-log",
             str(out / "can.log"), "--quiet"),
        cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def run(out_dir: str, sequence: str) -> int:
    out = Path(out_dir)
    servos = subprocess.Popen(_cli("servos", "--interface", "udp_multicast", "--channel", GROUP,
                                   "--duration", "120"), cwd=ROOT, env=_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        time.sleep(1.0)  # let the drives' process open its socket (the master would also wait)
        master = _master(out, sequence)
        _, err = master.communicate(timeout=150)
        (out / "master.stderr").write_bytes(err)
        return master.returncode
    finally:
        servos.send_signal(signal.SIGTERM)
        servos.wait(timeout=20)


def kill(out_dir: str) -> int:
    out = Path(out_dir)
    report = out / "drives.json"
    peer = subprocess.Popen([PY, __file__, "drives", str(report), "9"], cwd=ROOT, env=_env())
    time.sleep(1.0)
    master = _master(out, "test2")
    telemetry = out / "telemetry.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if telemetry.exists() and telemetry.read_text().count("\n") > 60:  # > 1 s of motion
            break
        time.sleep(0.05)
    master.send_signal(signal.SIGKILL)
    master.wait(timeout=10)
    (out / "killed_at").write_text(str(time.monotonic()))
    peer.wait(timeout=60)
    return 0 if report.exists() else 1


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "drives":
        sys.exit(drives(sys.argv[2], float(sys.argv[3])))
    if mode == "run":
        sys.exit(run(sys.argv[2], sys.argv[3]))
    if mode == "kill":
        sys.exit(kill(sys.argv[2]))
    sys.exit(f"unknown mode {mode}")
