"""``hil.testing.netns``: peers first, then the master by exec, in a namespace of their own."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil.testing import netns


@pytest.fixture(autouse=True)
def _needs_netns() -> None:
    why = netns.problem()
    if why is not None:
        pytest.skip(why)


def test_master_runs_after_its_ready_peer_with_the_same_pid(tmp_path: Path) -> None:
    peer = [sys.executable, "-c", "import time; print('ready', flush=True); time.sleep(30)"]
    # The master: its own pid and what the namespace's loopback routes (multicast to lo).
    master = [sys.executable, "-c", "import os, subprocess; print(os.getpid()); "
              "print(subprocess.run(['ip', 'route', 'show', 'table', 'all'], capture_output=True, "
              "text=True).stdout)"]
    proc = subprocess.Popen(netns.command(master, tmp_path, ready_peers=[peer]), stdout=subprocess.PIPE,
                            text=True)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    first, rest = out.split("\n", 1)
    assert int(first) == proc.pid  # exec'd: the pid a supervisor samples is the master's
    assert "239.0.0.0/8 dev lo" in rest
    assert (tmp_path / "peer-1.txt").read_text().startswith("ready")
    assert int((tmp_path / "peer-1.pid").read_text()) > 0


def test_a_peer_that_dies_before_ready_stops_everything(tmp_path: Path) -> None:
    r = subprocess.run(netns.command(["true"], tmp_path, ready_peers=[["false"]]), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 5
    assert "exited 1 before it was ready" in r.stderr and r.stderr.count("\n") == 1


def test_no_master_is_a_usage_error(tmp_path: Path) -> None:
    argv = netns.command([], tmp_path, peers=[["true"]])
    r = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no master command" in r.stderr
    assert json.loads(argv[argv.index("--peer") + 1]) == ["true"]
