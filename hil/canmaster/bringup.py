"""Bring-up of the drives: boot-up, identity, configuration by SDO, start.

Uses canopen's SDO client (one transfer per node at a time: the bring-up is
sequential), its NMT master and its heartbeat consumer. What is written is the
plan of :mod:`hil.canmaster.plan`, in each drive's own units; each object has a
policy, so a drive that lacks an optional object is brought up with a warning.
The 402 state machine is walked afterwards by the cycle's own PDOs (see
:mod:`hil.canmaster.power`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from hil.canmaster import frames
from hil.canmaster import objects as od
from hil.canmaster.bus import MasterNetwork
from hil.canmaster.cycle import Cycle
from hil.canmaster.plan import Identity, Kind, LegPlan, Policy, Step, configuration_steps, identity_steps
from hil.canmaster.units import LegUnits
from hil.config import Config
from hil.errors import BackendError

_FORMATS = {(1, False): "<B", (2, False): "<H", (4, False): "<I",
            (1, True): "<b", (2, True): "<h", (4, True): "<i"}
_BOOTUP_RESEND_S = 1.0
ABSENT = (0x06020000, 0x06090011)  # object / sub-index does not exist
_MODE_POLL_S = 0.005

Pause = Callable[[float], None]
Clock = Callable[[], float]


def leg_plan(config: Config, leg: int, period_s: float) -> LegPlan:
    """The inputs of leg ``leg``'s (0-based) plan, from the config."""
    c, act, pwm = config.can, config.actuator, config.pwm
    entry = c.drive[leg] if c.drive else None
    plan = LegPlan(
        node=c.node_ids[leg], units=c.units_of(leg), period_s=period_s, stroke_m=act.stroke_m,
        master_id=c.master_node_id,
        heartbeat_ms=max(1, round(1000 * c.heartbeat_period_s)),
        consumer_ms=max(1, round(1000 * c.heartbeat_timeout_s)),
        following_window_m=c.following_error_window_m,
        following_timeout_ms=max(0, round(1000 * c.following_error_timeout_s)),
        rpdo_timeout_ms=rpdo_timeout_ms(config, period_s),
        quick_stop_deceleration_m_s2=c.quick_stop_deceleration_m_s2,
        pulse_min_us=round(pwm.min_pulse_us), pulse_max_us=round(pwm.max_pulse_us),
        lead_m=act.lead_m)
    if entry is None:
        return plan
    return dataclasses.replace(
        plan, homing=entry.homing, homing_method=entry.homing_method,
        home_stroke_m=entry.home_stroke_m, homing_speed_switch_m_s=entry.homing_speed_switch_m_s,
        homing_speed_zero_m_s=entry.homing_speed_zero_m_s,
        homing_acceleration_m_s2=entry.homing_acceleration_m_s2)


def rpdo_timeout_ms(config: Config, period_s: float) -> int:
    """The drive's RPDO time-out: ``rpdo_timeout_periods`` periods, but never shorter than twice
    the stall the master itself rides through (``[scheduler] max_stall_s``): at 400 Hz five
    periods are 12.5 ms, less than an ordinary PC's hiccup, and a master held just past
    ``max_stall_s`` returns the legs home, which the drives must still be there for (a soak on
    a busy host saw them time out first at 100 ms). 0 = not set."""
    periods = config.can.rpdo_timeout_periods
    if periods <= 0:
        return 0
    return round(1000 * max(periods * period_s, 2.0 * config.scheduler.max_stall_s))


# -- raw SDO ------------------------------------------------------------------------------
class SdoRefused(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(od.sdo_abort_meaning(code))
        self.code = code

    @property
    def absent(self) -> bool:
        return self.code in ABSENT


def _download(node: canopen.RemoteNode, index: int, sub: int, value: int, size: int,
              signed: bool) -> None:
    try:
        node.sdo.download(index, sub, struct.pack(_FORMATS[(size, signed)], value))
    except SdoAbortedError as exc:
        raise SdoRefused(int(exc.code)) from None
    except SdoCommunicationError as exc:
        raise BackendError(f"can: node {node.id}: SDO write 0x{index:04X}:{sub}: {exc}") from None


def _upload(node: canopen.RemoteNode, index: int, sub: int, size: int, signed: bool) -> int:
    try:
        data = node.sdo.upload(index, sub)
    except SdoAbortedError as exc:
        raise SdoRefused(int(exc.code)) from None
    except SdoCommunicationError as exc:
        raise BackendError(f"can: node {node.id}: SDO read 0x{index:04X}:{sub}: {exc}") from None
    if len(data) < size:
        raise BackendError(f"can: node {node.id}: 0x{index:04X}:{sub} gave {len(data)} bytes, "
                           f"expected {size}")
    value: int = struct.unpack(_FORMATS[(size, signed)], bytes(data[:size]))[0]
    return value


def sdo_write(node: canopen.RemoteNode, index: int, sub: int, value: int, size: int,
              signed: bool = False) -> None:
    try:
        _download(node, index, sub, value, size, signed)
    except SdoRefused as exc:
        raise BackendError(f"can: node {node.id}: SDO write 0x{index:04X}:{sub} = {value} refused: "
                           f"{exc}") from None


def sdo_read(node: canopen.RemoteNode, index: int, sub: int, size: int, signed: bool = False) -> int:
    try:
        return _upload(node, index, sub, size, signed)
    except SdoRefused as exc:
        raise BackendError(f"can: node {node.id}: SDO read 0x{index:04X}:{sub} refused: {exc}") from None


def try_read(node: canopen.RemoteNode, index: int, sub: int, size: int,
             signed: bool = False) -> int | None:
    """A value, or None where the drive has no such object."""
    try:
        return _upload(node, index, sub, size, signed)
    except SdoRefused as exc:
        if exc.absent:
            return None
        raise BackendError(f"can: node {node.id}: SDO read 0x{index:04X}:{sub} refused: {exc}") from None


# -- boot-up -------------------------------------------------------------------------------
def wait_for_bootup(network: MasterNetwork, cycle: Cycle, timeout_s: float) -> None:
    """Reset communication of every node and wait for each one's boot-up message.

    A drive that powers up later than the master boots up by itself; the reset is
    repeated every second for nodes not heard yet, so either order works. A timeout
    says which other nodes did boot up (a drive at another id than the config says)
    and what the adapter reported (no ACK, bus-off).
    """
    for n in cycle.ids:
        cycle.bootups[n] = 0
    end = cycle.now() + timeout_s
    while True:
        pending = [n for n in cycle.ids if cycle.bootups[n] == 0]
        if not pending:
            return
        left = end - cycle.now()
        if left <= 0:
            raise BackendError(f"can: no boot-up from node(s) {', '.join(map(str, pending))} within "
                               f"{timeout_s:g} s after NMT reset communication on "
                               f"{network.bus.channel_info if network.bus else '?'}"
                               + _bootup_hints(network, cycle))
        for n in pending:
            network.send_frame(frames.nmt(od.NMT_RESET_COMMUNICATION, n))
        cycle.wait_for(lambda: all(cycle.bootups[n] > 0 for n in cycle.ids), min(left, _BOOTUP_RESEND_S))


SDO_UPLOAD_DEVICE_TYPE = bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0])


def sdo_sweep(network: MasterNetwork, ids: list[int], wait_s: float) -> set[int]:
    """The node ids among ``ids`` that answer an SDO read of 0x1000 within ``wait_s``: a read
    every CiA 301 node answers in PRE-OPERATIONAL and OPERATIONAL, and that changes nothing."""
    heard: set[int] = set()
    lock = threading.Lock()

    def on_answer(can_id: int, data: bytearray, _t: float) -> None:
        if len(data) == 8 and bytes(data[1:4]) == b"\x00\x10\x00":
            with lock:
                heard.add(can_id - od.COB_SDO_TX)

    for n in ids:
        network.subscribe(od.COB_SDO_TX + n, on_answer)
    try:
        for n in ids:
            network.send_message(od.COB_SDO_RX + n, SDO_UPLOAD_DEVICE_TYPE)
            time.sleep(0.0005)  # 127 frames at once would overrun small adapters' queues
        time.sleep(wait_s)
    finally:
        for n in ids:
            network.unsubscribe(od.COB_SDO_TX + n, on_answer)
    with lock:
        return set(heard)


def _bootup_hints(network: MasterNetwork, cycle: Cycle) -> str:
    hints = []
    others = set(cycle.strangers)
    if not others and not cycle.lockstep:
        # Drives that booted before the master listened, at other ids: they answer an SDO read.
        others = sdo_sweep(network, [n for n in range(1, 128) if n not in cycle.ids
                                     and n != cycle.master_id], 0.3)
    if others:
        hints.append(f"heard node(s) {', '.join(map(str, sorted(others)))}, not in [can] node_ids "
                     "(set node_ids, or the drives' ids: stewart-hil can scan)")
    if network.errors.total:
        hints.append(f"the adapter reported {network.errors.describe()}")
        if network.errors.no_ack:
            hints.append("no ACK: nothing else on the bus acknowledges (drives off, a wrong "
                         "bitrate, no termination)")
    if network.send_errors:
        hints.append(f"{network.send_errors} frame(s) could not be sent (bus-off or no ACK?)")
    return "".join(f"; {h}" for h in hints)


# -- identity ------------------------------------------------------------------------------
def read_identity(node: canopen.RemoteNode, homing: bool) -> Identity:
    """0x1000, 0x1018 and 0x6502; refuses what is no CiA 402 drive with what the master needs."""
    steps = identity_steps(homing)
    got: dict[tuple[int, int], int | None] = {}
    for s in steps:
        if s.policy is Policy.REQUIRED:
            got[(s.index, s.sub)] = sdo_read(node, s.index, s.sub, s.size)
        else:
            got[(s.index, s.sub)] = try_read(node, s.index, s.sub, s.size)
    device = got[(od.DEVICE_TYPE, 0)] or 0
    if device & 0xFFFF != od.PROFILE_402:
        raise BackendError(f"can: node {node.id}: device type 0x{device:08X} is not a CiA 402 drive "
                           f"(low word 0x{device & 0xFFFF:04X}, want 0x{od.PROFILE_402:04X})")
    modes = got[(od.SUPPORTED_MODES, 0)] or 0
    if not modes & od.SUPPORTED_CSP:
        raise BackendError(f"can: node {node.id}: 0x6502 = 0x{modes:08X}: cyclic synchronous "
                           "position (bit 7) not supported")
    if homing and not modes & od.SUPPORTED_HOMING:
        raise BackendError(f"can: node {node.id}: 0x6502 = 0x{modes:08X}: homing mode (bit 5) not "
                           'supported, but its [[can.drive]] says homing = "cia402"')
    return Identity(device, got[(od.IDENTITY, 1)] or 0, got[(od.IDENTITY, 2)], got[(od.IDENTITY, 3)],
                    got[(od.IDENTITY, 4)])


# -- configuration -------------------------------------------------------------------------
@dataclass
class Configured:
    """What a drive's configuration came to."""

    node: int
    identity: Identity
    done: dict[str, int] = field(default_factory=dict)  # "0xIIII:S" -> value written (or read)
    warnings: list[str] = field(default_factory=list)
    actual_counts: int = 0

    @property
    def guarded(self) -> list[str]:
        """The ways this drive stops by itself when the master is lost."""
        ways = []
        if self.done.get(f"0x{od.HB_CONSUMER:04X}:1"):
            ways.append("heartbeat consumer 0x1016")
        if f"0x{od.ABORT_CONNECTION:04X}:0" in self.done:
            ways.append("abort connection option 0x6007")
        if self.done.get(f"0x{od.RPDO1_COMM:04X}:5"):
            ways.append("RPDO time-out 0x1400:5")
        return ways


def apply_dcf(network: MasterNetwork, node: canopen.RemoteNode, path: str, timeout_s: float) -> None:
    """A DCF's values written to the drive by canopen's ``load_configuration`` (PDOs first,
    then every writable object with a value), before the master's own plan."""
    p = Path(path)
    if not p.is_file():
        raise BackendError(f"can: node {node.id}: dcf {path}: no such file")
    n = int(node.id or 0)
    try:
        dcf_node = canopen.RemoteNode(n, str(p))
    except Exception as exc:  # canopen's importer raises whatever its parser does
        raise BackendError(f"can: node {n}: dcf {path}: cannot read it: {exc}") from None
    dcf_node.sdo.RESPONSE_TIMEOUT = timeout_s
    # Beside the master's node for this id, not in its place: it is dropped again after.
    dcf_node.associate_network(network)
    try:
        dcf_node.load_configuration()
    except SdoAbortedError as exc:
        raise BackendError(f"can: node {n}: dcf {path}: a write was refused: "
                           f"{od.sdo_abort_meaning(int(exc.code))}") from None
    except (SdoCommunicationError, KeyError, ValueError) as exc:
        raise BackendError(f"can: node {n}: dcf {path}: {exc}") from None
    finally:
        dcf_node.remove_network()


def _refuse(n: int, step: Step, how: str) -> BackendError:
    return BackendError(f"can: node {n}: {step.key} ({step.what}) {how}: bring-up needs it")


def _note(out: Configured, step: Step, how: str) -> None:
    out.warnings.append(f"node {out.node}: {step.key} ({step.what}) {how}: optional, skipped")


def _refused(out: Configured, step: Step, exc: SdoRefused, what: str, absent_note: str | None) -> None:
    """A step the drive refused: bring-up ends for a required one; an optional one is noted
    (an absent one with ``absent_note``, or silently without)."""
    if step.policy is Policy.REQUIRED:
        raise _refuse(out.node, step, f"{what}: {exc}") from None
    if exc.absent:
        if absent_note is not None:
            _note(out, step, absent_note)
    else:
        _note(out, step, f"{what}: {exc}")


def _do_write(node: canopen.RemoteNode, step: Step, out: Configured) -> None:
    assert step.value is not None
    try:
        _download(node, step.index, step.sub, step.value, step.size, step.signed)
    except SdoRefused as exc:
        _refused(out, step, exc, f"= {step.value} refused", "not in this drive")
        return
    if step.readback:
        shown = try_read(node, step.index, step.sub, step.size, step.signed)
        if shown is not None and shown != step.value:
            msg = f"written {step.value}, reads back {shown}"
            if step.policy is Policy.REQUIRED:
                raise _refuse(out.node, step, msg)
            _note(out, step, msg)
            return
    out.done[step.key] = step.value


def _do_invalidate(node: canopen.RemoteNode, step: Step, out: Configured) -> None:
    """A PDO made not valid, keeping its COB-ID: CiA 301 forbids changing the id of a valid PDO."""
    try:
        cob = _upload(node, step.index, 1, 4, False)
        if not cob & od.PDO_INVALID:
            _download(node, step.index, 1, cob | od.PDO_INVALID, 4, False)
    except SdoRefused as exc:
        _refused(out, step, exc, "refused", None)  # absent: no such PDO, nothing to switch off
        return
    out.done[step.key] = cob | od.PDO_INVALID


def _do_interpolation(node: canopen.RemoteNode, step: Step, out: Configured) -> None:
    """0x60C2 value, then index; an index the drive keeps read-only is fine if it is ours."""
    assert step.value is not None and step.index_value is not None
    value, index = step.value, step.index_value
    try:
        _download(node, od.INTERPOLATION_PERIOD, 1, value, 1, False)
    except SdoRefused as exc:
        if exc.absent:
            _note(out, step, "not in this drive (it takes the period from the SYNCs)")
        else:
            _note(out, step, f"value {value} refused: {exc}")
        return
    with contextlib.suppress(SdoRefused):  # some keep the index read-only (at -3): the read-back decides
        _download(node, od.INTERPOLATION_PERIOD, 2, index, 1, True)
    shown = (try_read(node, od.INTERPOLATION_PERIOD, 1, 1),
             try_read(node, od.INTERPOLATION_PERIOD, 2, 1, True))
    if shown != (value, index):
        raise BackendError(
            f"can: node {out.node}: 0x60C2 reads {shown[0]} x 10^{shown[1]} s, not the tick's "
            f"{value} x 10^{index} s: this drive would interpolate at another period"
            + ("; it takes whole milliseconds only (index -3): choose a rate whose period is a "
               "whole number of ms" if shown[1] == -3 and index != -3 else ""))
    out.done[step.key] = value
    out.done[f"0x{od.INTERPOLATION_PERIOD:04X}:2"] = index


def wait_for_mode(node: canopen.RemoteNode, mode: int, timeout_s: float, now: Clock,
                  pause: Pause) -> None:
    """0x6061 read back until it shows ``mode`` (a drive may take a while to switch)."""
    end = now() + timeout_s
    while True:
        shown = sdo_read(node, od.MODES_DISPLAY, 0, 1, signed=True)
        if shown == mode:
            return
        if now() >= end:
            raise BackendError(f"can: node {node.id}: mode switch to {mode} failed: 0x6061 reads "
                               f"{shown} after {timeout_s:g} s ([can] state_timeout_s)")
        pause(_MODE_POLL_S)


def configure(node: canopen.RemoteNode, plan: LegPlan, identity: Identity, *, state_timeout_s: float,
              now: Clock, pause: Pause) -> Configured:
    """Configure one drive in PRE-OPERATIONAL by its plan; the actual position is read last."""
    out = Configured(plan.node, identity)
    for step in configuration_steps(plan, identity):
        if step.kind is Kind.WRITE:
            _do_write(node, step, out)
        elif step.kind is Kind.INVALIDATE:
            _do_invalidate(node, step, out)
        elif step.kind is Kind.INTERPOLATION:
            _do_interpolation(node, step, out)
        if step.index == od.MODES_OF_OPERATION and step.kind is Kind.WRITE:
            wait_for_mode(node, plan.mode, state_timeout_s, now, pause)
    out.actual_counts = sdo_read(node, od.POSITION_ACTUAL, 0, 4, signed=True)
    return out


def unguarded_refusal(out: Configured) -> str:
    return (f"can: node {out.node}: no way to stop by itself if the master is lost (no heartbeat "
            "consumer 0x1016, no abort connection option 0x6007, no RPDO time-out 0x1400:5): "
            "refused; [can] accept_unguarded_drives = true takes it anyway, and then only the "
            "master's quick stop stops it")


# A drive at home may read a few counts past its end (sensor noise, a stop's give): its
# target is then the nearest end, inside the drive's own target = actual window. Farther
# out is no position a leg can be at, whoever says so (a stray TPDO or SDO answer is as
# good as any on the bus): the drive is refused, never sent there.
AT_END_TOLERANCE_M = 20e-6


def enable_target(leg: int, node: int, actual: int, units: LegUnits, stroke_m: float) -> int:
    """The target to enable a drive at, from the position it reports: within the stroke."""
    lo, hi = units.span(0.0, stroke_m)
    tol = units.distance(AT_END_TOLERANCE_M)
    if not lo - tol <= actual <= hi + tol:
        raise BackendError(
            f"can: leg {leg} (node {node}) reports position {actual} counts = "
            f"{1000 * units.stroke_m(actual):.3f} mm of stroke, outside [0, {1000 * stroke_m:g}] mm "
            f"in its frame ({units.describe()}): not enabled (a wrong drive table, an encoder not "
            "referenced, or a stray frame on the bus)")
    return min(max(actual, lo), hi)


def start_nodes(network: MasterNetwork, cycle: Cycle, timeout_s: float) -> None:
    """NMT start, then every node's heartbeat must say OPERATIONAL."""
    for n in cycle.ids:
        cycle.hb_state.pop(n, None)
        network.send_frame(frames.nmt(od.NMT_START, n))
    ok = cycle.wait_for(lambda: all(cycle.hb_state.get(n) == od.HB_OPERATIONAL for n in cycle.ids),
                        timeout_s)
    if not ok:
        bad = {n: od.NMT_STATE_NAMES.get(s, hex(s)) if (s := cycle.hb_state.get(n)) is not None
               else "no heartbeat" for n in cycle.ids if cycle.hb_state.get(n) != od.HB_OPERATIONAL}
        raise BackendError("can: after NMT start, not OPERATIONAL within "
                           f"{timeout_s:g} s: " + ", ".join(f"node {n}: {s}" for n, s in bad.items()))


def release_consumers(nodes: dict[int, canopen.RemoteNode]) -> None:
    """Heartbeat consumers off before the master goes quiet on purpose (where the drive has
    one). The RPDO time-out stays: NMT stop, next, ends PDO handling and its watch with it
    (and a strict drive may refuse PDO parameters while the PDO is valid)."""
    for node in nodes.values():
        try:
            _download(node, od.HB_CONSUMER, 1, 0, 4, False)
        except SdoRefused as exc:
            if not exc.absent:
                raise BackendError(f"can: node {node.id}: SDO write 0x1016:1 = 0 refused: {exc}") from None
