"""test2 and the spiral through six drives of another make in their own process, over
udp_multicast in a network namespace the test makes: `stewart-hil run` as a user runs it, with
the drive table in a config file, against tests/can/foreign_peer.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from hil.errors import EXIT_OK
from hil.testing import netns
from tests.can.test_can_foreign import drive_table

ROOT = Path(__file__).resolve().parents[2]
PEER = Path(__file__).resolve().with_name("foreign_peer.py")
# The double stands for six drives of their own, not programs on this PC: where permitted it
# runs above the busy loops a test may share the host with (a real drive is never starved by
# the PC; the ride-through tests stall the drives' process on purpose, these do not).
AS_HARDWARE = ["nice", "-n", "-10"] if os.geteuid() == 0 else []


def _run(tmp_path: Path, trajectory: str, *, homing: str, encoder: str,
         ids: list[int] | None = None) -> tuple[int, dict[str, Any], dict[str, Any], str]:
    why = netns.problem()
    if why is not None:
        pytest.skip(why)
    ids = ids or [21, 22, 23, 24, 25, 26]
    cfg = tmp_path / "drives.toml"
    cfg.write_text(drive_table(ids, homing=homing))
    out = tmp_path / "run"
    report = tmp_path / "foreign.json"
    peer = [*AS_HARDWARE, sys.executable, str(PEER), "--interface", "udp_multicast", "--channel", netns.GROUP,
            "--nodes", f"{ids[0]}-{ids[-1]}", "--encoder", encoder, "--start-stroke", "0.004",
            "--duration", "170", "--report", str(report)]
    master = [sys.executable, "-m", "hil.cli", "--config", str(cfg), "run", trajectory, "--backend", "can",
              "--interface", "udp_multicast", "--channel", netns.GROUP, "--drives", "external",
              "--clock", "wall", "--out", str(out), "--quiet"]
    r = subprocess.run(netns.command(master, tmp_path / "peers", ready_peers=[peer]), cwd=ROOT,
                       capture_output=True, text=True, timeout=240)
    end = time.monotonic() + 20  # the peer writes its report on the SIGTERM the master's exit sends
    while not report.exists() and time.monotonic() < end:
        time.sleep(0.1)
    summary = json.loads((out / "summary.json").read_text())
    return r.returncode, summary, json.loads(report.read_text()), r.stderr


def _check(code: int, s: dict[str, Any], rep: dict[str, Any], err: str) -> None:
    b = s["backend_summary"]
    assert code == EXIT_OK, (err, s["faults"], b["events"])
    assert s["faults"] == [] and b["fault"] is None
    assert s["limit_violations"] == 0
    # As well as on this project's drives over the same transport (test_can_transports: < 2 mm).
    # A tick of leg travel (0.09 m/s x 20 ms) past the latency alignment, and as much again:
    # an answer late but before the next SYNC is data (issue 15), a leg up to a period ahead.
    assert s["max_err_mm"] < 2 * 0.09 * 0.02 * 1000.0, (s["max_err_mm"], s["max_err_by_phase"])
    assert b["identities"]["21"]["vendor_id"] == "0x00ACE402"
    for n, d in rep["drives"].items():
        # Nothing outside the stroke in the drive's own frame, nothing written to its node id.
        assert d["min_stroke_m"] >= 0.0 and d["max_abs_stroke_m"] <= 0.190, n
        assert d["node_id_written"] is None and d["bitrate_written"] is None
        assert d["following_errors"] == 0 and d["rpdo_timeouts"] == 0 and not d["internal_errors"]


@pytest.mark.netns
def test_test2_through_six_foreign_drives_homed_first(tmp_path: Path) -> None:
    code, s, rep, err = _run(tmp_path, "test2", homing="cia402", encoder="incremental")
    _check(code, s, rep, err)
    assert all(d["homed"] for d in rep["drives"].values())
    assert s["backend_summary"]["homed_s"] > 0


@pytest.mark.netns
def test_spiral_through_six_foreign_absolute_drives(tmp_path: Path) -> None:
    code, s, rep, err = _run(tmp_path, "spiral", homing="absolute", encoder="absolute")
    _check(code, s, rep, err)
    # The EMCY warning is not set here; 0x6066 is absent: a warning, and the run went on.
    assert any("0x6066:0" in w for w in s["backend_summary"]["warnings"])
