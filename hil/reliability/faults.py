"""The fault-injection harness (``stewart-hil faults``, ``make faults``).

Each scenario runs a trajectory through the real chain, injects one fault at a
known time, and checks the reaction against the documented safe state
(docs/bridge.md, docs/can.md). Two kinds:

* **lockstep** (``Runner`` in this process, ``can`` backend, six in-process drives,
  ``SteppedClock``): CAN faults and the injected stall. Deterministic: the same
  fault lands on the same SYNC every run.
* **wall clock** (the real command line in a child process): signals, a CPU hog,
  the MAVLink feed, and the master killed outright (external drives in another
  process, over udp_multicast in a private network namespace).

Every scenario also reads the strokes actually sent (``cmd_stroke*_m`` in the
telemetry) and reports the largest excursion outside ``[0, stroke]``, beside the
run loop's own ``limit_violations``; both must be 0.

Time to a safe state, per class (docs/reliability.md):

* CAN faults: from the tick the fault was injected to the tick whose exchange
  detected it, at which the backend quick-stops all six drives.
* Returns home (stall, signals): from the injection tick to the last tick, where the
  command is at home (every stroke 0) and at rest; then the drives are disabled.
* Feed lost: from the last valid packet to the tick the platform is at neutral and at
  rest (the follower's own ``silence_to_neutral_s``).
* Master killed: from the SIGKILL to the first sample with all six drives in FAULT
  (their heartbeat consumers tripped), measured by the drives' process.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can

from hil.config import Config
from hil.errors import EXIT_BACKEND, EXIT_FAULT, EXIT_INTERRUPTED, EXIT_OK
from hil.geometry import Platform
from hil.reliability import netns
from hil.reliability.injectors import DriveBusTap, FailingBus, NullBus

CLI = [sys.executable, "-m", "hil.cli"]
INJECT_AT_S = 3.0  # into the trajectory's timeline (ramp-in included)
HOME_TOL_M = 1e-6
# Float noise of IK at the end stops (~1e-13 m) is not an excursion; the drives' unit is
# 1 um. The run loop's own count uses the same tolerance.
LIMIT_TOL_M = 1e-9


@dataclass
class Result:
    name: str
    fault: str
    expected: str
    observed: str = ""
    ok: bool = False
    time_to_safe_s: float | None = None
    safe_state: str = ""
    limit_violations: int | None = None
    max_outside_m: float | None = None
    exit_code: int | None = None
    stopped_by: str | None = None
    checks: dict[str, bool] = field(default_factory=dict)
    detail: list[str] = field(default_factory=list)
    skipped: str | None = None
    wall_s: float = 0.0

    def finish(self, **checks: bool) -> Result:
        self.checks.update(checks)
        self.ok = bool(self.checks) and all(self.checks.values())
        return self

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


# -- telemetry ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Row:
    t_s: float
    phase: str
    stroke_m: tuple[float, ...]


def read_telemetry(path: Path) -> list[Row]:
    if not path.exists():
        return []
    rows = []
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            try:
                rows.append(Row(float(r["t_s"]), r.get("phase", ""),
                                tuple(float(r[f"cmd_stroke{i}_m"]) for i in range(1, 7))))
            except (KeyError, TypeError, ValueError):
                break  # a row cut short by a killed writer: the rows before it stand
    return rows


def max_outside_m(rows: list[Row], stroke_m: float) -> float:
    """The largest distance beyond ``LIMIT_TOL_M`` of any stroke sent outside ``[0, stroke]``
    (0.0: none)."""
    worst = 0.0
    for r in rows:
        for s in r.stroke_m:
            if not math.isfinite(s):
                return math.inf
            worst = max(worst, -s - LIMIT_TOL_M, s - stroke_m - LIMIT_TOL_M)
    return worst


def _at_home(rows: list[Row]) -> bool:
    return bool(rows) and all(abs(s) <= HOME_TOL_M for s in rows[-1].stroke_m)


def _limits(res: Result, rows: list[Row], summary: dict[str, Any] | None, stroke_m: float) -> None:
    res.max_outside_m = max_outside_m(rows, stroke_m) if rows else None
    if summary is not None:
        res.limit_violations = summary.get("limit_violations")
        res.exit_code = summary.get("exit_code")
        res.stopped_by = summary.get("stopped_by")
        res.detail += [f"fault: {f}" for f in summary.get("faults", [])]
        res.detail += [f"event: {e}" for e in summary.get("events", [])]


def _limits_ok(res: Result) -> dict[str, bool]:
    return {"limit_violations == 0": res.limit_violations == 0,
            "nothing sent outside [0, stroke]": res.max_outside_m == 0.0}


# -- lockstep scenarios (in this process) ------------------------------------------------------

@dataclass
class Lockstep:
    """One lockstep run on the ``can`` backend with an injection armed at ``INJECT_AT_S``."""

    config: Config
    platform: Platform
    out: Path
    trajectory: str = "test2"
    clock_name: str = "sim"
    plant: Any = None
    arm: Callable[[Lockstep], None] | None = None
    channel: str = field(default_factory=lambda: f"faults-{uuid.uuid4().hex[:12]}")
    tap: DriveBusTap | None = None
    backend: Any = None
    clock: Any = None
    t_inject: float | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    rows: list[Row] = field(default_factory=list)

    def run(self) -> Lockstep:
        import numpy as np

        from hil.backends import create_backend
        from hil.clock import SteppedClock, WallClock
        from hil.motion import PlannedMotion, plan_run
        from hil.runloop import Runner
        from trajectories import library

        rate = self.config.scheduler.rate_hz
        traj = library.build(self.trajectory, self.config, self.platform, rate_hz=rate)

        def wrap(bus: can.BusABC) -> DriveBusTap:
            self.tap = DriveBusTap(bus)
            return self.tap

        opts: dict[str, Any] = {"interface": "virtual", "channel": self.channel, "clock": self.clock_name,
                                "drives": "inprocess", "rate_hz": rate, "drive_bus_wrap": wrap,
                                "can_log": str(self.out / "can.log")}
        if self.plant is not None:
            opts["plant"] = self.plant
        self.backend = create_backend("can", self.config, self.platform, opts)
        self.clock = SteppedClock() if self.clock_name == "sim" else WallClock()
        period = 1.0 / rate

        def source(start: np.ndarray) -> PlannedMotion:
            return plan_run(traj, self.config, self.platform, start, rate_hz=rate)

        def on_tick(k: int, t_last: float) -> None:
            # The injection acts on the tick about to run, at t_last + period.
            if self.t_inject is None and k > 0 and t_last + period >= INJECT_AT_S - 1e-9:
                self.t_inject = t_last + period
                if self.arm is not None:
                    self.arm(self)

        self.out.mkdir(parents=True, exist_ok=True)
        result = Runner(self.config, self.platform, self.backend, self.clock, source, rate_hz=rate,
                        out_dir=self.out, clock_name=self.clock_name, on_tick=on_tick).run()
        self.summary = result.summary
        self.rows = read_telemetry(self.out / "telemetry.csv")
        return self

    def drive_states(self) -> list[str]:
        group = getattr(self.backend, "group", None)
        if group is None:
            return []
        return [d.state.name for d in group.drives.values()]


def _rogue_send(channel: str, cob_id: int, data: bytes) -> None:
    """A frame from another station on the in-process bus (not the master, not a drive)."""
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        bus.send(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))
    finally:
        bus.shutdown()


def _can_fault_result(res: Result, ls: Lockstep, node: int, codes: tuple[int, ...]) -> Result:
    period = 1.0 / ls.config.scheduler.rate_hz
    s = ls.summary
    _limits(res, ls.rows, s, ls.platform.stroke_m)
    bf = (s.get("backend_summary") or {}).get("fault")
    events = (s.get("backend_summary") or {}).get("events", [])
    quick = any("quick stop of all drives" in e for e in events)
    states = ls.drive_states()
    if bf is not None:
        res.observed = f"quick stop all; node {bf['node']} {bf['code']}: {bf['meaning']}"
    else:
        res.observed = f"no drive fault; exit {s.get('exit_code')}, stopped by {s.get('stopped_by')}"
    res.detail.append(f"drive states after the run: {', '.join(states)}")
    if ls.t_inject is not None and ls.rows and bf is not None:
        # The failing tick wrote no row: it is the one after the last row.
        res.time_to_safe_s = ls.rows[-1].t_s + period - ls.t_inject
    res.safe_state = "all six drives quick-stopped at the detecting SYNC, then disabled"
    return res.finish(**{
        "exit 1": s.get("exit_code") == EXIT_FAULT,
        f"fault on node {node}": bf is not None and bf["node"] == node,
        "code " + "/".join(f"0x{c:04X}" for c in codes):
            bf is not None and int(bf["code"], 16) in codes,
        "quick stop of all drives": quick,
        "drives disabled or in FAULT": len(states) == 6 and all(
            st in ("SWITCH_ON_DISABLED", "FAULT") for st in states),
        "injected after motion started": ls.t_inject is not None,
        **_limits_ok(res),
    })


def sc_drive_silent(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("drive-silent", "node 4 stops sending (TPDO, heartbeat, EMCY) at t = 3 s",
                 "quick stop all, node 4 0x8250 (TPDO missing), exit 1")

    def arm(ls: Lockstep) -> None:
        assert ls.tap is not None
        ls.tap.drop = lambda m: (m.arbitration_id & 0x7F) == 4
    return _can_fault_result(res, Lockstep(config, platform, out, arm=arm).run(), 4, (0x8250,))


def sc_tpdo_dropped(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("tpdo-dropped", "one TPDO1 of node 3 lost at t = 3 s",
                 "quick stop all, node 3 0x8250, exit 1")
    left = [1]

    def drop_one(m: can.Message) -> bool:
        if m.arbitration_id == 0x183 and left[0] > 0:
            left[0] -= 1
            return True
        return False

    def arm(ls: Lockstep) -> None:
        assert ls.tap is not None
        ls.tap.drop = drop_one
    ls = Lockstep(config, platform, out, arm=arm).run()
    res.detail.append(f"frames dropped: {ls.tap.dropped if ls.tap else 0}")
    r = _can_fault_result(res, ls, 3, (0x8250,))
    return r.finish(**{"exactly one frame dropped": ls.tap is not None and ls.tap.dropped == 1})


def sc_tpdo_delayed(config: Config, platform: Platform, out: Path) -> Result:
    # Wall clock: lateness needs real time (in lockstep a frame is either there or not).
    cfg = config.replace("can", tpdo_timeout_periods=0.95)
    deadline = cfg.can.tpdo_timeout_periods / cfg.scheduler.rate_hz
    delay = 1.5 * deadline
    res = Result("tpdo-delayed", f"node 2's TPDO1 delayed {delay * 1000:.0f} ms from t = 3 s "
                 f"(deadline {deadline * 1000:.0f} ms; wall clock)",
                 "quick stop all, node 2 0x8250, exit 1")

    def arm(ls: Lockstep) -> None:
        assert ls.tap is not None
        ls.tap.delay_s = delay
        ls.tap.late = lambda m: m.arbitration_id == 0x182
    ls = Lockstep(cfg, platform, out, arm=arm, clock_name="wall").run()
    if ls.tap is not None:
        res.detail.append(f"TPDOs delayed {ls.tap.delayed}, delivered late {ls.tap.released}")
    r = _can_fault_result(res, ls, 2, (0x8250,))
    return r.finish(**{"TPDO delayed, not dropped": ls.tap is not None and ls.tap.delayed >= 1
                       and ls.tap.dropped == 0,
                       "detected at or after the injection":
                           r.time_to_safe_s is not None and r.time_to_safe_s >= 0.0})


def sc_emcy(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("emcy", "EMCY 0x4310 (temperature) from node 2 at t = 3 s",
                 "quick stop all, node 2 0x4310, exit 1")

    def arm(ls: Lockstep) -> None:
        _rogue_send(ls.channel, 0x082, bytes([0x10, 0x43, 0x09, 0, 0, 0, 0, 0]))
    return _can_fault_result(res, Lockstep(config, platform, out, arm=arm).run(), 2, (0x4310,))


def sc_following_error(config: Config, platform: Platform, out: Path) -> Result:
    from firmware_proto import LeadScrewPlant
    from firmware_proto.plant import ActuatorSpec

    res = Result("following-error", "leg 5 stalled (400 N load, over the stall force) at t = 3 s",
                 "quick stop all, node 5 0x8611 (following error), exit 1")
    act = config.actuator
    plant = LeadScrewPlant(6, ActuatorSpec(stroke_m=act.stroke_m, lead_m=act.lead_m,
                                           max_speed_m_s=act.max_speed_m_s, max_force_n=act.max_force_n))

    def arm(ls: Lockstep) -> None:
        loads = [0.0] * 6
        loads[4] = 400.0
        plant.set_loads_n(loads)
    ls = Lockstep(config, platform, out, plant=plant, arm=arm).run()
    return _can_fault_result(res, ls, 5, (0x8611,))


def sc_drive_reboot(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("drive-reboot", "node 3 reset (NMT reset node) at t = 3 s: boot-up mid-run",
                 "quick stop all, node 3 0x8100 (left OPERATIONAL) or 0x8250, exit 1")

    def arm(ls: Lockstep) -> None:
        _rogue_send(ls.channel, 0x000, bytes([0x81, 3]))
    return _can_fault_result(res, Lockstep(config, platform, out, arm=arm).run(), 3, (0x8100, 0x8250))


def sc_bus_error(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("bus-error", "the master's adapter goes bus-off at t = 3 s "
                 "(python-can send raises CanOperationError)",
                 "run ends with a fault (exit 1); drives stop on their own (heartbeat consumer, 350 ms)")
    holder: list[FailingBus] = []

    def arm(ls: Lockstep) -> None:
        net = ls.backend.network
        fb = FailingBus(net.bus)
        net.bus = fb
        fb.armed = True
        holder.append(fb)
    ls = Lockstep(config, platform, out, arm=arm)
    escaped: BaseException | None = None
    try:
        ls.run()
    except Exception as exc:  # the finding: what escapes the run loop
        escaped = exc
        ls.rows = read_telemetry(out / "telemetry.csv")
    _limits(res, ls.rows, ls.summary or None, platform.stroke_m)
    drives_safe, after = _drives_left_alone(ls)
    res.safe_state = "every drive in FAULT by its heartbeat consumer (master silent), servo unpowered"
    res.time_to_safe_s = after
    if escaped is not None:
        res.observed = (f"{type(escaped).__module__}.{type(escaped).__name__} escaped the run loop "
                        f"(no summary.json, no exit code): {escaped}")
    else:
        res.observed = (f"exit {ls.summary.get('exit_code')}; "
                        + "; ".join(ls.summary.get("faults", [])[:1]))
    res.detail.append(f"send errors raised: {holder[0].send_errors if holder else 0}")
    res.detail.append("drives left alone after the master's bus died: "
                      + ("all FAULT 0x8130, pulses off" if drives_safe else "NOT all faulted"))
    return res.finish(**{
        "run ends with a reported fault (exit 1, summary written)":
            escaped is None and ls.summary.get("exit_code") == EXIT_FAULT,
        "drives reach a safe state on their own": drives_safe,
        "nothing sent outside [0, stroke]": res.max_outside_m == 0.0,
    })


def _drives_left_alone(ls: Lockstep) -> tuple[bool, float | None]:
    """Step the in-process drives on with no master (its bus is dead) until all fault."""
    group = getattr(ls.backend, "group", None)
    if group is None:
        return False, None
    group.bus = NullBus()  # the backend shut the drives' bus when it closed
    steps = 0
    while any(d.state.name != "FAULT" for d in group.drives.values()) and steps < 2000:
        group.step(0.001)
        steps += 1
    codes = [d.core.read(0x603F) for d in group.drives.values()]
    pulses = [d.core.pulse_ns for d in group.drives.values()]
    ok = all(d.state.name == "FAULT" for d in group.drives.values()) and all(p == 0 for p in pulses) \
        and all(c == 0x8130 for c in codes)
    return ok, steps * 0.001 if ok else None


def _stall_ms(text: str) -> float:
    m = re.match(r"scheduler stalled (\d+) ms", text)
    return float(m.group(1)) if m else 0.0


def sc_stall(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("stall-200ms", "the scheduler stalled 200 ms at t = 3 s (stepped clock advanced)",
                 "\"scheduler stalled\" fault, return home from the held pose, exit 1")

    def arm(ls: Lockstep) -> None:
        ls.clock.advance(0.2)
    ls = Lockstep(config, platform, out, arm=arm).run()
    s = ls.summary
    _limits(res, ls.rows, s, platform.stroke_m)
    faults = s.get("faults", [])
    stalled = [f for f in faults if f.startswith("scheduler stalled")]
    home = "at home" if _at_home(ls.rows) else "NOT at home"
    res.observed = (f"{stalled[0] if stalled else 'no stall fault'}; stopped by {s.get('stopped_by')}; "
                    f"{home} at the end; exit {s.get('exit_code')}")
    if ls.t_inject is not None and ls.rows:
        res.time_to_safe_s = ls.rows[-1].t_s - ls.t_inject
    res.safe_state = "at home (every stroke 0) and at rest, then disabled"
    states = ls.drive_states()
    return res.finish(**{
        "exit 1": s.get("exit_code") == EXIT_FAULT,
        "stopped by stall": s.get("stopped_by") == "stall",
        "stall over the 100 ms limit reported": bool(stalled) and _stall_ms(stalled[0]) > 100.0,
        "ended in the return phase at home": bool(ls.rows) and ls.rows[-1].phase == "return"
        and _at_home(ls.rows),
        "no drive fault": (s.get("backend_summary") or {}).get("fault") is None,
        "drives disabled": states == ["SWITCH_ON_DISABLED"] * 6,
        **_limits_ok(res),
    })


# -- wall-clock scenarios (the command line in a child process) --------------------------------

def _env() -> dict[str, str]:
    root = str(Path(__file__).resolve().parents[2])
    pp = os.environ.get("PYTHONPATH")
    return dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=root + (os.pathsep + pp if pp else ""))


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
        self.proc = subprocess.Popen(argv, stdout=self._o, stderr=self._e, env=_env(),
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
    _limits(res, rows, s, platform.stroke_m)
    res.exit_code = rc
    events = s.get("events", []) if s else []
    ret_i = next((i for i, r in enumerate(rows) if r.phase == "return"), None)
    checks: dict[str, bool] = {"signal sent during motion": started, "exit 4": rc == EXIT_INTERRUPTED,
                               f"stopped by {sigs[0].name}": s is not None
                               and s.get("stopped_by") == sigs[0].name,
                               **_limits_ok(res)}
    if second:
        imm = any(e.startswith("immediate disable") for e in events)
        res.observed = (f"exit {rc}; {'immediate disable' if imm else 'no immediate disable'}; "
                        f"process gone {exit_wall:.2f} s after the second signal")
        res.time_to_safe_s = exit_wall
        res.safe_state = ("second signal to the process's exit (disable voltage sent, bus closed): "
                          "wall time, an upper bound")
        checks["immediate disable"] = imm
        checks["not returned home (it stopped where it was)"] = not _at_home(rows)
    else:
        res.observed = (f"exit {rc}; " + ("; ".join(e for e in events[:1]) or "no event")
                        + f"; {'at home' if _at_home(rows) else 'NOT at home'} at the end")
        if ret_i is not None and ret_i > 0:
            res.time_to_safe_s = rows[-1].t_s - rows[ret_i - 1].t_s
        res.safe_state = ("from the last tick before the return to the last tick, at home and at rest "
                          "(the signal arrived within that first tick)")
        checks["return phase, then at home"] = ret_i is not None and _at_home(rows)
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
    _limits(res, rows, s, platform.stroke_m)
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
                                              and _at_home(rows)))
        if rc == EXIT_BACKEND and not rows:
            # Bring-up refused (the backend quick-stops on a fault during enable): nothing moved.
            safe = True
            res.observed += "; nothing moved (bring-up failed)"
            res.safe_state = "never moved"
        elif bf is not None and rows:
            res.safe_state = "quick stop at the detecting tick"
    res.safe_state = res.safe_state or "n/a: the run completed"
    limits = _limits_ok(res) if rows else {"no setpoint sent": (s or {}).get("limit_violations") == 0}
    return res.finish(**{"completed or stopped safely": safe and s is not None, **limits})


def _follow_scenario(name: str, fault: str, expected: str, out: Path, platform: Platform,
                     senders: list[tuple[float, list[str]]], duration_s: float,
                     judge: Callable[[Result, dict[str, Any], list[Row]], dict[str, bool]]) -> Result:
    res = Result(name, fault, expected)
    port = _free_udp_port()
    child = Child([*CLI, "--config", str(_wall_config(out)), "follow", f"udpin:127.0.0.1:{port}",
                   "--duration", f"{duration_s:g}", "--backend", "can", "--out", str(out), "--quiet"],
                  out)
    t0 = time.monotonic()
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for i, (at, args) in enumerate(senders):
            time.sleep(max(0.0, t0 + at - time.monotonic()))
            err = (out / f"sender{i}.stderr.txt").open("wb")
            procs.append(subprocess.Popen([sys.executable, "-m", "hil.mavlink.sender", "--connection",
                                           f"udpout:127.0.0.1:{port}", *args],
                                          stdout=subprocess.DEVNULL, stderr=err, env=_env()))
            err.close()
        rc = child.wait(duration_s + 90.0)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
            p.wait(timeout=10)
    s = child.summary()
    rows = read_telemetry(out / "telemetry.csv")
    _limits(res, rows, s, platform.stroke_m)
    res.exit_code = rc
    if s is None:
        res.observed = f"no summary (exit {rc})"
        return res.finish(summary=False)
    checks = judge(res, s, rows)
    return res.finish(**{"exit 0": rc == EXIT_OK, **checks, **_limits_ok(res)})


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
                "parked at home": _at_home(rows)}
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
                "no stall fault": not any("stalled" in x for x in s.get("faults", [])),
                "parked at home": _at_home(rows)}
    return _follow_scenario(
        "feed-flood", "MAVLink flood: 2000 samples/s (40× the normal rate) for the whole run",
        "keeps following, no stall; exit 0", out, platform,
        [(0.0, ["--duration", "14", "--rate", "2000"])], 10.0, judge)


def sc_feed_garbage(config: Config, platform: Platform, out: Path) -> Result:
    def judge(res: Result, s: dict[str, Any], rows: list[Row]) -> dict[str, bool]:
        d = s["feed"]["drops"]
        res.observed = f"exit {s.get('exit_code')}; drops {_drops(s)}; {s['feed']['loss_events']} losses"
        res.safe_state = "n/a: bad packets are dropped; it keeps following"
        return {"garbage counted": d.get("garbage", 0) > 0, "CRC errors counted": d.get("crc", 0) > 0,
                "NaN and absurd values dropped": sum(d.get(k, 0) for k in d
                                                     if k not in ("garbage", "crc")) > 0,
                "parked at home": _at_home(rows)}
    return _follow_scenario(
        "feed-garbage", "garbage, CRC errors, NaN, absurd attitude, 40 bad packets/s among the feed",
        "bad packets dropped and counted by reason; exit 0", out, platform,
        [(0.0, ["--duration", "14", "--fault", "garbage", "--fault", "crc", "--fault", "nan",
                "--fault", "absurd_attitude", "--fault-rate", "40"])], 10.0, judge)


def sc_master_killed(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("master-killed", "SIGKILL to the master (`stewart-hil run test2`, external drives "
                 "over udp_multicast) at ≥ 1 s of motion",
                 "each drive faults itself (heartbeat consumer 0x8130), servo off, legs hold")
    why = netns.problem()
    if why is not None:
        res.skipped = why
        res.observed = "skipped"
        return res
    out.mkdir(parents=True, exist_ok=True)
    cmd = (f"{netns.SETUP} && exec {sys.executable} -m hil.reliability.killpeer kill {out}")
    r = subprocess.run(["unshare", "-n", "sh", "-c", cmd], capture_output=True, text=True, env=_env(),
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
        "all 0x8130 (heartbeat consumer)": rep["error_codes"] == [0x8130] * 6,
        "servos unpowered": rep["pulse_ns"] == [0] * 6,
        "legs hold after the fault": rep["positions_end"] == rep["positions_at_fault"],
        "drives' positions within [0, stroke]": rep["min_position_seen"] >= -1e-9
        and rep["max_position_seen"] <= platform.stroke_m + 1e-9,
        "nothing sent outside [0, stroke] (rows flushed)": res.max_outside_m in (0.0, None),
    })


# -- the registry -------------------------------------------------------------------------------

Scenario = Callable[[Config, Platform, Path], Result]

SCENARIOS: dict[str, tuple[Scenario, bool]] = {  # name -> (scenario, fast lockstep)
    "drive-silent": (sc_drive_silent, True),
    "tpdo-dropped": (sc_tpdo_dropped, True),
    "tpdo-delayed": (sc_tpdo_delayed, True),
    "emcy": (sc_emcy, True),
    "following-error": (sc_following_error, True),
    "drive-reboot": (sc_drive_reboot, True),
    "bus-error": (sc_bus_error, True),
    "stall-200ms": (sc_stall, True),
    "cpu-hog": (sc_cpu_hog, False),
    "sigint": (sc_sigint, False),
    "sigterm": (sc_sigterm, False),
    "second-signal": (sc_second_signal, False),
    "feed-stop": (sc_feed_stop, False),
    "feed-flood": (sc_feed_flood, False),
    "feed-garbage": (sc_feed_garbage, False),
    "master-killed": (sc_master_killed, False),
}


def run_scenario(name: str, config: Config, platform: Platform, out: Path) -> Result:
    fn, _ = SCENARIOS[name]
    t0 = time.monotonic()
    try:
        res = fn(config, platform, out / name)
    except Exception as exc:  # a broken scenario is a failed row, not a crashed harness
        res = Result(name, "", "", observed=f"harness error: {type(exc).__name__}: {exc}")
        res.finish(ran=False)
    res.wall_s = time.monotonic() - t0
    return res


def all_ok(results: list[Result]) -> bool:
    ran = [r for r in results if r.skipped is None]
    return bool(ran) and all(r.ok for r in ran)


def fmt_time(v: float | None) -> str:
    return "n/a" if v is None else f"{v * 1000:.0f} ms" if v < 10 else f"{v:.1f} s"


def fmt_limits(r: Result) -> str:
    lv = "n/a" if r.limit_violations is None else str(r.limit_violations)
    mo = "n/a" if r.max_outside_m is None else f"{r.max_outside_m * 1000:.3g} mm"
    return f"{lv} / {mo}"


def markdown(results: list[Result]) -> str:
    lines = ["| fault | expected reaction | observed | time to safe state | limit violations / "
             "max outside [0, stroke] | ok |", "|---|---|---|---|---|---|"]
    for r in results:
        ok = "skipped: " + r.skipped if r.skipped else ("yes" if r.ok else "**NO**: " + ", ".join(
            k for k, v in r.checks.items() if not v))
        obs = r.observed.replace("|", "/")
        lines.append(f"| **{r.name}**: {r.fault} | {r.expected} | {obs} | {fmt_time(r.time_to_safe_s)} | "
                     f"{fmt_limits(r)} | {ok} |")
    return "\n".join(lines) + "\n"
