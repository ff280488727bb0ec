"""``stewart-hil servos``: six drives on a bus, in-process and as their own process."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import can

from firmware_proto import frames
from hil.cli import main
from hil.errors import EXIT_BACKEND, EXIT_USAGE


def test_servos_command_serves_six_nodes() -> None:
    channel = f"fw-servos-{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as master:
        rc: list[int] = []
        t = threading.Thread(target=lambda: rc.append(main(
            ["servos", "--interface", "virtual", "--channel", channel, "--duration", "0.6"])))
        t.start()
        boot: set[int] = set()
        deadline = time.monotonic() + 2.0
        while len(boot) < 6 and time.monotonic() < deadline:
            m = master.recv(0.1)
            if m is not None and 0x701 <= m.arbitration_id <= 0x706 and bytes(m.data) == b"\x00":
                boot.add(m.arbitration_id - 0x700)
        assert boot == {1, 2, 3, 4, 5, 6}
        req = frames.sdo_upload(4, 0x1018, 4)
        master.send(can.Message(arbitration_id=req.cob_id, data=req.data, is_extended_id=False))
        reply = None
        while reply is None and time.monotonic() < deadline:
            m = master.recv(0.1)
            if m is not None and m.arbitration_id == 0x584:
                reply = m
        assert reply is not None and bytes(reply.data[4:]) == (0x53480004).to_bytes(4, "little")
        t.join(5.0)
        assert rc == [0]


def test_servos_refusals(tmp_path: Path) -> None:
    assert main(["servos", "--interface", "no-such-interface", "--duration", "0.1"]) == EXIT_BACKEND
    assert main(["servos", "--interface", "virtual", "--nodes", "1-200"]) == EXIT_USAGE
    assert main(["servos", "--interface", "virtual", "--twin", "--nodes", "1-3"]) == EXIT_USAGE
    # A report with nowhere to go (its directory would be inside a plain file); --duration
    # so that a regression ends rather than serving until the test times out.
    (tmp_path / "file").write_text("x")
    assert main(["servos", "--interface", "virtual", "--duration", "0.1",
                 "--report", str(tmp_path / "file" / "r.json")]) == EXIT_USAGE


def test_servos_moving_the_twin_report_their_end(tmp_path: Path) -> None:
    report = tmp_path / "drives.json"
    rc = main(["servos", "--interface", "virtual", "--channel", f"fw-twin-{uuid.uuid4().hex}", "--twin",
               "--duration", "2", "--report", str(report)])
    assert rc == 0
    rep = json.loads(report.read_text())
    assert sorted(rep["nodes"]) == ["1", "2", "3", "4", "5", "6"]
    # Never enabled: waiting for a master, no error, servo off, the twin at rest at home.
    assert {n["state"] for n in rep["nodes"].values()} == {"SWITCH_ON_DISABLED"}
    assert {n["error_code"] for n in rep["nodes"].values()} == {"0x0000"}
    assert all(n["pulse_ns"] == 0 for n in rep["nodes"].values())
    # The twin's load came back to each drive: unknown at home, on the end stop (docs/twin.md).
    assert all("load_n" in n and n["load_n"] is None for n in rep["nodes"].values())
    # The twin ran (how far in 2 s of wall time depends on the host: in 0.5 s it ran 0.26 s
    # beside two busy loops, and beside them and a second test worker a drive's load was
    # still not the end stop's at the end) and stayed closed.
    assert 0.0 < rep["twin"]["time_s"] < 20.0 and rep["twin"]["max_constraint_gap_m"] < 1e-4
    assert max(abs(p) for p in rep["positions_m"]) < 1e-3


def test_servos_in_its_own_process_stops_on_sigterm() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "servos", "--interface", "virtual", "--channel", "own"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert "nodes 1-6 on virtual:own" in line
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
