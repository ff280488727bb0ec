"""Host hiccups injected for real: SIGSTOP/SIGCONT of the master's process, and separately of
the drives' process, for 10-60 ms every 1.5 s, on the wall clock. Each run completes (exit
0) within the limits; a stall past the bound (150 ms) ends in a safe stop.

In-process: the master and its six virtual drives in one `stewart-hil run` process.
Over udp_multicast: `stewart-hil servos` apart, in a network namespace the test makes."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from hil.errors import EXIT_FAULT, EXIT_OK
from hil.testing import netns

ROOT = Path(__file__).resolve().parents[2]
# 6 s of motion: four stalls at 1.5 s intervals land in it.
SEQ = """name = "ride"
degrees = true

[[segment]]
label = "yaw"
rotation = [0.0, 0.0, 12.0]
duration_s = 2.0

[[segment]]
label = "roll"
rotation = [6.0, 0.0, -6.0]
duration_s = 2.0

[[segment]]
label = "back"
rotation = [0.0, 0.0, 0.0]
duration_s = 2.0
"""


# A reading's time is its SYNC's, known only so well: beside one busy loop per core (and a
# hypervisor taking 20 % of the CPUs) the drives answer up to ~20 ms after it; over ten ticks
# that is 10 % of the speed. The commanded speed is the exact check, this one the legs'.
SPAN_TICKS = 10
STAMP_SLACK_S = 0.020


class Hiccups:
    """SIGSTOP a process for ``hold_s`` every ``every_s`` (from ``first_s``), until stopped."""

    def __init__(self, pid: int, hold_s: float, every_s: float = 1.5, first_s: float = 2.5) -> None:
        self.pid, self.hold_s, self.every_s, self.first_s = pid, hold_s, every_s, first_s
        self.count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Hiccups:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5)

    def _run(self) -> None:
        if self._stop.wait(self.first_s):
            return
        while not self._stop.is_set():
            try:
                os.kill(self.pid, signal.SIGSTOP)
                time.sleep(self.hold_s)
                os.kill(self.pid, signal.SIGCONT)
            except ProcessLookupError:
                return
            self.count += 1
            if self._stop.wait(self.every_s):
                return


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "hil.cli", *args]


def _summary(out: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((out / "summary.json").read_text())
    return data


def _measured_speed_m_s(out: Path, span: int = SPAN_TICKS) -> float:
    """The legs' fastest speed between fresh readings ``span`` ticks apart, by when each was
    really taken (the tick's time plus how late its SYNC went out: after a hold that is not
    the nominal tick)."""
    with (out / "telemetry.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    seen: list[tuple[float, list[float]] | None] = []
    for r in rows:
        legs = [float(r[f"meas_leg{i}_m"] or "nan") for i in range(1, 7)]  # empty: stale
        t = float(r["t_s"]) + float(r["sent_late_ms"]) / 1000.0
        seen.append(None if any(math.isnan(v) for v in legs) else (t, legs))
    fast = 0.0
    for a, b in zip(seen, seen[span:], strict=False):
        if a is not None and b is not None and b[0] - a[0] > 1e-3:
            fast = max(fast, max(abs(x - y) for x, y in zip(b[1], a[1], strict=True)) / (b[0] - a[0]))
    return fast


def _check_completed(s: dict[str, Any], out: Path, code: int, err: str, hiccups: int,
                     drives_held_s: float = 0.0) -> None:
    assert code == EXIT_OK, (err[-2000:], s["faults"], s["backend_summary"]["events"])
    assert hiccups >= 2
    assert s["faults"] == [] and s["limit_violations"] == 0 and s["guard_refusals"] == 0
    # No leg over its speed across the resumes: commanded, and measured by the readings' times.
    assert s["peak_leg_speed_m_s"] <= 0.09 + 1e-9
    # A drives' process held for h answers a SYNC up to h late, with the leg where it is by
    # then: over a span T the speed reads up to (1 + (h + slack) / T) times too high.
    span_s = SPAN_TICKS * 0.02
    assert _measured_speed_m_s(out) <= 0.100 * (1.0 + (drives_held_s + STAMP_SLACK_S) / span_s)
    # Tracking within its bound: a tick of leg travel (0.09 m/s x 20 ms) past the latency
    # alignment, and as much again for an answer late but before the next SYNC (data, issue
    # 15: a leg up to a period ahead); for a held drives' process the same lateness as above:
    # a SYNC answered h late shows the leg up to the leg speed times h ahead.
    assert s["max_err_mm"] < 1000.0 * 0.09 * (2 * 0.02 + drives_held_s), s["max_err_by_phase"]


def _in_one_process(tmp_path: Path, hold_s: float,
                    every_s: float = 1.5) -> tuple[int, dict[str, Any], str, int]:
    seq = tmp_path / "ride.toml"
    seq.write_text(SEQ)
    out = tmp_path / "run"
    proc = subprocess.Popen(_cli("run", str(seq), "--backend", "can", "--clock", "wall", "--out", str(out),
                                 "--quiet", "--channel", f"ride-{os.getpid()}-{tmp_path.name}"),
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with Hiccups(proc.pid, hold_s, every_s=every_s) as h:
        _, err = proc.communicate(timeout=120)
    return proc.returncode, _summary(out), err, h.count


@pytest.mark.slow
@pytest.mark.parametrize("hold_ms", [10, 20, 40, 60])
def test_master_and_drives_in_one_process_held(tmp_path: Path, hold_ms: int) -> None:
    code, s, err, count = _in_one_process(tmp_path, hold_ms / 1000.0)
    _check_completed(s, tmp_path / "run", code, err, count)


def test_master_held_past_the_bound_returns_home(tmp_path: Path) -> None:
    code, s, err, _ = _in_one_process(tmp_path, 0.15, every_s=100.0)
    # The drives held the last setpoint (their RPDO time-out is 100 ms of silence: they may
    # also have stopped by themselves); either way a safe stop, nothing outside.
    assert code == EXIT_FAULT, err[-2000:]
    assert s["limit_violations"] == 0
    assert s["stopped_by"] == "stall" or "0x8250" in " ".join(s["faults"]), s["faults"]


def _netns_run(tmp_path: Path, target: str, hold_s: float, every_s: float = 1.5,
               config: str = "") -> tuple[int, dict[str, Any], str, int]:
    why = netns.problem()
    if why is not None:
        pytest.skip(why)
    seq = tmp_path / "ride.toml"
    seq.write_text(SEQ)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(config)
    out = tmp_path / "run"
    logs = tmp_path / "peers"
    servos = _cli("servos", "--interface", "udp_multicast", "--channel", netns.GROUP, "--duration", "150")
    master = _cli("--config", str(cfg), "run", str(seq), "--backend", "can", "--interface", "udp_multicast",
                  "--channel", netns.GROUP, "--drives", "external", "--clock", "wall", "--out", str(out),
                  "--quiet")
    proc = subprocess.Popen(netns.command(master, logs, ready_peers=[servos]), cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    pid = proc.pid
    if target == "drives":
        pid_file = logs / "peer-1.pid"
        end = time.monotonic() + 30
        while not pid_file.exists() and time.monotonic() < end:
            time.sleep(0.05)
        pid = int(pid_file.read_text())
    with Hiccups(pid, hold_s, every_s=every_s, first_s=4.0) as h:
        _, err = proc.communicate(timeout=150)
    return proc.returncode, _summary(out), err, h.count


# A drives' process held for 60 ms (3 periods) sits on the default bound of 3 unanswered SYNCs:
# it stops the run when the hold begins between a SYNC and its answer (docs/can.md), so that
# case runs with one SYNC more, as docs/can.md tells users of virtual drives beside a game.
MISS_4 = "[can]\ntpdo_miss_cycles = 4\n"


@pytest.mark.netns
@pytest.mark.parametrize(("target", "hold_ms"), [("master", 10), ("master", 20), ("master", 60),
                                                 ("drives", 10), ("drives", 20), ("drives", 40),
                                                 ("drives", 60)])
def test_udp_multicast_master_or_drives_held(tmp_path: Path, target: str, hold_ms: int) -> None:
    config = MISS_4 if (target, hold_ms) == ("drives", 60) else ""
    code, s, err, count = _netns_run(tmp_path, target, hold_ms / 1000.0, config=config)
    _check_completed(s, tmp_path / "run", code, err, count,
                     drives_held_s=hold_ms / 1000.0 if target == "drives" else 0.0)
    if target == "drives" and hold_ms >= 40:
        # The master saw the drives go quiet for two SYNCs at least and went on: stale ticks.
        b = s["backend_summary"]
        assert s["stale_ticks"] >= 1 and b["tpdo_missing"] + b["tpdo_late"] >= 1, b["tpdo_watch"]


@pytest.mark.netns
def test_udp_multicast_drives_held_past_the_bound_stop_all(tmp_path: Path) -> None:
    code, s, err, _ = _netns_run(tmp_path, "drives", 0.15, every_s=100.0)
    assert code == EXIT_FAULT, err[-2000:]
    f = s["backend_summary"]["fault"]
    assert f["code"] == "0x8250" and "SYNCs in a row" in f["meaning"], f
    assert s["limit_violations"] == 0
