"""Fault scenarios on the wall clock: the real command line in a child process.

Signals, a CPU hog, the MAVLink feed (stopped, flooded, garbage) and the master
killed outright (drives in their own process in a private network namespace).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.config import Config
from hil.errors import EXIT_BACKEND, EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK
from hil.geometry import Platform
from hil.testing import netns
from hil.testing.runs import fault_kinds
from lab.faults.base import (
    CLI,
    Result,
    Row,
    at_home,
    child_env,
    free_udp_port,
    limits_ok,
    max_outside_m,
    read_telemetry,
    record_limits,
)


class Child:
    """A command-line run with its output in files (pipes stall when nobody reads them)."""

    def __init__(self, argv: list[str], out: Path, name: str = "run") -> None:
        out.mkdir(parents=True, exist_ok=True)
        # A previous run's files would read as this one's (rows already there, a summary).
        for stale in ("telemetry.csv", "summary.json", "can.log", "can.asc", "can.blf"):
            (out / stale).unlink(missing_ok=True)
        self.out = out
        self._o = (out / f"{name}.stdout.txt").open("w")
        self._e = (out / f"{name}.stderr.txt").open("w")
        self.proc = subprocess.Popen(argv, stdout=self._o, stderr=self._e, env=child_env(),
                                     start_new_session=True)

    def rows(self) -> int:
        p = self.out / "telemetry.csv"
        try:
            return p.read_bytes().count(b"\n") - 1 if p.exists() else 0
        except OSError:
            return 0

    def wait_rows(self, n: int, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and self.proc.poll() is None:
            if self.rows() >= n:
                return True
            time.sleep(0.02)
        return False

    def wait(self, timeout_s: float) -> int:
        try:
            rc = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self._o.close()
        self._e.close()
        return rc

    def summary(self) -> dict[str, Any] | None:
        p = self.out / "summary.json"
        if not p.exists():
            return None
        data: dict[str, Any] = json.loads(p.read_text())
        return data


def _wall_run_argv(out: Path, trajectory: str = "test2", cfg: Path | None = None) -> list[str]:
    pre = ["--config", str(cfg)] if cfg is not None else []
    return [*CLI, *pre, "run", trajectory, "--backend", "can", "--clock", "wall", "--out", str(out),
            "--quiet"]


def _wall_config(out: Path) -> Path:
    # Six drives in the master's own interpreter on a shared host: the soak's allowance
    # (docs/can.md); a real drive answers well within the default 0.8 period.
    out.mkdir(parents=True, exist_ok=True)
    p = out / "wall-config.toml"
    p.write_text("[can]\ntpdo_timeout_periods = 0.95\n")
    return p


# Rows of telemetry are buffered (64 KiB) in the child: the count seen lags the run by
# up to a couple of seconds, so the signal lands at t ≈ 3–5 s of a 12.5 s trajectory.
_SIGNAL_ROWS = 100


def _signal_scenario(name: str, sigs: tuple[signal.Signals, ...], config: Config, platform: Platform,
                     out: Path) -> Result:
    second = len(sigs) > 1
    res = Result(name, " then ".join(s.name for s in sigs) + " to `stewart-hil run test2` mid-run"
                 + (" (0.3 s apart)" if second else ""),
                 "immediate disable, exit 4" if second else "controlled return home, exit 4")
    child = Child(_wall_run_argv(out, cfg=_wall_config(out)), out)
    started = child.wait_rows(_SIGNAL_ROWS, 60.0)
    t_sent: list[float] = []
    for i, sig in enumerate(sigs):
        if i:
            time.sleep(0.3)
        t_sent.append(time.monotonic())
        child.proc.send_signal(sig)
    rc = child.wait(60.0)
    exit_wall = time.monotonic() - t_sent[-1]
    s = child.summary()
    rows = read_telemetry(out / "telemetry.csv")
    record_limits(res, rows, s, platform.stroke_m)
    res.exit_code = rc
    events = s.get("events", []) if s else []
    ret_i = next((i for i, r in enumerate(rows) if r.phase == "return"), None)
    checks: dict[str, bool] = {"signal sent during motion": started, "exit 4": rc == EXIT_INTERRUPTED,
                               f"stopped by {sigs[0].name}": s is not None
                               and s.get("stopped_by") == sigs[0].name,
                               **limits_ok(res)}
    if second:
        imm = any(e.startswith("immediate disable") for e in events)
        res.observed = (f"exit {rc}; {'immediate disable' if imm else 'no immediate disable'}; "
                        f"process gone {exit_wall:.2f} s after the second signal")
        res.time_to_safe_s = exit_wall
        res.safe_state = ("second signal to the process's exit (disable voltage sent, bus closed): "
                          "wall time, an upper bound")
        checks["immediate disable"] = imm
        checks["not returned home (it stopped where it was)"] = not at_home(rows)
    else:
        res.observed = (f"exit {rc}; " + ("; ".join(e for e in events[:1]) or "no event")
                        + f"; {'at home' if at_home(rows) else 'NOT at home'} at the end")
        if ret_i is not None and ret_i > 0:
            res.time_to_safe_s = rows[-1].t_s - rows[ret_i - 1].t_s
        res.safe_state = ("from the last tick before the return to the last tick, at home and at rest "
                          "(the signal arrived within that first tick)")
        checks["return phase, then at home"] = ret_i is not None and at_home(rows)
        checks["controlled return event"] = any("controlled return home" in e for e in events)
    return res.finish(**checks)


def sc_sigint(config: Config, platform: Platform, out: Path) -> Result:
    return _signal_scenario("sigint", (signal.SIGINT,), config, platform, out)


def sc_sigterm(config: Config, platform: Platform, out: Path) -> Result:
    return _signal_scenario("sigterm", (signal.SIGTERM,), config, platform, out)


def sc_second_signal(config: Config, platform: Platform, out: Path) -> Result:
    return _signal_scenario("second-signal", (signal.SIGINT, signal.SIGINT), config, platform, out)


def sc_cpu_hog(config: Config, platform: Platform, out: Path) -> Result:
    n = os.cpu_count() or 2
    res = Result("cpu-hog", f"{n} busy-loop processes (one per core) from t ≈ 3 s to the end of "
                 "`stewart-hil run test2 --backend can --clock wall`",
                 "completes (exit 0), or stops safely: exit 1 with a named fault and a quick stop "
                 "or return home")
    child = Child(_wall_run_argv(out, cfg=_wall_config(out)), out)
    # From mid-motion on: the run, not the bring-up, is what must survive a starved scheduler.
    child.wait_rows(_SIGNAL_ROWS, 60.0)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        rc = child.wait(120.0)
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait()
    s = child.summary()
    rows = read_telemetry(out / "telemetry.csv")
    record_limits(res, rows, s, platform.stroke_m)
    res.exit_code = rc
    lat = "" if not s else (f"late max {s.get('late_max_ms', 0):.1f} ms, overruns {s.get('overruns')}, "
                            f"skipped {s.get('skipped')}")
    bf = (s or {}).get("backend_summary", {}).get("fault")
    if rc == EXIT_OK:
        res.observed = f"completed, exit 0; {lat}"
        safe = True
    else:
        quick = any("quick stop of all drives" in e for e in (s or {}).get("backend_summary", {})
                    .get("events", []))
        what = (f"node {bf['node']} {bf['code']}: {bf['meaning']}" if bf else
                "; ".join((s or {}).get("faults", [])[:1]))
        res.observed = f"stopped, exit {rc}: {what}; {lat}"
        safe = rc == EXIT_FAULT and (quick or ((s or {}).get("stopped_by") in ("stall", "guard")
                                              and at_home(rows)))
        if rc == EXIT_BACKEND and not rows:
            # Bring-up refused (the backend quick-stops on a fault during enable): nothing moved.
            safe = True
            res.observed += "; nothing moved (bring-up failed)"
            res.safe_state = "never moved"
        elif bf is not None and rows:
            res.safe_state = "quick stop at the detecting tick"
    res.safe_state = res.safe_state or "n/a: the run completed"
    limits = limits_ok(res) if rows else {"no setpoint sent": (s or {}).get("limit_violations") == 0}
    return res.finish(**{"completed or stopped safely": safe and s is not None, **limits})


def _follow_scenario(name: str, fault: str, expected: str, out: Path, platform: Platform,
                     senders: list[tuple[float, list[str]]], duration_s: float,
                     judge: Callable[[Result, dict[str, Any], list[Row]], dict[str, bool]]) -> Result:
    res = Result(name, fault, expected)
    port = free_udp_port()
    child = Child([*CLI, "--config", str(_wall_config(out)), "follow", f"udpin:127.0.0.1:{port}",
                   "--duration", f"{duration_s:g}", "--backend", "can", "--out", str(out), "--quiet"],
                  out)
    t0 = time.monotonic()
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for i, (at, args) in enumerate(senders):
            time.sleep(max(0.0, t0 + at - time.monotonic()))
            err = (out / f"sender{i}.stderr.txt").open("wb")
            procs.append(subprocess.Popen([sys.executable, "-m", "hil.cli", "feed-sim",
                                           f"udpout:127.0.0.1:{port}", "--profile", "turns", *args],
                                          stdout=subprocess.DEVNULL, stderr=err, env=child_env()))
            err.close()
        rc = child.wait(duration_s + 90.0)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
            p.wait(timeout=10)
    s = child.summary()
    rows = read_telemetry(out / "telemetry.csv")
    record_limits(res, rows, s, platform.stroke_m)
    res.exit_code = rc
    if s is None:
        res.observed = f"no summary (exit {rc})"
        return res.finish(summary=False)
    checks = judge(res, s, rows)
    return res.finish(**{"exit 0": rc == EXIT_OK, **checks, **limits_ok(res)})


def _drops(s: dict[str, Any]) -> str:
    d = {k: v for k, v in s["feed"]["drops"].items() if v}
    return ", ".join(f"{k} {v}" for k, v in sorted(d.items())) or "none"


def sc_feed_stop(config: Config, platform: Platform, out: Path) -> Result:
    def judge(res: Result, s: dict[str, Any], rows: list[Row]) -> dict[str, bool]:
        f, cue, fol = s["feed"], s["cue"], s.get("follow") or {}
        sil = fol.get("silence_to_neutral_s") or []
        rec = fol.get("recovery_to_following_s") or []
        res.observed = (f"{f['loss_events']} loss, {f['recoveries']} recovery; fades {cue['fade_outs']} out, "
                        f"{cue['fade_ins']} in; silence→neutral {', '.join(f'{v:.2f}' for v in sil)} s; "
                        f"recovery→following {', '.join(f'{v:.2f}' for v in rec)} s")
        res.time_to_safe_s = sil[0] if sil else None
        res.safe_state = "last valid packet to neutral and at rest (follower's silence_to_neutral_s)"
        return {"feed lost once and recovered": f["loss_events"] >= 1 and f["recoveries"] >= 1,
                "faded out and back in": cue["fade_outs"] >= 1 and cue["fade_ins"] >= 1,
                "held neutral after the loss": bool(sil),
                "followed again after recovery": bool(rec),
                "parked at home": at_home(rows)}
    return _follow_scenario(
        "feed-stop", "MAVLink sender stops for 4 s, then a new one starts",
        "fade to neutral and hold, then fade back in; exit 0", out, platform,
        [(0.0, ["--duration", "7"]), (11.0, ["--duration", "8"])], 20.0, judge)


def sc_feed_flood(config: Config, platform: Platform, out: Path) -> Result:
    def judge(res: Result, s: dict[str, Any], rows: list[Row]) -> dict[str, bool]:
        f = s["feed"]
        acc = sum(f.get("accepted", {}).values()) if isinstance(f.get("accepted"), dict) else None
        res.observed = (f"exit {s.get('exit_code')}; accepted {acc}; drops {_drops(s)}; "
                        f"late max {s.get('late_max_ms', 0):.1f} ms; overruns {s.get('overruns')}; "
                        f"{f['loss_events']} losses")
        res.safe_state = "n/a: no safe state needed; it must keep following"
        return {"kept following (no feed loss)": f["loss_events"] == 0,
                "no stall fault": "stall" not in fault_kinds(s),
                "parked at home": at_home(rows)}
    # The flood outlasts the run (it is stopped when the run ends): a sender that ended
    # first would be a feed loss in the park, the sender's doing, not the flood's. With
    # 14 s of flood for the 10 s run it ended 0.27 s before the run on an idle host,
    # 0.23 s short of the loss timeout: a slower start of the run made it a loss.
    duration_s = 10.0
    return _follow_scenario(
        "feed-flood", "MAVLink flood: 2000 samples/s (40× the normal rate) for the whole run",
        "keeps following, no stall; exit 0", out, platform,
        [(0.0, ["--duration", f"{duration_s + 30:g}", "--rate", "2000"])], duration_s, judge)


def sc_feed_garbage(config: Config, platform: Platform, out: Path) -> Result:
    def judge(res: Result, s: dict[str, Any], rows: list[Row]) -> dict[str, bool]:
        d = s["feed"]["drops"]
        res.observed = f"exit {s.get('exit_code')}; drops {_drops(s)}; {s['feed']['loss_events']} losses"
        res.safe_state = "n/a: bad packets are dropped; it keeps following"
        return {"garbage counted": d.get("garbage", 0) > 0, "CRC errors counted": d.get("crc", 0) > 0,
                "NaN and absurd values dropped": sum(d.get(k, 0) for k in d
                                                     if k not in ("garbage", "crc")) > 0,
                "parked at home": at_home(rows)}
    return _follow_scenario(
        "feed-garbage", "garbage, CRC errors, NaN, absurd attitude, 40 bad packets/s among the feed",
        "bad packets dropped and counted by reason; exit 0", out, platform,
        [(0.0, ["--duration", "14", "--fault", "garbage", "--fault", "crc", "--fault", "nan",
                "--fault", "absurd_attitude", "--fault-rate", "40"])], 10.0, judge)


def sc_master_killed(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("master-killed", "SIGKILL to the master (`stewart-hil run test2`, external drives "
                 "over udp_multicast) at ≥ 1 s of motion",
                 "each drive faults itself (its RPDO time-out 0x8250 or heartbeat consumer 0x8130), "
                 "servo off, legs hold")
    why = netns.problem()
    if why is not None:
        res.skipped = why
        res.observed = "skipped"
        return res
    out.mkdir(parents=True, exist_ok=True)
    cmd = (f"{netns.SETUP} && exec {sys.executable} -m hil.testing.killpeer kill {out}")
    r = subprocess.run(["unshare", "-n", "sh", "-c", cmd], capture_output=True, text=True, env=child_env(),
                       timeout=180)
    (out / "killpeer.stderr.txt").write_text(r.stderr)
    rep_path = out / "drives.json"
    if r.returncode != 0 or not rep_path.exists():
        res.observed = f"harness failed (exit {r.returncode}): {r.stderr.strip()[-300:]}"
        return res.finish(ran=False)
    rep = json.loads(rep_path.read_text())
    rows = read_telemetry(out / "telemetry.csv")
    res.max_outside_m = max_outside_m(rows, platform.stroke_m) if rows else None
    res.exit_code = rep.get("master_returncode")
    res.time_to_safe_s = rep.get("fault_after_kill_s")
    res.safe_state = "SIGKILL to all six drives in FAULT (sampled every 10 ms by the drives' process)"
    res.observed = (f"states {'/'.join(sorted(set(rep['states'])))}; codes "
                    f"{'/'.join(sorted({f'0x{c:04X}' for c in rep['error_codes']}))}; pulses "
                    f"{'off' if all(p == 0 for p in rep['pulse_ns']) else 'ON'}; legs "
                    f"{'held' if rep['positions_end'] == rep['positions_at_fault'] else 'MOVED'} "
                    "after the fault")
    res.detail.append(f"max stroke seen by the drives {rep['max_position_seen']:.4f} m; "
                      f"{len(rows)} telemetry rows flushed by the master before it died")
    return res.finish(**{
        "master killed by SIGKILL": rep.get("master_returncode") == -signal.SIGKILL,
        "legs were moving": rep["max_position_seen"] > 0.005,
        "all six in FAULT": rep["states"] == ["FAULT"] * 6,
        "all by their own watch (0x8250 RPDO time-out / 0x8130 heartbeat)":
            len(rep["error_codes"]) == 6 and all(c in (0x8250, 0x8130) for c in rep["error_codes"]),
        "servos unpowered": rep["pulse_ns"] == [0] * 6,
        "legs hold after the fault": rep["positions_end"] == rep["positions_at_fault"],
        "drives' positions within [0, stroke]": rep["min_position_seen"] >= -1e-9
        and rep["max_position_seen"] <= platform.stroke_m + 1e-9,
        "nothing sent outside [0, stroke] (rows flushed)": res.max_outside_m in (0.0, None),
    })


