"""One end-to-end run per transport besides the in-process virtual bus (test_can_run.py):
udp_multicast across two processes in a private network namespace, and socketcan on a
real vcan0 (through ../shared/ci/vcan-vm.sh: ``make test-vcan``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hil.cli import main
from hil.errors import EXIT_OK
from hil.testing import netns
from tests.can.conftest import count_cycles, read_log

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]

SHORT = """name = "short"
degrees = true

[[segment]]
label = "yaw 10"
rotation = [0.0, 0.0, 10.0]
duration_s = 1.0

[[segment]]
label = "back"
rotation = [0.0, 0.0, 0.0]
duration_s = 1.0
"""


def _netns_or_skip() -> None:
    why = netns.problem()
    if why is not None:
        pytest.skip(why)


def _in_netns(*args: str, timeout: float = 200) -> subprocess.CompletedProcess[str]:
    # The peer's drives stand for hardware of their own: where permitted, above the busy loops
    # a test may share the host with (a real drive is never starved by the PC).
    nice = "nice -n -10 " if os.geteuid() == 0 else ""
    cmd = f"{netns.SETUP} && exec {nice}{sys.executable} {HERE / 'udp_peer.py'} " + " ".join(args)
    return subprocess.run(["unshare", "-n", "sh", "-c", cmd], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def _check_run(out: Path, n_ticks_min: int) -> dict[str, object]:
    s = json.loads((out / "summary.json").read_text())
    b = s["backend_summary"]
    assert s["faults"] == [] and s["ticks"] >= n_ticks_min
    # A busy host delays an answer now and then: ridden through (issue 15), so the run must
    # complete, not be spotless. Each answer the master missed is one the log lacks or has
    # late (in the next SYNC's window); none is made up.
    # One hiccup of the host is a miss of every node at once: bounded per node.
    assert b["fault"] is None, b["tpdo_watch"]
    assert b["tpdo_missing"] <= 6 * max(3, 0.05 * b["syncs_sent"]), b["tpdo_watch"]
    syncs, per_sync = count_cycles(read_log(out / "can.log"))
    assert syncs == b["syncs_sent"]
    assert 6 * syncs - b["tpdo_missing"] - b["tpdo_late"] <= sum(per_sync) <= 6 * syncs
    return s


@pytest.mark.netns
def test_udp_multicast_across_two_processes(tmp_path: Path) -> None:
    _netns_or_skip()
    seq = tmp_path / "short.toml"
    seq.write_text(SHORT)
    r = _in_netns("run", str(tmp_path), str(seq))
    assert r.returncode == EXIT_OK, (r.stdout, r.stderr, (tmp_path / "master.stderr").read_text()
                                     if (tmp_path / "master.stderr").exists() else "")
    s = _check_run(tmp_path, 100)
    b = s["backend_summary"]
    assert b["interface"] == "udp_multicast" and b["drives"] == "external"  # type: ignore[index]
    # udp_multicast hands the master its own frames back: each one recognised, none logged twice.
    # (The last few, NMT stop at shutdown, may still be in flight when the bus closes.)
    assert b["frames_sent"] - 12 <= b["own_echoes_dropped"] <= b["frames_sent"]  # type: ignore[index,operator]
    assert s["max_err_mm"] < 2.0  # type: ignore[operator]


@pytest.mark.netns
def test_master_killed_mid_run_drives_stop(tmp_path: Path) -> None:
    _netns_or_skip()
    r = _in_netns("kill", str(tmp_path))
    assert r.returncode == 0, (r.stdout, r.stderr)
    rep = json.loads((tmp_path / "drives.json").read_text())
    assert rep["states"] == ["FAULT"] * 6
    # Each drive's own watch tripped: the RPDO time-out (100 ms) before the heartbeat consumer.
    assert rep["error_codes"] == [0x8250] * 6
    assert rep["pulse_ns"] == [0] * 6
    assert rep["max_position_seen"] > 0.005  # the legs were moving when the master died
    assert rep["positions_end"] == rep["positions_at_fault"]  # and stayed where they stopped


def _vcan_or_skip() -> None:
    if not Path("/sys/class/net/vcan0").exists():
        pytest.skip("no vcan0 here (this kernel has no CAN); run through ../shared/ci/vcan-vm.sh "
                    "(make test-vcan)")


@pytest.mark.vcan
def test_socketcan_vcan0_two_processes(tmp_path: Path) -> None:
    _vcan_or_skip()
    seq = tmp_path / "short.toml"
    seq.write_text(SHORT)
    cfg = tmp_path / "slow.toml"
    # Under software emulation (the VM without KVM) everything is some 20 times slower: a
    # low rate, a TPDO timeout of 90 % of its period, generous heartbeat and SDO timeouts,
    # and drives that advance their time every 10 ms instead of every 1 ms.
    # At 5 Hz a leg moves up to 20 mm per tick: the following error window must be wider.
    # One period (200 ms) is older than the 100 ms default bound on a reading's age.
    # Beside a busy loop per host core the emulated guest ran 2.6 times slower still and
    # one drive timed out on its RPDOs (0x8250, 5 periods = 1 s): the drives' RPDO time-out,
    # the heartbeat and the scheduler's stall bound allow 3 s. The test is of the kernel's
    # socketcan path, not of timing. The master's heartbeat thread was once starved for
    # over 3 s there (the drive's consumer time-out, 0x8130): 10 s.
    cfg.write_text("[can]\ntpdo_timeout_periods = 0.9\nheartbeat_timeout_s = 10.0\n"
                   "bootup_timeout_s = 30.0\nsdo_timeout_s = 2.0\nfollowing_error_window_m = 0.04\n"
                   "feedback_max_age_s = 3.0\nrpdo_timeout_periods = 15.0\ntpdo_miss_cycles = 10\n"
                   "tpdo_leak_limit = 40\n"
                   "[scheduler]\nmax_stall_s = 1.5\n")
    servos = subprocess.Popen([sys.executable, "-m", "hil.cli", "servos", "--interface", "socketcan",
                               "--channel", "vcan0", "--tick-ms", "10", "--duration", "300"],
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    out = tmp_path / "run"
    try:
        code = main(["--config", str(cfg), "run", str(seq), "--backend", "can", "--interface",
                     "socketcan", "--channel", "vcan0", "--drives", "external", "--clock", "wall",
                     "--rate", "5", "--out", str(out), "--can-log", str(out / "can.log"), "--quiet"])
    finally:
        servos.terminate()
        servos.wait(timeout=30)
    s = json.loads((out / "summary.json").read_text())
    assert code == EXIT_OK, s["faults"]
    _check_run(out, 10)
    assert s["backend_summary"]["interface"] == "socketcan"
    assert s["backend_summary"]["drives"] == "external"


@pytest.mark.vcan
def test_socketcan_vcan0_lockstep(tmp_path: Path) -> None:
    _vcan_or_skip()
    seq = tmp_path / "short.toml"
    seq.write_text(SHORT)
    out = tmp_path / "run"
    code = main(["run", str(seq), "--backend", "can", "--interface", "socketcan", "--channel", "vcan0",
                 "--drives", "inprocess", "--clock", "sim", "--out", str(out), "--can-log",
                 str(out / "can.log"), "--quiet"])
    s = json.loads((out / "summary.json").read_text())
    assert code == EXIT_OK, s["faults"]
    _check_run(out, 100)
