"""``CanBackend``: six CiA 402 drives in CSP mode, one SYNC per scheduler tick.

connect: open the bus (any python-can interface, by configuration alone), start
the in-process virtual drives if asked, bring every drive up by SDO (see
:mod:`hil.canmaster.bringup`). enable: walk the 402 state machine to
OPERATION ENABLED with the targets at the actual positions, then hold there for
``ramp_in_s`` (:mod:`hil.canmaster.power`) before following the command. write: one cycle (six RPDOs, then
SYNC, then six TPDOs). A fault of any kind quick-stops all six drives before
:class:`DriveFault` is raised. disable: disable voltage, heartbeat consumers
off, NMT stop. The master produces its heartbeat all along; a master that dies
leaves the drives to their heartbeat consumers, which stop them.

Options: :class:`CanOptions`. Test hooks come by the constructor: ``plant`` (a
firmware_proto Plant for the in-process drives) and ``drive_bus_wrap`` (a callable
around the drives' bus, to lose or delay frames).
"""

from __future__ import annotations

import contextlib
import logging
import math
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import can
import canopen
import numpy as np

from hil.backends.base import Backend, Feedback, Setpoint, State, option_flag, option_number, options_from
from hil.canmaster import bringup, busload, frames, power
from hil.canmaster import objects as od
from hil.canmaster.bus import (
    MasterNetwork,
    TrafficLog,
    bitrate_note,
    check_log_path,
    open_bus,
    resolve_settings,
)
from hil.canmaster.cycle import CODE_COMMUNICATION, Cycle, CycleFault
from hil.canmaster.heartbeat import MasterHeartbeat
from hil.canmaster.localdrives import LocalDrives, latency_s
from hil.canmaster.lockstep import LockstepBus
from hil.canmaster.plan import Identity
from hil.canmaster.units import OWN_UNITS, LegUnits
from hil.canmaster.watch import TpdoPolicy
from hil.config import Config
from hil.errors import BackendError, DriveFault, InputError
from hil.geometry import Platform
from hil.kinematics import forward_kinematics_result
from hil.workspace import check_pose

log = logging.getLogger(__name__)

_SWITCH_INTERVAL_S = 0.0002
_DRAIN_LIMIT = 256  # frames taken at most before a tick: a flood must not hold the cycle


@dataclass(frozen=True)
class CanOptions:
    """The ``can`` backend's options (the command line's ``--interface``, ``--drives``...)."""

    interface: str | None = None  # None: python-can's config, then [can]
    channel: str | None = None
    bitrate: int | str | None = None
    can_opts: Mapping[str, Any] | None = None  # --can-opt KEY=VALUE, passed to python-can
    can_log: str | None = None  # FILE: .asc, .blf, .log
    drives: str | None = None  # "inprocess" | "external"; None: in-process on the virtual bus
    twin: bool = False  # the drives move the PyBullet twin
    gui: bool = False  # with the twin: PyBullet's window (needs a display)
    snapshot_dir: str | None = None  # with the twin: twin_start.png, twin_end.png
    clock: str = "wall"  # "sim": lockstep, the backend steps the in-process drives
    rate_hz: float | None = None  # the run's tick rate; None: [scheduler] rate_hz
    start_stroke_m: tuple[float, ...] | None = None  # where the in-process drives start
    beyond_bus_budget: bool = False  # the software bench: past what a real bus carries
    peer_in_process: bool = False  # external drives that share this process (virtual bus)

    def __post_init__(self) -> None:
        for key in ("twin", "gui", "beyond_bus_budget", "peer_in_process"):
            object.__setattr__(self, key, option_flag("can", key, getattr(self, key)))
        if self.clock not in ("wall", "sim"):
            raise InputError(f"can: clock {self.clock!r}: must be wall or sim")
        if self.drives is not None and self.drives not in ("inprocess", "external"):
            raise InputError(f"can: --drives {self.drives!r}: must be inprocess or external")
        if self.rate_hz is not None:
            object.__setattr__(self, "rate_hz", option_number("can", "rate_hz", self.rate_hz))
        if self.start_stroke_m is not None:
            object.__setattr__(self, "start_stroke_m", tuple(float(v) for v in self.start_stroke_m))

    def bus(self) -> dict[str, Any]:
        """What :func:`resolve_settings` reads."""
        return {"interface": self.interface, "channel": self.channel, "bitrate": self.bitrate,
                "can_opts": self.can_opts}


def condense(missing: dict[str, list[int]]) -> list[str]:
    """Bring-up's warnings, one line per set of nodes: the objects absent, then the rest."""
    absent: dict[tuple[int, ...], list[str]] = {}
    other: list[str] = []
    for what, ns in missing.items():
        key, _, rest = what.partition(" (")
        if rest.endswith("not in this drive: optional, skipped") or "not in this drive" in rest:
            absent.setdefault(tuple(ns), []).append(key)
        else:
            other.append(f"node{'s' if len(ns) > 1 else ''} {', '.join(map(str, ns))}: {what}")
    lines = [f"node{'s' if len(ns) > 1 else ''} {', '.join(map(str, ns))}: optional "
             f"{', '.join(keys)} not in the drive: skipped (what each is for: summary.json "
             "warnings_detail)"
             for ns, keys in absent.items()]
    return lines + other


class CanBackend(Backend):
    name = "can"

    def __init__(self, config: Config, platform: Platform,
                 options: Mapping[str, Any] | CanOptions = CanOptions(), *,
                 plant: Any = None, drive_bus_wrap: Callable[[can.BusABC], Any] | None = None) -> None:
        self.config = config
        self.platform = platform
        self.cfg = config.can
        self.options = opts = options_from(CanOptions, self.name, options)
        self._plant_hook = plant
        self._drive_bus_wrap = drive_bus_wrap
        self.settings = resolve_settings(self.cfg, opts.bus())
        clock = opts.clock
        drives = opts.drives or ("inprocess" if self.settings.interface == "virtual" else "external")
        # With external drives, --twin says they move the twin (stewart-hil servos --twin):
        # the master cannot see it, but the legs' lag behind a command depends on it.
        self.twin = opts.twin
        if drives == "external" and clock == "sim":
            raise InputError("can: --clock sim steps the drives itself: it needs --drives inprocess")
        if (drives == "external" and self.settings.interface == "virtual"
                and not opts.peer_in_process):
            raise InputError("can: the virtual interface is in-process only; external drives need "
                             "udp_multicast, socketcan or a real adapter")
        self.gui = opts.gui
        if self.gui and not self.twin:
            raise InputError("can: --gui shows the twin: it needs --twin")
        self.snapshot_dir = opts.snapshot_dir if self.twin else None
        if drives == "external" and (self.gui or self.snapshot_dir):
            raise InputError("can: --gui and --snapshot show the twin in this process; with "
                             "--drives external it runs in the drives' (stewart-hil servos --twin)")
        self.drives = drives
        # Each leg's drive in its own units ([[can.drive]]; this project's by default).
        self._units: dict[int, LegUnits] = {n: self.cfg.units_of(i) for i, n in enumerate(self.cfg.node_ids)}
        self._homing: dict[int, float] = {d.node_id: d.homing_timeout_s for d in self.cfg.drive
                                          if d.homing == "cia402"}
        if drives == "inprocess" and (self._homing or any(u != OWN_UNITS for u in self._units.values())):
            raise InputError("can: the in-process drives are this project's (1 count = 1 um, "
                             "absolute): a [[can.drive]] table with other units or homing describes "
                             "drives of your own; use --drives external")
        self.lockstep = clock == "sim"
        self.clock_name = clock
        self.log_path = check_log_path(opts.can_log) if opts.can_log else None
        self._rate_hz = opts.rate_hz
        self.ids = list(self.cfg.node_ids)
        self.legs = len(self.ids)
        self.network: MasterNetwork | None = None
        self.cycle: Cycle | None = None
        self.local: LocalDrives | None = None  # the drives, when they are in-process
        self._heartbeat: MasterHeartbeat | None = None
        self._switch_interval: float | None = None
        self._log: TrafficLog | None = None
        self._enable_counts: dict[int, int] = {}
        self._sent: dict[int, int] = {}
        self._ramping = False
        self._t_s = 0.0
        self._fault: CycleFault | None = None
        self._events: list[str] = []
        self._bringup_s: float | None = None
        self._device_types: dict[int, int] = {}
        self._identities: dict[int, Identity] = {}
        self._warnings: list[str] = []
        self._warning_detail: list[str] = []
        self._homed_s: float | None = None
        self._first_t: float | None = None
        self._last_t: float | None = None
        self._writes = 0
        self._final: dict[str, Any] | None = None

    @property
    def group(self) -> Any:
        """The in-process drives' ``firmware_proto.DriveGroup``, or None."""
        return self.local.group if self.local is not None else None

    @property
    def plant(self) -> Any:
        """What the in-process drives move, or None."""
        return self.local.plant if self.local is not None else None

    # -- the tick period ------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        rate = self._rate_hz or self.config.scheduler.rate_hz
        return 1.0 / rate

    def latency_s(self, period_s: float) -> float:
        """See :func:`hil.canmaster.localdrives.latency_s`; external drives are taken to
        move the lead-screw model's servo."""
        # Its cycle, its drives' time-outs and the bus budget follow the backend's own rate.
        self._require_period(period_s, self.period_s)
        if self.cfg.drive_lag_s is not None:
            return period_s + float(self.cfg.drive_lag_s)  # the user's drives, as measured
        plant = self.plant if self.plant is not None else self._plant_hook
        return latency_s(self.config, plant, self.twin, period_s)

    def budget(self) -> busload.BusBudget:
        return busload.budget(1.0 / self.period_s, self.settings.bitrate, n_drives=len(self.ids),
                              heartbeat_period_s=self.cfg.heartbeat_period_s, limit=self.cfg.max_bus_load)

    # -- lifecycle ----------------------------------------------------------------------------
    def _connect(self) -> None:
        b = self.budget()
        # The software bench measures the master beyond what a real bus could carry (the
        # virtual bus has no bit rate); it says so in its figures.
        if not b.ok and not self.options.beyond_bus_budget:
            raise InputError(f"can: rate refused: {b.line()}")
        step = self.config.actuator.max_speed_m_s * self.period_s
        if step >= self.cfg.following_error_window_m:
            # The drive refuses (faults on) a setpoint further from the last than its window.
            raise InputError(f"can: rate refused: a leg at top speed moves {1000 * step:.1f} mm per tick "
                             f"at {1 / self.period_s:g} Hz, not less than the following error window "
                             f"({1000 * self.cfg.following_error_window_m:g} mm, "
                             "[can] following_error_window_m)")
        t0 = time.monotonic()
        # On any exception the base class closes what was opened.
        self._open()
        assert self.network is not None and self.cycle is not None
        bringup.wait_for_bootup(self.network, self.cycle, self.cfg.bootup_timeout_s)
        if self.lockstep:
            # A drive samples its position in its own cycle: give the in-process ones one
            # tick of time since boot-up (real ones have been running), or 0x6064 is stale.
            self.cycle.wait_for(lambda: False, self.period_s)
        note = bitrate_note(self.settings)
        if note:
            self._warnings.append(note)
        self._configure_all()
        bringup.start_nodes(self.network, self.cycle,
                            max(1.0, 3 * self.cfg.heartbeat_period_s + self.cfg.sdo_timeout_s))
        self.cycle.watch_heartbeat_state = True
        if self.lockstep_bus is not None:
            self.lockstep_bus.answer_sends = False  # from here on the cycle steps the drives itself
        self._bringup_s = time.monotonic() - t0

    def _configure_all(self) -> None:
        """Identity, then each drive's plan; targets at the actual positions, checked."""
        assert self.network is not None and self.cycle is not None
        cycle = self.cycle
        nodes = self._nodes()
        for n in self.ids:
            ident = bringup.read_identity(nodes[n], homing=n in self._homing)
            self._identities[n] = ident
            self._device_types[n] = ident.device_type
        missing: dict[str, list[int]] = {}
        for leg, n in enumerate(self.ids):
            entry = self.cfg.drive[leg] if self.cfg.drive else None
            if entry is not None and entry.dcf:
                bringup.apply_dcf(self.network, nodes[n], entry.dcf, self.cfg.sdo_timeout_s)
            done = bringup.configure(nodes[n], bringup.leg_plan(self.config, leg, self.period_s),
                                     self._identities[n], state_timeout_s=self.cfg.state_timeout_s,
                                     now=cycle.now, pause=self._pause)
            if not done.guarded and not self.cfg.accept_unguarded_drives:
                raise BackendError(bringup.unguarded_refusal(done))
            if not done.guarded:
                self._warnings.append(f"node {n}: accepted without a way to stop by itself if the "
                                      "master is lost ([can] accept_unguarded_drives)")
            for w in done.warnings:
                # One line per object over all the nodes that lack it, not one per node.
                missing.setdefault(w.split(": ", 1)[1], []).append(n)
            actual = done.actual_counts
            target = actual if n in self._homing else self._fit(n, actual)
            self._enable_counts[n] = target
            bringup.sdo_write(nodes[n], od.TARGET_POSITION, 0, target, 4, signed=True)  # target = actual
        self._warnings += condense(missing)
        self._warning_detail = [f"node{'s' if len(ns) > 1 else ''} {', '.join(map(str, ns))}: {what}"
                                for what, ns in missing.items()]
        if not self._homing:
            self._check_pose(self._enable_counts)

    def _pause(self, dt_s: float) -> None:
        assert self.cycle is not None
        self.cycle.wait_for(lambda: False, dt_s)

    def _fit(self, node: int, counts: int) -> int:
        """A reported position as the target to hold it at: inside the stroke, else refused."""
        return bringup.enable_target(self.ids.index(node) + 1, node, counts, self._units[node],
                                     self.config.actuator.stroke_m)

    def stroke_of(self, node: int, counts: int) -> float:
        """A drive's count as the stroke (m) of its leg."""
        return self._units[node].stroke_m(counts)

    def _check_pose(self, counts: dict[int, int]) -> None:
        """The six legs where the drives say they are must close the platform inside the
        workspace: a drive table of the wrong polarity or offset shows here, before anything moves."""
        strokes = np.array([self.stroke_of(n, counts[n]) for n in self.ids])
        text = ", ".join(f"{1000 * s:.1f}" for s in strokes)
        res = forward_kinematics_result(self.platform, self.platform.home_leg_m + strokes)
        if not res.converged:
            raise BackendError(f"can: the drives report strokes [{text}] mm: no pose closes the platform "
                               "with these legs: not enabled (check each [[can.drive]]'s polarity and "
                               "offset_counts)")
        bad = check_pose(self.platform, res.pose)
        if bad:
            raise BackendError(f"can: the drives report strokes [{text}] mm: a pose outside the "
                               f"workspace ({bad[0].describe()}): not enabled")

    def _nodes(self) -> dict[int, canopen.RemoteNode]:
        assert self.network is not None
        return {n: self.network.nodes[n] for n in self.ids}  # type: ignore[misc]

    def _open(self) -> None:
        s = self.settings
        if self.log_path is not None:
            self._log = TrafficLog(self.log_path,
                                   clock=self._drive_time if self.lockstep else None)
        bus: can.BusABC = open_bus(s)
        if self.drives == "inprocess":
            self.local = LocalDrives(
                self.config, self.platform, self.settings, self.ids, twin=self.twin, gui=self.gui,
                snapshot_dir=self.snapshot_dir, plant=self._plant_hook,
                start_stroke_m=self.options.start_stroke_m, bus_wrap=self._drive_bus_wrap)
        if self.lockstep:
            # One thread: the cycle lets the drives' time pass on the bus and drains it; until
            # the run, every frame sent (SDO, NMT) is answered at once, so the bring-up takes
            # no wall time and leaves the drives in the same state every run.
            assert self.local is not None
            bus = LockstepBus(bus, self.local)
        self.network = net = MasterNetwork(bus, self._log)
        nodes: dict[int, canopen.RemoteNode] = {}
        for n in self.ids:
            # No dictionary: every transfer is raw bytes packed here, so the master needs
            # nothing from the drive's EDS and works with any CiA 402 drive.
            node = canopen.RemoteNode(n, canopen.ObjectDictionary())  # type: ignore[no-untyped-call]
            node.sdo.RESPONSE_TIMEOUT = self.cfg.sdo_timeout_s
            net.add_node(node)
            nodes[n] = node
        tpdo_timeout = self.cfg.tpdo_timeout_periods * self.period_s
        policy = TpdoPolicy(self.cfg.tpdo_miss_cycles, self.cfg.tpdo_miss_weight, self.cfg.tpdo_leak_limit,
                            self.cfg.feedback_max_age_s)
        self.cycle = Cycle(net, nodes, self.period_s, master_id=self.cfg.master_node_id,
                           heartbeat_period_s=self.cfg.heartbeat_period_s,
                           heartbeat_timeout_s=self.cfg.heartbeat_timeout_s,
                           tpdo_timeout_s=tpdo_timeout, policy=policy)
        for n in self.ids:
            self.cycle.target_limits[n] = self._units[n].span(0.0, self.config.actuator.stroke_m)
        if self.lockstep:
            return
        if self.group is not None and self._switch_interval is None:
            # Master, receiver and drives share one interpreter: at CPython's default 5 ms
            # switch interval a busy thread holds the others' replies back by milliseconds.
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(_SWITCH_INTERVAL_S)
        net.start()
        if self.local is not None:
            self.local.start(self.period_s)
        self._heartbeat = MasterHeartbeat(self.cycle, self.cfg.heartbeat_period_s)
        self._heartbeat.start()

    def _drive_time(self) -> float:
        """Lockstep: the drives' simulated time, which stamps the CAN log."""
        return self.local.time_s if self.local is not None else 0.0

    # -- enable ---------------------------------------------------------------------------------
    @property
    def lockstep_bus(self) -> LockstepBus | None:
        """The master's bus in lockstep (the network's), else None."""
        return self.network.lockstep if self.network is not None else None

    def _need_cycle(self) -> Cycle:
        if self.cycle is None:
            raise BackendError(f"can: not connected (state {self.state.value})")
        return self.cycle

    def _pacer(self) -> power.Pace:
        """Wall clock: each call waits for the next of the bring-up's own cycles, one
        period after the last (lockstep: the cycle itself steps time)."""
        deadline = time.perf_counter()

        def pace() -> None:
            nonlocal deadline
            deadline += self.period_s
            if not self.lockstep:
                left = deadline - time.perf_counter()
                if left > 0:
                    time.sleep(left)
        return pace

    def _enable(self) -> Feedback:
        cycle = self._need_cycle()
        pace = self._pacer()
        try:
            power.walk_to_enabled(cycle, self.ids, [self._enable_counts[n] for n in self.ids],
                                  pace, self._events, self._fit, self.cfg.state_timeout_s,
                                  unreferenced=set(self._homing))
            cycle.watch_emcy = True
            if self._homing:
                self._home_and_switch(cycle, pace)
            held = power.hold_enabled(cycle, self.ids, math.ceil(self.cfg.ramp_in_s / self.period_s),
                                      pace, self._fit)
        except CycleFault as fault:
            self._quick_stop(fault)
            raise BackendError(f"can: during enable: node {fault.node}: fault 0x{fault.code:04X} "
                               f"({fault.meaning})") from None
        self._sent = dict(zip(self.ids, held, strict=True))
        self._ramping = True
        self._receive_in_cycle(True)
        self._twin_snapshot("start")
        # The legs are held still here: a node that missed the hold's last SYNC is where its
        # answer one tick before said (the run's start pose needs all six; a stale leg at
        # enable, seen beside two busy loops in the emulated vcan VM, gave "no pose").
        return self._feedback(self._t_s, held=True)

    def idle_limit_s(self) -> float | None:
        """The drives' RPDO time-out set at bring-up (lockstep: time waits for the master)."""
        if self.lockstep or self.cfg.rpdo_timeout_periods <= 0:
            return None
        return float(self.cfg.rpdo_timeout_periods) * self.period_s

    def _home_and_switch(self, cycle: Cycle, pace: power.Pace) -> None:
        """CiA 402 homing of the drives that need it (the others held where they are), then
        each back to CSP, its mode read back, held at the position homing left it at: which
        must be in the stroke, and the six a pose in the workspace."""
        t0 = cycle.now()
        held = [cycle.last[n].position_counts if n in self._homing
                else self._fit(n, cycle.last[n].position_counts) for n in self.ids]
        power.home(cycle, self.ids, self._homing, held, pace)
        nodes = self._nodes()
        with self._sdo_in_cycle():
            for n in self._homing:
                bringup.sdo_write(nodes[n], od.MODES_OF_OPERATION, 0, od.MODE_CSP, 1, signed=True)
        end = cycle.now() + self.cfg.state_timeout_s
        pending = set(self._homing)
        while pending:
            # Cycles go on meanwhile: a drive watching its RPDOs must not time out.
            targets = [cycle.last[n].position_counts for n in self.ids]
            cycle.exchange([od.CW_ENABLE_OPERATION] * len(self.ids), targets, check="enable")
            with self._sdo_in_cycle():
                pending = {n for n in pending
                           if bringup.sdo_read(nodes[n], od.MODES_DISPLAY, 0, 1, signed=True) != od.MODE_CSP}
            if pending and cycle.now() > end:
                raise BackendError(f"can: node(s) {', '.join(map(str, sorted(pending)))}: not back in CSP "
                                   f"after homing within {self.cfg.state_timeout_s:g} s (0x6061)")
            pace()
        self._check_pose({n: self._fit(n, cycle.last[n].position_counts) for n in self.ids})
        self._homed_s = cycle.now() - t0
        self._events.append(f"homed node(s) {', '.join(map(str, self._homing))} in {self._homed_s:.2f} s")

    @contextlib.contextmanager
    def _sdo_in_cycle(self) -> Iterator[None]:
        """SDO transfers between cycles: in lockstep the drives must answer each at once."""
        ls = self.lockstep_bus
        if ls is None:
            yield
            return
        ls.answer_sends = True
        try:
            yield
        finally:
            ls.answer_sends = False

    def _twin_snapshot(self, tag: str) -> None:
        if self.local is not None:
            self.local.snapshot(tag)

    # -- the run ---------------------------------------------------------------------------------
    def _write(self, setpoint: Setpoint) -> None:
        cycle = self._need_cycle()
        wanted = [self._units[n].counts(v) for n, v in zip(self.ids, setpoint.stroke_m, strict=True)]
        targets = self._ramp(wanted)
        self._t_s = setpoint.t_s
        if self._first_t is None:
            self._first_t = setpoint.t_s
        self._last_t = setpoint.t_s
        self._writes += 1
        try:
            cycle.exchange([od.CW_ENABLE_OPERATION] * len(self.ids), targets)
        except CycleFault as fault:
            self._quick_stop(fault)
            raise DriveFault(fault.node, fault.code, fault.meaning) from None
        except can.CanError as exc:
            # The adapter itself failed (bus-off, a send or receive error): try the quick
            # stop anyway; if it cannot go out, the drives' heartbeat consumers stop them.
            lost = CycleFault(self.cfg.master_node_id, CODE_COMMUNICATION,
                              f"CAN adapter error ({type(exc).__name__}: {exc})")
            # Which way failed, before the quick stop tries the adapter again.
            net = self.network
            link = "receive" if net is not None and net.receive_error is exc else "send"
            self._quick_stop(lost)
            raise DriveFault(lost.node, lost.code, lost.meaning, link=link) from None

    def _ramp(self, wanted: list[int]) -> list[int]:
        """Ramp in: until the command is reached once, move towards it at top leg speed."""
        if not self._ramping:
            self._sent = dict(zip(self.ids, wanted, strict=True))
            return wanted
        out = []
        for n, w in zip(self.ids, wanted, strict=True):
            step = self._units[n].distance(self.config.actuator.max_speed_m_s * self.period_s)
            prev = self._sent[n]
            out.append(prev + max(-step, min(step, w - prev)))
        self._sent = dict(zip(self.ids, out, strict=True))
        if out == wanted:
            self._ramping = False
        return out

    def _read(self, t_s: float) -> Feedback:
        return self._feedback(t_s)

    def _feedback(self, t_s: float, *, held: bool = False) -> Feedback:
        cycle = self._need_cycle()
        # A leg whose drive did not answer this SYNC has no fresh reading: NaN, never the old one
        # as if it were new (FK and the tracking error skip the tick; telemetry counts it).
        stale = set() if held else cycle.stale
        strokes = tuple(self.stroke_of(n, cycle.last[n].position_counts)
                        if n in cycle.last and n not in stale else math.nan for n in self.ids)
        extra: dict[str, float] = {"tpdo_wait_max_ms": 1000.0 * cycle.stats.wait_max_s,
                                   "stale_legs": float(len(stale))}
        forces: tuple[float | None, ...] | None = None
        pose: tuple[float, ...] | None = None
        reading = getattr(self.plant, "reading", None)
        if reading is not None:
            forces, pose = reading.forces_n, reading.pose
            extra["constraint_gap_m"] = reading.constraint_gap_m
        return Feedback(t_s, strokes, forces, pose, cycle.statuses(), extra)

    def _quick_stop(self, fault: CycleFault) -> None:
        self._fault = self._fault or fault
        self._events.append(f"quick stop of all drives: node {fault.node} 0x{fault.code:04X} {fault.meaning}")
        if self.cycle is not None:
            try:
                self.cycle.quick_stop()
            except (can.CanError, BackendError) as exc:
                self._events.append(f"quick stop could not be sent: {exc}")
        self._faulted()

    # -- shutdown --------------------------------------------------------------------------------
    def _receive_in_cycle(self, on: bool) -> None:
        """Wall clock: the run's cycle receives its answers in its own thread (on), or
        canopen's notifier thread does (off: bring-up and shutdown, whose SDO transfers
        wait on it). The notifier stops within its 50 ms cycle, between enable and the
        run; frames meanwhile wait in the interface's queue."""
        net, cycle = self.network, self.cycle
        if self.lockstep or net is None or cycle is None or cycle.receiving_here == on:
            return
        if on:
            net.stop_notifier()
            cycle.receive_here(True, _DRAIN_LIMIT)
        else:
            cycle.receive_here(False)
            net.start_notifier()

    def _disable(self, was: State) -> None:
        cycle = self.cycle
        if cycle is None:
            return
        self._receive_in_cycle(False)
        try:
            if was is not State.CONNECTED:
                power.walk_to_disabled(cycle, self.ids, cycle.hold_targets(), self._pacer())
            assert self.network is not None
            if self.lockstep_bus is not None:
                self.lockstep_bus.answer_sends = True
            if self._fault is None:
                bringup.release_consumers(self._nodes())
            for n in self.ids:
                self.network.send_frame(frames.nmt(od.NMT_STOP, n))
            self._events.append("disabled (disable voltage), NMT stop")
        except (can.CanError, BackendError) as exc:
            self._events.append(f"disable incomplete: {exc}")
            raise BackendError(f"can: disable: {exc}") from None
        self._twin_snapshot("end")  # the drives are down: the legs stay where they are

    def _close(self) -> None:
        if self._heartbeat is not None:
            self._heartbeat.stop()
        if self.local is not None:
            self.local.stop()
        self._final = self._summary_now()
        if self.network is not None:
            self.network.close()
            self.network = None
        if self.local is not None:
            self.local.close()
        if self._log is not None:
            self._log.stop()
        if self._switch_interval is not None:
            sys.setswitchinterval(self._switch_interval)
            self._switch_interval = None

    # -- reporting -------------------------------------------------------------------------------
    def _summary_now(self) -> dict[str, Any]:
        s = self.settings
        b = self.budget()
        out: dict[str, Any] = {
            "backend": "can",
            "interface": s.interface, "channel": s.channel, "bitrate": s.bitrate,
            "settings_from": dict(s.sources),
            "drives": self.drives, "twin": self.twin, "lockstep": self.lockstep,
            "node_ids": list(self.ids), "master_node_id": self.cfg.master_node_id,
            "bus_budget": b.as_dict(),
            "bus_budget_text": b.line(),
            "bringup_s": self._bringup_s,
            "device_types": {str(n): f"0x{v:08X}" for n, v in self._device_types.items()},
            "identities": {str(n): i.as_dict() for n, i in self._identities.items()},
            "units": {str(n): u.describe() for n, u in self._units.items()},
            "homed_s": self._homed_s,
            "warnings": list(self._warnings),
            "warnings_detail": list(self._warning_detail),
            "writes": self._writes,
            "fault": None if self._fault is None else {
                "node": self._fault.node, "code": f"0x{self._fault.code:04X}",
                "meaning": self._fault.meaning},
            "events": list(self._events) + (list(self.cycle.stats.notices) if self.cycle else []),
            "can_log": str(self.log_path) if self.log_path else None,
        }
        if self.cycle is not None:
            out.update(self.cycle.stats.as_dict())
            out["tpdo_watch"] = self.cycle.watch.summary()
            out["statuses"] = list(self.cycle.statuses())
        if self.network is not None:
            out.update(frames_sent=self.network.sent, frames_received=self.network.received,
                       own_echoes_dropped=self.network.echoes, malformed_dropped=self.network.malformed,
                       send_errors=self.network.send_errors, error_frames=self.network.errors.as_dict())
        if self._log is not None:
            out["can_log_frames"] = self._log.frames
        if self.local is not None:
            out.update(self.local.summary())
        return out

    def summary(self) -> dict[str, Any]:
        if self._final is not None and self.network is None:
            return dict(self._final)
        return self._summary_now()
