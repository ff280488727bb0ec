"""Run inside a network namespace made by tests/can/test_can_transports.py (udp_multicast).

    python tests/can/udp_peer.py run OUT_DIR SEQUENCE     drives and master, two processes
    python tests/can/udp_peer.py kill OUT_DIR             the master killed mid-run (hil.testing.killpeer)

Everything here talks over IPv4 multicast on the namespace's own loopback.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from hil.testing.netns import GROUP

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def _cli(*args: str) -> list[str]:
    return [PY, "-m", "hil.cli", *args]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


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


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "run":
        sys.exit(run(sys.argv[2], sys.argv[3]))
    if mode == "kill":  # the fault harness's own scenario, drives in their own process
        from hil.testing.killpeer import kill

        sys.exit(kill(sys.argv[2]))
    sys.exit(f"unknown mode {mode}")
