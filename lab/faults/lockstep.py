"""Fault scenarios in lockstep: the CAN faults and the injected stall, in this process.

Six in-process drives on a virtual bus, ``SteppedClock``: the same fault lands on the
same SYNC every run (see :mod:`lab.faults.harness` for the harness).
"""

from __future__ import annotations

import re
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.backends import create_backend
from hil.clock import SteppedClock, WallClock
from hil.config import Config
from hil.errors import EXIT_FAULT, EXIT_OK
from hil.geometry import Platform
from hil.testing.injectors import DriveBusTap, FailingBus, NullBus, first
from hil.testing.runs import host_held_ms
from lab.faults.base import (
    INJECT_AT_S,
    Result,
    Row,
    at_home,
    limits_ok,
    read_telemetry,
    record_limits,
)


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
        # Only a run plans: listing the scenarios (faults --help) loads no ruckig.
        from hil.motion import PlannedMotion, plan_run  # lazy: ruckig
        from hil.runloop import Runner  # lazy: ruckig
        from trajectories import library  # lazy: ruckig

        rate = self.config.scheduler.rate_hz
        traj = library.build(self.trajectory, self.config, self.platform, rate_hz=rate)

        def wrap(bus: can.BusABC) -> DriveBusTap:
            self.tap = DriveBusTap(bus)
            return self.tap

        opts: dict[str, Any] = {"interface": "virtual", "channel": self.channel, "clock": self.clock_name,
                                "drives": "inprocess", "rate_hz": rate,
                                "can_log": str(self.out / "can.log")}
        self.backend = create_backend("can", self.config, self.platform, opts, drive_bus_wrap=wrap,
                                      plant=self.plant)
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


# A wall-clock scenario runs master and drives in one process on a shared, virtualised
# host, which now and then holds the process for longer than the TPDO deadline (the soak
# measures this with its host probe: up to 46 ms). A run stopped that way *before* the
# injection has not tested the scenario: it runs again, at most this many times in all,
# and the result lists each such attempt.
WALL_ATTEMPTS = 3


def held_before_injection(ls: Lockstep) -> float | None:
    """:func:`host_held_ms` of a run that stopped before anything was injected; else None."""
    return None if ls.t_inject is not None else host_held_ms(ls.summary)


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
    record_limits(res, ls.rows, s, ls.platform.stroke_m)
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
        **limits_ok(res),
    })


def sc_drive_silent(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("drive-silent", "node 4 stops sending (TPDO, heartbeat, EMCY) at t = 3 s",
                 "quick stop all, node 4 0x8250 (TPDO missing), exit 1")

    def arm(ls: Lockstep) -> None:
        assert ls.tap is not None
        ls.tap.drop = lambda m: (m.arbitration_id & 0x7F) == 4
    return _can_fault_result(res, Lockstep(config, platform, out, arm=arm).run(), 4, (0x8250,))


def _ride_through_result(res: Result, ls: Lockstep, **more: bool) -> Result:
    """A fault the chain rides through: the run completes, nothing stops, nothing outside."""
    s = ls.summary
    b = s.get("backend_summary") or {}
    record_limits(res, ls.rows, s, ls.platform.stroke_m)
    res.observed = (f"exit {s.get('exit_code')}; TPDOs missing {b.get('tpdo_missing')}, late "
                    f"{b.get('tpdo_late')}; stale ticks {s.get('stale_ticks')}; "
                    + ("no fault" if not s.get("faults") else f"fault: {s['faults'][0]}"))
    res.safe_state = "none needed: the legs had fresh setpoints every tick; stale readings skipped"
    return res.finish(**{"exit 0": s.get("exit_code") == EXIT_OK, "no fault": not s.get("faults"),
                         "injected after motion started": ls.t_inject is not None,
                         **more, **limits_ok(res)})


def sc_tpdo_dropped(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("tpdo-dropped", "one TPDO1 of node 3 lost at t = 3 s",
                 "one stale tick for leg 3, counted; the run goes on, exit 0")

    def arm(ls: Lockstep) -> None:
        assert ls.tap is not None
        ls.tap.drop = first(1, lambda m: m.arbitration_id == 0x183)
    ls = Lockstep(config, platform, out, arm=arm).run()
    res.detail.append(f"frames dropped: {ls.tap.dropped if ls.tap else 0}")
    b = ls.summary.get("backend_summary") or {}
    return _ride_through_result(res, ls, **{
        "exactly one frame dropped": ls.tap is not None and ls.tap.dropped == 1,
        "counted: one missing, one stale tick": b.get("tpdo_missing") == 1
        and ls.summary.get("stale_ticks") == 1})


def sc_tpdo_delayed(config: Config, platform: Platform, out: Path) -> Result:
    # Wall clock: lateness needs real time (in lockstep a frame is either there or not).
    cfg = config.replace("can", tpdo_timeout_periods=0.5)
    period = 1.0 / cfg.scheduler.rate_hz
    deadline = cfg.can.tpdo_timeout_periods * period
    # Past the master's wait (half a period) by a fifth of a period, and that much
    # again plus more short of the next SYNC: a timer on a busy host fires late, never
    # early, and at 0.75 of a period (5 ms of slack) a host running four busy processes
    # on two CPUs pushed nine of them past the SYNC and tripped the leaky counter.
    delay = 0.6 * period
    res = Result("tpdo-delayed", f"node 2's TPDO1 {delay * 1000:.0f} ms after each SYNC from t = 3 s "
                 f"(the master waits {deadline * 1000:.0f} ms; the next SYNC is at "
                 f"{period * 1000:.0f} ms; wall clock)",
                 "late answers are data, counted late (the master waits out the period for a "
                 "straggler stamped past its wait); no stop, exit 0")

    def arm(ls: Lockstep) -> None:
        assert ls.tap is not None
        ls.tap.delay_s = delay
        ls.tap.late = lambda m: m.arbitration_id == 0x182
    ls = Lockstep(cfg, platform, out, arm=arm, clock_name="wall").run()
    if ls.tap is not None:
        res.detail.append(f"TPDOs delayed {ls.tap.delayed}, delivered late {ls.tap.released}")
    b = ls.summary.get("backend_summary") or {}
    delayed = ls.tap.delayed if ls.tap is not None else 0
    # A timer on a busy host may fire past the next SYNC now and then: a miss, ridden through.
    return _ride_through_result(res, ls, **{
        "TPDOs delayed, not dropped": delayed >= 50 and ls.tap is not None and ls.tap.dropped == 0,
        # How many are late and how many (past the next SYNC) missing depends on the host.
        "late answers counted as late": int(b.get("tpdo_late", 0)) > 0})


def sc_emcy(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("emcy", "EMCY 0x4310 (temperature) from node 2 at t = 3 s",
                 "quick stop all, node 2 0x4310, exit 1")

    def arm(ls: Lockstep) -> None:
        _rogue_send(ls.channel, 0x082, bytes([0x10, 0x43, 0x09, 0, 0, 0, 0, 0]))
    return _can_fault_result(res, Lockstep(config, platform, out, arm=arm).run(), 2, (0x4310,))


def sc_following_error(config: Config, platform: Platform, out: Path) -> Result:
    from firmware_proto import LeadScrewPlant  # lazy: drive-core, this scenario's own plant
    from firmware_proto.plant import ActuatorSpec  # lazy: drive-core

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


def _with_failing_adapter(config: Config, platform: Platform, out: Path, *, fail_send: bool,
                          fail_recv: bool = False
                          ) -> tuple[Lockstep, BaseException | None, FailingBus | None]:
    """Run test2 with the master's own bus swapped at the injection tick for a FailingBus
    (there is no option for it: only the drives' bus can be wrapped); what escaped, if
    anything, and the FailingBus."""
    holder: list[FailingBus] = []

    def arm(ls: Lockstep) -> None:
        net = ls.backend.network
        fb = FailingBus(net.bus, fail_recv=fail_recv, fail_send=fail_send)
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
    return ls, escaped, holder[0] if holder else None


def sc_bus_error(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("bus-error", "the master's adapter goes bus-off at t = 3 s "
                 "(python-can send raises CanOperationError)",
                 "run ends with a fault (exit 1); drives stop on their own (heartbeat consumer, 350 ms)")
    ls, escaped, fb = _with_failing_adapter(config, platform, out, fail_send=True)
    record_limits(res, ls.rows, ls.summary or None, platform.stroke_m)
    drives_safe, after = _drives_left_alone(ls)
    res.safe_state = ("every drive in FAULT by its own watch (master silent: RPDO time-out or heartbeat "
                      "consumer), servo unpowered")
    res.time_to_safe_s = after
    if escaped is not None:
        res.observed = (f"{type(escaped).__module__}.{type(escaped).__name__} escaped the run loop "
                        f"(no summary.json, no exit code): {escaped}")
    else:
        res.observed = (f"exit {ls.summary.get('exit_code')}; "
                        + "; ".join(ls.summary.get("faults", [])[:1]))
    res.detail.append(f"send errors raised: {fb.send_errors if fb else 0}")
    res.detail.append("drives left alone after the master's bus died: "
                      + ("all FAULT (0x8250 RPDO time-out / 0x8130 heartbeat), pulses off" if drives_safe
                         else "NOT all faulted"))
    records = ls.summary.get("fault_records", []) if ls.summary else []
    return res.finish(**{
        "run ends with a reported fault (exit 1, summary written)":
            escaped is None and ls.summary.get("exit_code") == EXIT_FAULT,
        "the fault is the adapter's send (0x8100)":
            bool(records) and records[0].get("code") == 0x8100 and records[0].get("link") == "send",
        "drives reach a safe state on their own": drives_safe,
        "nothing sent outside [0, stroke]": res.max_outside_m == 0.0,
    })


def sc_bus_error_recv(config: Config, platform: Platform, out: Path) -> Result:
    res = Result("bus-error-recv", "the master's adapter stops receiving at t = 3 s "
                 "(python-can recv raises CanOperationError; send still works)",
                 "run ends with a fault (exit 1) naming the receive error; the quick stop still "
                 "goes out to all six; then, master silent, every drive FAULT on its own (0x8250 "
                 "RPDO time-out or 0x8130 heartbeat)")
    ls, escaped, fb = _with_failing_adapter(config, platform, out, fail_send=False, fail_recv=True)
    record_limits(res, ls.rows, ls.summary or None, platform.stroke_m)
    faults = list(ls.summary.get("faults", [])) if escaped is None else []
    records = list(ls.summary.get("fault_records", [])) if escaped is None else []
    stopped = ls.drive_states()  # before the harness steps them on alone
    drives_safe, after = _drives_left_alone(ls)
    period = 1.0 / config.scheduler.rate_hz
    if ls.t_inject is not None and ls.rows:
        res.time_to_safe_s = ls.rows[-1].t_s + period - ls.t_inject
    res.safe_state = "all six quick-stopped by the master, then FAULT by their own watch"
    res.observed = (f"{type(escaped).__name__} escaped the run loop: {escaped}" if escaped is not None
                    else f"exit {ls.summary.get('exit_code')}; " + "; ".join(faults[:1]))
    res.detail.append(f"receive errors raised: {fb.recv_errors if fb else 0}")
    res.detail.append(f"drive states after the run: {', '.join(stopped)}")
    if after is not None:
        res.detail.append(f"then FAULT on their own after {1000 * after:.0f} ms")
    return res.finish(**{
        "run ends with a reported fault (exit 1, summary written)":
            escaped is None and ls.summary.get("exit_code") == EXIT_FAULT,
        "the fault names the adapter's receive error (0x8100)":
            bool(records) and records[0].get("code") == 0x8100 and records[0].get("link") == "receive",
        "quick stop reached all six": len(stopped) == 6 and all(
            st in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED") for st in stopped),
        "drives reach a safe state on their own": drives_safe,
        "nothing sent outside [0, stroke]": res.max_outside_m == 0.0,
    })


# A drive left without a master stops by its own watch: the RPDO time-out the master set at
# bring-up (0x8250, after 200 ms) comes before the heartbeat consumer (0x8130, 350 ms).
DRIVE_WATCH_CODES = (0x8250, 0x8130)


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
        and all(c in DRIVE_WATCH_CODES for c in codes)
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
    record_limits(res, ls.rows, s, platform.stroke_m)
    stalled = [r["text"] for r in s.get("fault_records", []) if r.get("kind") == "stall"]
    home = "at home" if at_home(ls.rows) else "NOT at home"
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
        and at_home(ls.rows),
        "no drive fault": (s.get("backend_summary") or {}).get("fault") is None,
        "drives disabled": states == ["SWITCH_ON_DISABLED"] * 6,
        **limits_ok(res),
    })


# -- wall-clock scenarios (the command line in a child process) --------------------------------

