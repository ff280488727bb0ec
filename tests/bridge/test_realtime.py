"""``--rt-priority``: SCHED_FIFO for a wall-clock process, refused clearly where not allowed.

Every run that changes scheduling is a child process: this one's stays as it is."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hil import realtime
from hil.cli import main
from hil.errors import EXIT_USAGE, InputError

CLI = [sys.executable, "-m", "hil.cli"]


def test_zero_leaves_scheduling_alone() -> None:
    before = os.sched_getscheduler(0)
    assert realtime.enter(0) == {"policy": "normal"}
    assert os.sched_getscheduler(0) == before


@pytest.mark.parametrize("prio", [-1, 100, 1000])
def test_out_of_range_is_refused_and_nothing_changes(prio: int) -> None:
    before = os.sched_getscheduler(0)
    with pytest.raises(InputError, match=rf"--rt-priority {prio}: must be 0 \(off\) or 1\.\.99"):
        realtime.enter(prio)
    assert os.sched_getscheduler(0) == before
    assert main(["run", "test2", "--clock", "sim", "--rt-priority", str(prio)]) == EXIT_USAGE


def test_run_at_fifo_priority_reports_it(tmp_path: Path) -> None:
    why = realtime.problem()
    if why is not None:
        pytest.skip(why)
    r = subprocess.run([*CLI, "run", "test2", "--clock", "wall", "--rt-priority", "10", "--out",
                        str(tmp_path), "--quiet"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["realtime"]["policy"] == "SCHED_FIFO" and s["realtime"]["priority"] == 10
    assert s["faults"] == []


def test_not_permitted_is_one_clear_line(tmp_path: Path) -> None:
    # Without CAP_SYS_NICE (dropped from the bounding set, as for an unprivileged user).
    if shutil.which("setpriv") is None:
        pytest.skip("needs setpriv (util-linux) to drop CAP_SYS_NICE")
    drop = ["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice"]
    if os.geteuid() != 0:
        drop = []
    r = subprocess.run([*drop, *CLI, "run", "test2", "--clock", "wall", "--rt-priority", "10",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    if r.returncode == 0:
        pytest.skip("SCHED_FIFO is permitted even without CAP_SYS_NICE here (rtprio limit)")
    assert r.returncode == EXIT_USAGE
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--rt-priority 10: SCHED_FIFO not permitted here" in lines[0], r.stderr
    assert not (tmp_path / "telemetry.csv").exists()  # nothing ran
