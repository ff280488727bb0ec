"""``stewart-hil soak``: long runs through the whole chain, with the accounting a soak needs.

Each part runs the real command line in its own process (as a user would),
while this process samples the child's memory. Afterwards the CAN log is read
back and every setpoint in the telemetry is found on the wire, once, in its
own SYNC cycle (:mod:`lab.soak.wire`).

Parts (durations and rates are parameters; the defaults are the issue's):

* ``sim-can``: the spiral, repeated, on six virtual drives with the twin as their
  plant, stepped clock, for ``sim_s`` of simulated time at ``can_rate_hz`` (1 kHz
  is over the bus budget at 1 Mbit/s; the highest rate under 70 % is used).
* ``sim-twin``: the same on the twin alone at ``sim_rate_hz`` (1 kHz).
* ``wall-follow-hour``: ``hour_s`` (an hour) of ``follow`` on feed-sim's circuit, the
  same chain as the two below: riding through an ordinary PC's hiccups for an hour.
* ``wall-spiral`` and ``wall-follow``: ``wall_s`` of wall-clock time at 50 Hz, half
  the spiral, half a MAVLink feed with turbulence from the bundled sender, both on
  the drives with the twin. The drives and the twin run in a process of their own
  (``stewart-hil servos --twin``), as real drives would, over udp_multicast in a
  private network namespace (:mod:`hil.testing.netns`); where no namespace can
  be made, in the master's process (and the result says so).
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil import realtime
from hil.canmaster.busload import budget
from hil.config import Config, load_config
from hil.geometry import Platform
from hil.testing import netns
from lab.faults.base import CLI, free_udp_port
from lab.hostprobe import Probe
from lab.soak.wire import WireCheck, compare

# A master that stops on a fault is gone within a few seconds (quick stop, disable, files).
FINAL_WINDOW_S = 10.0


@dataclass(frozen=True)
class Part:
    name: str
    argv: list[str]
    out: Path
    can_log: Path | None
    sender: list[str] | None = None
    drives: str | None = None  # where the virtual drives ran, for the report
    peers_dir: Path | None = None  # the namespace's peers: their logs and pid files
    drives_report: Path | None = None  # what ``servos --report`` wrote at its end
    probe_priority: int | None = None  # the host probe beside a wall-clock part (0: normal)
    seconds: float | None = None  # a wall-clock part's length
    # The same wall-clock part again for the seconds left, as segment k (after a host stall).
    remake: Callable[[float, int], Part] | None = None


def rss_kb(pid: int) -> tuple[int, int] | None:
    """(VmRSS, VmHWM) of a live process, in kB."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    vals = {}
    for line in text.splitlines():
        k, _, v = line.partition(":")
        if k in ("VmRSS", "VmHWM"):
            vals[k] = int(v.split()[0])
    if len(vals) < 2:
        return None
    return vals["VmRSS"], vals["VmHWM"]


def _telemetry_counts(path: Path) -> list[tuple[int, ...]]:
    out = []
    with path.open(newline="") as fh:
        for row in csv.DictReader(fh):
            out.append(tuple(round(float(row[f"cmd_stroke{i}_m"]) * 1_000_000) for i in range(1, 7)))
    return out


def _wire_frames(path: Path) -> Iterator[tuple[int, bytes]]:
    import can  # lazy: python-can, only to read a CAN log back (not for the table or the plan)

    for msg in can.LogReader(str(path)):
        if not msg.is_error_frame and not msg.is_remote_frame:
            yield int(msg.arbitration_id), bytes(msg.data)


def check_wire(can_log: Path, telemetry: Path, nodes: tuple[int, ...]) -> WireCheck:
    return compare(_wire_frames(can_log), _telemetry_counts(telemetry), nodes)


def run_part(part: Part, timeout_s: float) -> dict[str, Any]:
    part.out.mkdir(parents=True, exist_ok=True)
    # A previous soak's files would read as this one's.
    for stale in ("telemetry.csv", "summary.json", "can.log", "drives.json"):
        (part.out / stale).unlink(missing_ok=True)
    if part.peers_dir is not None:
        for old in part.peers_dir.glob("peer-*"):
            old.unlink()
    probe = None
    if part.probe_priority is not None:
        probe = Probe(part.out / "hostprobe.json", part.probe_priority).start()
    sender = None
    if part.sender is not None:
        sender = subprocess.Popen(part.sender, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    # Output to files, not pipes: an hour of throttled warnings would fill a pipe and stall it.
    out_f = (part.out / "stdout.txt").open("w")
    err_f = (part.out / "stderr.txt").open("w")
    proc = subprocess.Popen(part.argv, stdout=out_f, stderr=err_f, text=True, env=env)
    samples: list[tuple[float, int]] = []
    peer_samples: list[tuple[float, int]] = []
    hwm = peer_hwm = 0
    while proc.poll() is None:
        if time.monotonic() - t0 > timeout_s:
            proc.kill()
            break
        r = rss_kb(proc.pid)
        if r is not None:
            samples.append((time.monotonic() - t0, r[0]))
            hwm = max(hwm, r[1])
        for pid in _peer_pids(part):
            rp = rss_kb(pid)
            if rp is not None:
                peer_samples.append((time.monotonic() - t0, rp[0]))
                peer_hwm = max(peer_hwm, rp[1])
        time.sleep(0.25)
    proc.wait()
    ended = time.monotonic()
    out_f.close()
    err_f.close()
    err = (part.out / "stderr.txt").read_text()
    wall = time.monotonic() - t0
    if sender is not None:
        sender.terminate()
        sender.wait(timeout=10)
    result: dict[str, Any] = {"part": part.name, "exit_code": proc.returncode, "wall_s": wall}
    if probe is not None:
        result["host"] = _host_report(probe.stop(), ended)
    if part.drives is not None:
        result["drives"] = part.drives
    if part.drives_report is not None:
        result["drives_report"] = _drives_report(part.drives_report)
    summary_path = part.out / "summary.json"
    if summary_path.exists():
        s = json.loads(summary_path.read_text())
        for key in (
            "ticks",
            "rate_hz",
            "duration_s",
            "overruns",
            "skipped",
            "late_p50_ms",
            "late_p99_ms",
            "late_max_ms",
            "max_err_mm",
            "max_err_deg",
            "limit_violations",
            "guard_refusals",
            "faults",
            "fault_records",
            "backend",
            "clock",
            "gc",
        ):
            result[key] = s.get(key)
    else:
        result["stderr"] = err.strip().splitlines()[-3:]
    # Memory: the peak over the run's second tenth (after start-up) against the peak
    # over its last three tenths; a leak shows as the second growing with the run.
    for prefix, got, top in (("rss", samples, hwm), ("drives_rss", peer_samples, peer_hwm)):
        if got:
            result[f"{prefix}_start_mb"] = _peak(got, wall, 0.1, 0.2)
            result[f"{prefix}_end_mb"] = _peak(got, wall, 0.7, 0.95)
            result[f"{prefix}_peak_mb"] = top / 1024
    if part.can_log is not None and part.can_log.exists() and (part.out / "telemetry.csv").exists():
        chk = check_wire(part.can_log, part.out / "telemetry.csv", load_config().can.node_ids)
        result["wire"] = {
            "ok": chk.ok,
            "ticks": chk.ticks,
            "cycles": chk.cycles,
            "matched": chk.matched,
            "lost": chk.lost,
            "duplicated": chk.duplicated,
            "wrong": chk.wrong,
            "lost_frames": chk.lost_frames,
            "duplicated_frames": chk.duplicated_frames,
            "extra_cycles_before": chk.extra_cycles_before,
            "extra_cycles_after": chk.extra_cycles_after,
            "first_problem": chk.first_problem,
        }
    return result


def _peak(samples: list[tuple[float, int]], wall: float, lo: float, hi: float) -> float:
    window = [kb for t, kb in samples if lo * wall <= t <= hi * wall]
    return max(window or [samples[-1][1]]) / 1024


def _peer_pids(part: Part) -> list[int]:
    if part.peers_dir is None:
        return []
    pids = []
    for f in part.peers_dir.glob("peer-*.pid"):
        try:
            pids.append(int(f.read_text()))
        except (OSError, ValueError):
            continue  # being written
    return pids


def _host_report(rep: dict[str, Any] | None, ended_monotonic: float) -> dict[str, Any] | None:
    """The probe's account; its stalls of the last seconds before the master ended, by age."""
    if rep is None:
        return None
    longest = sorted(rep["stalls"], key=lambda s: -s[1])[:5]
    final = [[round(ended_monotonic - t, 3), round(1000.0 * d, 1)] for t, d in rep["stalls"]
             if 0.0 <= ended_monotonic - t <= FINAL_WINDOW_S]
    return {"worst_ms": rep["worst_ms"], "stalls_over_threshold": rep["stalls_over_threshold"],
            "threshold_ms": rep["threshold_ms"], "steal_s": rep["steal_s"],
            "longest_ms": [round(1000.0 * s[1], 1) for s in longest],
            "final_stalls_s_ms": final, "realtime": rep["realtime"]}


def _drives_report(path: Path, wait_s: float = 20.0) -> dict[str, Any] | None:
    """The drives' own account, written when the master's exit has stopped them."""
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        try:
            rep: dict[str, Any] = json.loads(path.read_text())
            return rep
        except (OSError, ValueError):
            time.sleep(0.1)
    return None


def highest_can_rate(config: Config) -> float:
    """The highest 50 Hz step at or under 1 kHz within the bus budget."""
    b = budget(
        50.0,
        config.can.bitrate,
        n_drives=len(config.can.node_ids),
        heartbeat_period_s=config.can.heartbeat_period_s,
        limit=config.can.max_bus_load,
    )
    return float(max(50.0, min(1000.0, 50.0 * math.floor(b.max_rate_hz / 50.0))))


def plan_parts(
    config: Config,
    platform: Platform,
    out: Path,
    *,
    sim_s: float,
    sim_rate_hz: float,
    can_rate_hz: float | None,
    wall_s: float,
    wall_rate_hz: float,
    config_path: str | None = None,
    rt_priority: int = 0,
    hour_s: float = 3600.0,
) -> list[Part]:
    from trajectories import library  # lazy: ruckig, not for soak --help or --table

    spiral_s = library.build("spiral", config, platform).duration_s
    can_rate = can_rate_hz or highest_can_rate(config)
    cli = [*CLI, "--config", config_path] if config_path else CLI  # the children see the same platform

    def on_drives(d: Path) -> list[str]:
        """The six virtual drives with the twin as their plant, traffic logged in ``d``."""
        return ["--backend", "can", "--twin", "--can-log", str(d / "can.log")]

    parts = []
    reps = max(1, math.ceil(sim_s / spiral_s))
    for name, rate in (("sim-can", can_rate), ("sim-twin", sim_rate_hz)):
        d = out / name
        chain = on_drives(d) if name == "sim-can" else ["--backend", "sim"]
        argv = [*cli, "run", "spiral", "--repeat", str(reps), "--clock", "sim", "--rate", str(rate),
                *chain, "--out", str(d), "--telemetry", "slim", "--quiet"]
        parts.append(Part(name, argv, d, d / "can.log" if name == "sim-can" else None))
    half = wall_s / 2
    why = netns.problem()
    rt_why = realtime.problem() if rt_priority else "not asked for"
    # The drives a step above the master, as separate hardware would not wait for it.
    rt_master = ["--rt-priority", str(rt_priority)] if rt_why is None else []
    rt_drives = ["--rt-priority", str(rt_priority + 1)] if rt_why is None else []
    rt_note = (f"SCHED_FIFO {rt_priority} (drives {rt_priority + 1})" if rt_why is None
               else f"normal scheduling ({rt_why})")
    tail = ["--rate", str(wall_rate_hz), "--quiet", *rt_master]
    # Above both: it measures the host, and must not be held off by the chain itself.
    probe = rt_priority + 2 if rt_why is None else 0

    def wall_part(name: str, seconds: float, segment: int = 1) -> Part:
        d = out / (name if segment == 1 else f"{name}-{segment}")
        sender = None
        if name == "wall-spiral":
            master = ["run", "spiral", "--repeat", str(max(1, math.ceil(seconds / spiral_s))),
                      "--clock", "wall"]
        else:
            port = free_udp_port()
            master = ["follow", f"udpin:127.0.0.1:{port}", "--duration", f"{seconds:g}"]
            # The hour follows feed-sim's whole circuit (take-off, climb, turns, turbulence).
            profile = "circuit" if name == "wall-follow-hour" else "turns"
            sender = [sys.executable, "-m", "hil.cli", "feed-sim", f"udpout:127.0.0.1:{port}",
                      "--profile", profile, "--duration", f"{seconds + 60:g}"]
        def remake(left_s: float, k: int) -> Part:
            return wall_part(name, left_s, k)

        if why is not None:  # the drives (and twin) in the master's process
            return Part(name, [*cli, *master, *on_drives(d), "--out", str(d), *tail], d, d / "can.log",
                        sender=sender, drives=f"in the master's process ({why}); {rt_note}",
                        probe_priority=probe, seconds=seconds, remake=remake)
        # --twin: the external drives move the twin, so the master aligns its tracking
        # error with the twin's lag, not the lead-screw servo's.
        chain = ["--backend", "can", "--interface", "udp_multicast", "--channel", netns.GROUP,
                 "--drives", "external", "--twin", "--can-log", str(d / "can.log")]
        drives = [*cli, "servos", "--twin", "--interface", "udp_multicast", "--channel", netns.GROUP,
                  "--report", str(d / "drives.json"), *rt_drives]
        argv = netns.command([*cli, *master, *chain, "--out", str(d), *tail], d / "peers",
                             ready_peers=[drives], peers=[sender] if sender else [])
        return Part(name, argv, d, d / "can.log",
                    drives=f"own process, udp_multicast, private netns; {rt_note}",
                    peers_dir=d / "peers", drives_report=d / "drives.json",
                    probe_priority=probe, seconds=seconds, remake=remake)

    parts.append(wall_part("wall-spiral", half))
    parts.append(wall_part("wall-follow", half))
    parts.append(wall_part("wall-follow-hour", hour_s))
    return parts


def part_timeout_s(part: Part, sim_s: float) -> float:
    """How long a part may run before it is killed: its own length and five minutes.

    A simulated part runs faster than real time (up to 3× the simulated time is allowed);
    a wall-clock part lasts its ``seconds`` (the hour part once got the ten-minute parts'
    bound and was killed at 900 s)."""
    length_s = 3.0 * sim_s if part.seconds is None else part.seconds
    return length_s + 300.0


def soak_ok(results: list[dict[str, Any]]) -> bool:
    for r in results:
        if r.get("exit_code") != 0 or r.get("limit_violations") != 0:
            return False
        if "wire" in r and not r["wire"]["ok"]:
            return False
        if "drives_report" in r and not drives_ended_well(r["drives_report"]):
            return False
    return True


def drives_ended_well(report: dict[str, Any] | None) -> bool:
    """Every drive of a separate drives process ended out of FAULT with no error code."""
    if report is None:
        return False
    nodes = report.get("nodes", {})
    return bool(nodes) and all(n["state"] != "FAULT" and n["error_code"] == "0x0000"
                               for n in nodes.values())
