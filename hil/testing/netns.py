"""Processes that talk udp_multicast (or UDP) to each other in a private network namespace.

    unshare -n python -m hil.testing.netns --log-dir DIR \\
        [--ready-peer JSON_ARGV]... [--peer JSON_ARGV]... -- MASTER ARGV...

Inside the fresh namespace it brings loopback up with multicast routed to it (so
nothing leaves the machine), starts each peer with its output and pid in ``DIR``, waits for
every ``--ready-peer``'s first line of output (``stewart-hil servos`` prints one once
its drives are up), then becomes the master by ``exec``: the pid the supervisor
started is the master's, so sampling it samples the master. When the master exits,
each peer is sent SIGTERM (``PR_SET_PDEATHSIG``) and ends as it would on a signal.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 239.0.0.0/8 dev lo"
GROUP = "239.74.163.2"
READY_TIMEOUT_S = 60.0
_PR_SET_PDEATHSIG = 1


def problem() -> str | None:
    """Why a private network namespace cannot be made here, or None."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare and ip (util-linux, iproute2)"
    r = subprocess.run(["unshare", "-n", "sh", "-c", SETUP], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot make a private network namespace (unshare -n): {r.stderr.strip()}"
    return None


def command(master: Sequence[str], log_dir: Path, *, ready_peers: Sequence[Sequence[str]] = (),
            peers: Sequence[Sequence[str]] = ()) -> list[str]:
    """The argv that runs ``master`` with its peers in a namespace of their own."""
    argv = ["unshare", "-n", sys.executable, "-m", "hil.testing.netns", "--log-dir", str(log_dir)]
    for p in ready_peers:
        argv += ["--ready-peer", json.dumps(list(p))]
    for p in peers:
        argv += ["--peer", json.dumps(list(p))]
    return [*argv, "--", *master]


def _die_with_parent() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _start(argv: list[str], log: Path) -> tuple[subprocess.Popen[bytes], Path]:
    """Start a peer, its output in ``log`` and its pid beside it (``.pid``) for a sampler."""
    with log.open("wb") as fh:
        proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
    # Written aside and renamed: a sampler waiting for the file never reads it empty.
    part = log.with_suffix(".pid.part")
    part.write_text(f"{proc.pid}\n")
    part.replace(log.with_suffix(".pid"))
    return proc, log


def _wait_ready(proc: subprocess.Popen[bytes], log: Path, argv: list[str]) -> str | None:
    end = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < end:
        if b"\n" in log.read_bytes():
            return None
        if proc.poll() is not None:
            return f"peer {argv[:4]} exited {proc.returncode} before it was ready: see {log}"
        time.sleep(0.05)
    return f"peer {argv[:4]} not ready within {READY_TIMEOUT_S:g} s: see {log}"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.testing.netns")
    p.add_argument("--log-dir", required=True)
    p.add_argument("--ready-peer", action="append", default=[])
    p.add_argument("--peer", action="append", default=[])
    p.add_argument("master", nargs=argparse.REMAINDER)
    args = p.parse_args(argv)
    master = args.master[1:] if args.master[:1] == ["--"] else args.master
    if not master:
        p.error("no master command after --")
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    setup = subprocess.run(["sh", "-c", SETUP], capture_output=True, text=True)
    if setup.returncode != 0:
        print(f"netns: loopback set-up failed: {setup.stderr.strip()}", file=sys.stderr)
        return 5
    started = []
    for i, spec in enumerate([*args.ready_peer, *args.peer]):
        peer_argv = json.loads(spec)
        started.append((*_start(peer_argv, log_dir / f"peer-{i + 1}.txt"), peer_argv,
                        i < len(args.ready_peer)))
    for proc, log, peer_argv, ready in started:
        why = _wait_ready(proc, log, peer_argv) if ready else None
        if why is not None:
            print(f"netns: {why}", file=sys.stderr)
            for other, *_ in started:
                other.terminate()
            return 5
    sys.stdout.flush()
    os.execvp(master[0], master)


if __name__ == "__main__":
    sys.exit(main())
