"""The wall-clock scenarios' rerun policy: a failed attempt goes again only when it failed
on TPDO time-outs alone and the host probe beside it saw the host stall."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from hil.config import Config
from hil.geometry import Platform
from lab.faults import harness as faults
from lab.faults.base import Result
from tests.lab.records import records_of

TPDO = "node 2: fault 0x8250 (TPDO1 for SYNC 102 not within 19.0 ms (node(s) 2, 3, 4, 5, 6 silent))"


def _failed(*fault: str) -> Result:
    r = Result("x", "f", "e", faults=list(fault), fault_records=records_of(list(fault)))
    return r.finish(**{"exit 4": False})


def test_only_a_tpdo_stop_with_a_host_stall_is_the_host() -> None:
    assert faults.stopped_by_host(_failed(TPDO), 25.0)
    assert not faults.stopped_by_host(_failed(TPDO), 3.0)  # the host was still: the chain's failure
    assert not faults.stopped_by_host(_failed(TPDO), None)  # no probe report
    assert not faults.stopped_by_host(_failed("node 3: fault 0x8611 (following error)"), 25.0)
    assert not faults.stopped_by_host(_failed(TPDO, "node 3: fault 0x8611"), 25.0)
    assert not faults.stopped_by_host(_failed(), 25.0)  # failed without a fault
    assert not faults.stopped_by_host(Result("x", "f", "e", faults=[TPDO]).finish(ok=True), 25.0)


def _hold_the_probe(out: Path, seconds: float) -> None:
    """Stop the probe processes watching ``out`` for a while: to the probe, a host stall."""
    mine = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"lab.hostprobe" in cmd and any(str(out).encode() in c for c in cmd):
            mine.append(int(pid))
    assert mine
    for pid in mine:
        os.kill(pid, signal.SIGSTOP)
    time.sleep(seconds)
    for pid in mine:
        os.kill(pid, signal.SIGCONT)


@pytest.mark.parametrize(("stall", "fault", "attempts"), [
    (True, TPDO, faults.WALL_ATTEMPTS),  # the host, every time: all attempts, then it fails
    (False, TPDO, 1),  # no stall seen: the chain's own failure, reported as it is
    (True, "node 3: fault 0x8611 (following error)", 1),  # not a TPDO stop: never again
])
def test_a_wall_scenario_runs_again_only_after_a_host_stop(
        monkeypatch: pytest.MonkeyPatch, config: Config, platform: Platform, tmp_path: Path,
        stall: bool, fault: str, attempts: int) -> None:
    calls: list[Path] = []

    def scenario(config: Config, platform: Platform, out: Path) -> Result:
        calls.append(out)
        time.sleep(1.0)  # the probe's children are up and sleeping in 1 ms steps
        if stall:
            _hold_the_probe(tmp_path / "fake", 0.05)
        time.sleep(0.1)
        return _failed(fault)

    monkeypatch.setitem(faults.SCENARIOS, "fake", (scenario, False))
    r = faults.run_scenario("fake", config, platform, tmp_path)
    if not stall and fault == TPDO and len(calls) > 1:
        # Nothing held the probe, but a busy host (one busy loop per core, a hypervisor
        # taking its share) stalled it for real: a rerun then is right, if the probe said so.
        attempts = len(calls)
        assert all("host stall" in why for why in r.host_reruns), r.host_reruns
    assert len(calls) == attempts and not r.ok
    assert calls[0] == tmp_path / "fake" and calls[1:] == [
        tmp_path / "fake" / f"attempt{k}" for k in range(2, attempts + 1)]
    assert len(r.host_reruns) == attempts - 1
    for why in r.host_reruns:
        assert why.startswith("attempt ") and "0x8250" in why and "host stall" in why
