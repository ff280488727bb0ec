"""Bring-up of the drives: boot-up, identity, configuration by SDO, start.

Uses canopen's SDO client (one transfer per node at a time: the bring-up is
sequential), its NMT master and its heartbeat consumer. The 402 state machine
is walked afterwards by the cycle's own PDOs (see :mod:`hil.canmaster.backend`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from hil.canmaster import frames
from hil.canmaster import objects as od
from hil.canmaster.bus import MasterNetwork
from hil.canmaster.cycle import Cycle
from hil.config import Config
from hil.errors import BackendError

_FORMATS = {(1, False): "<B", (2, False): "<H", (4, False): "<I",
            (1, True): "<b", (2, True): "<h", (4, True): "<i"}
_BOOTUP_RESEND_S = 1.0


@dataclass(frozen=True)
class DrivePlan:
    """What every drive is configured to (the same for all six)."""

    master_id: int
    heartbeat_ms: int
    consumer_ms: int
    interpolation: tuple[int, int]  # 0x60C2 value, index
    limit_min: int
    limit_max: int
    following_window: int
    following_timeout_ms: int
    pulse_min_us: int
    pulse_max_us: int
    lead_um: int
    stroke_counts: int
    quick_stop_option: int = 6  # stop on the quick-stop ramp and stay in QUICK STOP ACTIVE

    @classmethod
    def from_config(cls, config: Config, period_s: float) -> DrivePlan:
        c, act, pwm = config.can, config.actuator, config.pwm
        stroke = frames.counts(act.stroke_m)
        return cls(
            master_id=c.master_node_id,
            heartbeat_ms=max(1, round(1000 * c.heartbeat_period_s)),
            consumer_ms=max(1, round(1000 * c.heartbeat_timeout_s)),
            interpolation=od.interpolation_period(period_s),
            limit_min=0,
            limit_max=stroke,
            following_window=frames.counts(c.following_error_window_m),
            following_timeout_ms=max(0, round(1000 * c.following_error_timeout_s)),
            pulse_min_us=round(pwm.min_pulse_us),
            pulse_max_us=round(pwm.max_pulse_us),
            lead_um=frames.counts(act.lead_m),
            stroke_counts=stroke,
        )


def sdo_write(node: canopen.RemoteNode, index: int, sub: int, value: int, size: int,
              signed: bool = False) -> None:
    data = struct.pack(_FORMATS[(size, signed)], value)
    try:
        node.sdo.download(index, sub, data)
    except SdoAbortedError as exc:
        raise BackendError(f"can: node {node.id}: SDO write 0x{index:04X}:{sub} = {value} refused: "
                           f"{od.sdo_abort_meaning(exc.code)}") from None
    except SdoCommunicationError as exc:
        raise BackendError(f"can: node {node.id}: SDO write 0x{index:04X}:{sub}: {exc}") from None


def sdo_read(node: canopen.RemoteNode, index: int, sub: int, size: int, signed: bool = False) -> int:
    try:
        data = node.sdo.upload(index, sub)
    except SdoAbortedError as exc:
        raise BackendError(f"can: node {node.id}: SDO read 0x{index:04X}:{sub} refused: "
                           f"{od.sdo_abort_meaning(exc.code)}") from None
    except SdoCommunicationError as exc:
        raise BackendError(f"can: node {node.id}: SDO read 0x{index:04X}:{sub}: {exc}") from None
    if len(data) < size:
        raise BackendError(f"can: node {node.id}: 0x{index:04X}:{sub} gave {len(data)} bytes, "
                           f"expected {size}")
    value: int = struct.unpack(_FORMATS[(size, signed)], bytes(data[:size]))[0]
    return value


def wait_for_bootup(network: MasterNetwork, cycle: Cycle, timeout_s: float) -> None:
    """Reset communication of every node and wait for each one's boot-up message.

    A drive that powers up later than the master boots up by itself; the reset is
    repeated every second for nodes not heard yet, so either order works.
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
                               f"{network.bus.channel_info if network.bus else '?'}")
        for n in pending:
            network.send_frame(frames.nmt(od.NMT_RESET_COMMUNICATION, n))
        cycle.wait_for(lambda: all(cycle.bootups[n] > 0 for n in cycle.ids), min(left, _BOOTUP_RESEND_S))


def check_identity(node: canopen.RemoteNode) -> int:
    device = sdo_read(node, od.DEVICE_TYPE, 0, 4)
    if device & 0xFFFF != od.PROFILE_402:
        raise BackendError(f"can: node {node.id}: device type 0x{device:08X} is not a CiA 402 drive "
                           f"(low word 0x{device & 0xFFFF:04X}, want 0x{od.PROFILE_402:04X})")
    modes = sdo_read(node, od.SUPPORTED_MODES, 0, 4)
    if not modes & od.SUPPORTED_CSP:
        raise BackendError(f"can: node {node.id}: 0x6502 = 0x{modes:08X}: cyclic synchronous "
                           "position (bit 7) not supported")
    return device


def _map_pdo(node: canopen.RemoteNode, comm: int, mapping: int, cob: int,
             entries: tuple[int, ...]) -> None:
    # CiA 301: invalidate, clear the count, write the entries, set the count, validate.
    sdo_write(node, comm, 1, od.PDO_INVALID | cob, 4)
    sdo_write(node, mapping, 0, 0, 1)
    for i, entry in enumerate(entries, 1):
        sdo_write(node, mapping, i, entry, 4)
    sdo_write(node, mapping, 0, len(entries), 1)
    sdo_write(node, comm, 2, od.TRANSMISSION_SYNC, 1)
    sdo_write(node, comm, 1, cob, 4)


def _write_if_present(node: canopen.RemoteNode, index: int, sub: int, value: int, size: int) -> bool:
    """This project's manufacturer objects; a drive of another make may lack them."""
    try:
        node.sdo.download(index, sub, struct.pack(_FORMATS[(size, False)], value))
    except SdoAbortedError as exc:
        if exc.code in (0x06020000, 0x06090011):
            return False
        raise BackendError(f"can: node {node.id}: SDO write 0x{index:04X}:{sub} = {value} refused: "
                           f"{od.sdo_abort_meaning(exc.code)}") from None
    except SdoCommunicationError as exc:
        raise BackendError(f"can: node {node.id}: SDO write 0x{index:04X}:{sub}: {exc}") from None
    return True


# A drive at home may read a few counts past its end (sensor noise, a stop's give): its
# target is then the nearest end, inside the drive's own target = actual window (50 um).
# Farther out is no position a leg can be at, whoever says so (a stray TPDO or SDO
# answer is as good as any on the bus): the drive is refused, never sent there.
AT_END_TOLERANCE_COUNTS = 20


def enable_target(node: int, actual: int, limit_min: int, limit_max: int) -> int:
    """The target to enable a drive at, from the position it reports: within the stroke."""
    if not limit_min - AT_END_TOLERANCE_COUNTS <= actual <= limit_max + AT_END_TOLERANCE_COUNTS:
        raise BackendError(
            f"can: node {node} reports position {actual / 1000:.3f} mm, outside the stroke "
            f"[{limit_min / 1000:g}, {limit_max / 1000:g}] mm: not enabled (a wrong drive, a "
            f"wrong sensor, or a stray frame on the bus)")
    return min(max(actual, limit_min), limit_max)


def configure(node: canopen.RemoteNode, plan: DrivePlan) -> int:
    """Configure one drive in PRE-OPERATIONAL; returns its target to enable at (counts)."""
    n = int(node.id or 0)
    sdo_write(node, od.HB_PRODUCER, 0, plan.heartbeat_ms, 2)
    _map_pdo(node, od.RPDO1_COMM, od.RPDO1_MAP, od.COB_RPDO1 + n, od.RPDO1_ENTRIES)
    _map_pdo(node, od.TPDO1_COMM, od.TPDO1_MAP, od.COB_TPDO1 + n, od.TPDO1_ENTRIES)
    sdo_write(node, od.TPDO1_COMM, 3, 0, 2)  # no inhibit time
    sdo_write(node, od.TPDO1_COMM, 5, 0, 2)  # no event timer: only SYNC triggers it
    value, index = plan.interpolation
    sdo_write(node, od.INTERPOLATION_PERIOD, 1, value, 1)
    sdo_write(node, od.INTERPOLATION_PERIOD, 2, index, 1, signed=True)
    sdo_write(node, od.SOFTWARE_LIMIT, 1, plan.limit_min, 4, signed=True)
    sdo_write(node, od.SOFTWARE_LIMIT, 2, plan.limit_max, 4, signed=True)
    if _write_if_present(node, od.STROKE_COUNTS, 0, plan.stroke_counts, 4):
        _write_if_present(node, od.LEAD_UM, 0, plan.lead_um, 4)
        _write_if_present(node, od.PWM_RETRACTED_US, 0, plan.pulse_min_us, 2)
        _write_if_present(node, od.PWM_EXTENDED_US, 0, plan.pulse_max_us, 2)
    sdo_write(node, od.FOLLOWING_ERROR_WINDOW, 0, plan.following_window, 4)
    sdo_write(node, od.FOLLOWING_ERROR_TIMEOUT, 0, plan.following_timeout_ms, 2)
    sdo_write(node, od.QUICK_STOP_OPTION, 0, plan.quick_stop_option, 2, signed=True)
    sdo_write(node, od.MODES_OF_OPERATION, 0, od.MODE_CSP, 1, signed=True)
    shown = sdo_read(node, od.MODES_DISPLAY, 0, 1, signed=True)
    if shown != od.MODE_CSP:
        raise BackendError(f"can: node {n}: mode switch to CSP failed: 0x6061 reads {shown}, not 8")
    sdo_write(node, od.HB_CONSUMER, 1, (plan.master_id << 16) | plan.consumer_ms, 4)
    actual = sdo_read(node, od.POSITION_ACTUAL, 0, 4, signed=True)
    target = enable_target(n, actual, plan.limit_min, plan.limit_max)
    sdo_write(node, od.TARGET_POSITION, 0, target, 4, signed=True)  # target = actual before enabling
    return target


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
    """Heartbeat consumers off before the master goes quiet on purpose."""
    for node in nodes.values():
        sdo_write(node, od.HB_CONSUMER, 1, 0, 4)
