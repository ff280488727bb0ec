"""A "foreign drive" test double: CiA 402 servo drives of another make than the project's own.

The project's master has so far only met its own drives (firmware_proto/). These drives follow
CiA 301 / CiA 402 to the letter but make every vendor choice differently: other identity, units,
polarity and zero, an incremental encoder with an arbitrary power-up position, no 0x6066, only
index -3 in 0x60C2, strict PDO reconfiguration rules, slow state changes (a brake and commutation
finding before OPERATION ENABLED), a mode display that lags, an asynchronous TPDO switched on by
default, a manufacturer object that changes the node id, and an EMCY warning mid-run.

Each drive (`ForeignDrive`) is a canopen `LocalNode` built from ``foreign_drive.eds``: its SDO
server, object dictionary and EMCY producer are canopen's. NMT, heartbeat, SYNC and PDOs are done
here because a LocalNode either lacks them (boot-up on reset, heartbeat consumer, RPDO time-out,
the CiA 301 reconfiguration rules) or does them on its own timers (python-can periodic heartbeat).
A `ForeignDrives` group owns the `canopen.Network` and a 1 ms tick thread for the legs and timers.

Units in the drive's frame: ``counts = polarity * counts_per_m * stroke + offset``, stroke in
metres from fully retracted (0) to ``stroke_m``.
"""

from __future__ import annotations

import logging
import math
import random
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Literal

import can
import canopen
import canopen.network
from canopen import SdoAbortedError
from canopen.objectdictionary import ObjectDictionary, ODArray, ODRecord, ODVariable

log = logging.getLogger(__name__)

EDS_PATH = Path(__file__).with_name("foreign_drive.eds")

# SDO abort codes (CiA 301, 7.2.4.3.17)
ABORT_NOT_IN_OD = 0x06020000
ABORT_NO_SUBINDEX = 0x06090011
ABORT_READ_ONLY = 0x06010002
ABORT_VALUE_RANGE = 0x06090030
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_INCOMPATIBLE = 0x06040043
ABORT_DEVICE_STATE = 0x08000022

# EMCY error codes and the error register values sent with them
EMCY_RESET = 0x0000
EMCY_CAN_PASSIVE = 0x8120
EMCY_HEARTBEAT = 0x8130
EMCY_PDO_LENGTH = 0x8210
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_FOLLOWING_ERROR = 0x8611
REG_COMMUNICATION = 0x11  # generic | communication
HELD_TICK_S = 0.02  # a 1 ms tick this late means the host held this process
REG_PROFILE = 0x21  # generic | device profile specific

NMT_INITIALISING = 0x00
NMT_STOPPED = 0x04
NMT_OPERATIONAL = 0x05
NMT_PRE_OPERATIONAL = 0x7F
NMT_NAMES = {NMT_INITIALISING: "INITIALISING", NMT_STOPPED: "STOPPED",
             NMT_OPERATIONAL: "OPERATIONAL", NMT_PRE_OPERATIONAL: "PRE-OPERATIONAL"}

MODE_HOMING = 6
MODE_CSP = 8
# homing method -> direction of the search in counts (0: the current position is home)
HOMING_METHODS = {17: -1, 18: +1, 35: 0, 37: 0}

FOLLOWING_ERROR_TIME_S = 0.050  # built in: this drive has no 0x6066
TARGET_WINDOW_COUNTS = 400  # nor a 0x6067: CSP "target reached" is within ~0.5 mm of the demand
PDO_COUNT = 4
I32_MIN, I32_MAX = -(1 << 31), (1 << 31) - 1
COB_INVALID = 0x80000000
COB_RESERVED_BITS = 0x3FFFF800  # 29-bit frames (bit 29) and anything above an 11-bit id
# CiA 301 7.3.5: CAN-IDs no PDO may use
RESTRICTED_IDS = ((0x000, 0x07F), (0x101, 0x180), (0x581, 0x5FF), (0x601, 0x67F), (0x6E0, 0x6FF),
                  (0x701, 0x77F), (0x780, 0x7FF))


class State402(Enum):
    """CiA 402 power states; the value is the statusword's state bits (mask 0x6F / 0x4F)."""

    NOT_READY_TO_SWITCH_ON = 0x00
    SWITCH_ON_DISABLED = 0x40
    READY_TO_SWITCH_ON = 0x21
    SWITCHED_ON = 0x23
    OPERATION_ENABLED = 0x27
    QUICK_STOP_ACTIVE = 0x07
    FAULT_REACTION_ACTIVE = 0x0F
    FAULT = 0x08


S = State402
VOLTAGE_ENABLED_STATES = (S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE)
Command = Literal["disable_voltage", "quick_stop", "shutdown", "switch_on", "enable_operation"]


def decode_command(controlword: int) -> Command | None:
    """The device control command of a controlword (CiA 402-2 table 48); fault reset is an edge."""
    if controlword & 0x80:
        return None
    if controlword & 0x02 == 0:
        return "disable_voltage"
    if controlword & 0x04 == 0:
        return "quick_stop"
    if controlword & 0x01 == 0:
        return "shutdown"
    return "enable_operation" if controlword & 0x08 else "switch_on"


@dataclass(frozen=True)
class ForeignParams:
    """One drive's make and its leg; the defaults are the foreign drive as specified."""

    node_id: int
    vendor_id: int = 0x00ACE402
    product_code: int = 0x00001402
    revision: int = 0x00020003
    counts_per_m: int = 819200  # 4096 counts/rev, 5 mm lead
    polarity: int = -1  # counts fall as the leg extends
    offset_counts: int = 150000  # the count at stroke 0 once referenced
    stroke_m: float = 0.190
    encoder: Literal["absolute", "incremental"] = "incremental"
    start_stroke_m: float = 0.002
    powerup_seed: int = 0
    powerup_offset_range: int = 2_000_000
    time_constant_s: float = 0.010
    max_speed_m_s: float = 0.100
    enable_delay_s: float = 1.2
    mode_delay_s: float = 0.05
    warn_after_syncs: int | None = None
    warn_syncs: int = 50

    @property
    def serial(self) -> int:
        return 0x1000 + self.node_id


@dataclass
class _HeartbeatMonitor:
    time_s: float
    last_seen: float | None = None  # None: not monitoring until the next heartbeat
    timed_out: bool = False


@dataclass
class _PdoRuntime:
    """Timers and counters of one PDO that the object dictionary does not hold."""

    sync_count: int = 0
    next_due: float | None = None
    last_sent_at: float = -math.inf
    last_data: bytes | None = None
    last_received: float | None = None  # RPDO time-out monitor, armed by a first RPDO
    pending: bytes | None = None  # a synchronous RPDO waiting for the SYNC


@dataclass
class _Counters:
    syncs: int = 0
    boot_ups: int = 0
    rpdo_timeouts: int = 0
    held_ticks: int = 0  # ticks that came more than HELD_TICK_S after the one before
    heartbeat_timeouts: int = 0
    following_errors: int = 0
    end_stop_hits: int = 0
    tpdos_sent: dict[int, int] = field(default_factory=lambda: dict.fromkeys(range(1, PDO_COUNT + 1), 0))
    rpdos_received: dict[int, int] = field(default_factory=lambda: dict.fromkeys(range(1, PDO_COUNT + 1), 0))


PdoKind = Literal["rpdo", "tpdo"]
_PDO_BASES: tuple[tuple[int, PdoKind, bool], ...] = (
    (0x1400, "rpdo", False), (0x1600, "rpdo", True), (0x1800, "tpdo", False), (0x1A00, "tpdo", True))


def _pdo_of(index: int) -> tuple[PdoKind, int, bool] | None:
    """(kind, PDO number 1..4, is the mapping object) of a PDO parameter index."""
    for base, kind, mapping in _PDO_BASES:
        if base <= index < base + PDO_COUNT:
            return kind, index - base + 1, mapping
    return None


def _comm_index(kind: str, n: int) -> int:
    return (0x1400 if kind == "rpdo" else 0x1800) + n - 1


def _map_index(kind: str, n: int) -> int:
    return (0x1600 if kind == "rpdo" else 0x1A00) + n - 1


def _restricted(can_id: int) -> bool:
    return any(lo <= can_id <= hi for lo, hi in RESTRICTED_IDS)


def _clip_i32(value: float) -> int:
    return max(I32_MIN, min(I32_MAX, round(value)))


class _DriveNode(canopen.LocalNode):
    """A LocalNode whose SDO server answers for a `ForeignDrive`.

    Changes to LocalNode, and why: its NmtSlave is cut off (neither its 0x1017 write callback nor
    its NMT subscription: it would start a python-can periodic heartbeat of its own and sends no
    boot-up on resets; the drive does NMT itself); the SDO server is subscribed through the drive,
    which drops requests while STOPPED and holds the drives' lock; every write is recorded before
    LocalNode checks it; sub-indices of an ARRAY that the EDS does not list are absent (canopen's
    ODArray makes any sub 1..255 up from sub 1) and a VAR has sub 0 only.
    """

    def __init__(self, node_id: int, od: ObjectDictionary, drive: ForeignDrive):
        super().__init__(node_id, od)
        self._drive = drive
        self._write_callbacks.remove(self.nmt.on_write)
        self.add_write_callback(drive.on_sdo_write)  # type: ignore[no-untyped-call]
        self.add_read_callback(drive.on_sdo_read)  # type: ignore[no-untyped-call]

    def associate_network(self, network: canopen.network.Network) -> None:
        if self.has_network():
            raise RuntimeError("Node is already associated with a network")
        self.network = network
        self.sdo.network = network
        self.tpdo.network = network
        self.rpdo.network = network
        self.nmt.network = network
        self.emcy.network = network
        network.subscribe(self.sdo.rx_cobid, self._drive.on_sdo_request)

    def remove_network(self) -> None:
        if not self.has_network():
            return
        self.network.unsubscribe(self.sdo.rx_cobid, self._drive.on_sdo_request)
        none = canopen.network._UNINITIALIZED_NETWORK
        self.network = self.sdo.network = self.tpdo.network = self.rpdo.network = none
        self.nmt.network = self.emcy.network = none

    def set_data(self, index: int, subindex: int, data: bytes, check_writable: bool = False) -> None:
        self._drive.sdo_writes.append((index, subindex, bytes(data)))
        try:
            super().set_data(index, subindex, data, check_writable)
        except SdoAbortedError as exc:
            self._drive.sdo_aborts.append((index, subindex, exc.code))
            raise
        except Exception as exc:
            self._drive.internal_errors.append(f"SDO write 0x{index:04X}:{subindex}: {exc!r}")
            raise

    def get_data(self, index: int, subindex: int, check_readable: bool = False) -> bytes:
        try:
            return super().get_data(index, subindex, check_readable)
        except SdoAbortedError as exc:
            self._drive.sdo_aborts.append((index, subindex, exc.code))
            raise

    def _find_object(self, index: int, subindex: int) -> ODVariable:
        var = lookup(self.object_dictionary, index, subindex)
        if var is None:
            raise SdoAbortedError(ABORT_NOT_IN_OD if index not in self.object_dictionary
                                  else ABORT_NO_SUBINDEX)
        return var


def lookup(od: ObjectDictionary, index: int, subindex: int) -> ODVariable | None:
    """The variable at index:subindex if the EDS defines it (strict for ARRAYs too)."""
    if index not in od:
        return None
    obj = od[index]
    if isinstance(obj, ODVariable):
        return obj if subindex == 0 else None
    if isinstance(obj, ODArray | ODRecord):
        return obj.subindices.get(subindex)
    return None


def load_od(params: ForeignParams, node_id: int) -> ObjectDictionary:
    """The drive's object dictionary from the EDS, identity taken from the parameters."""
    od = canopen.import_od(str(EDS_PATH), node_id)
    identity = od[0x1018]
    assert isinstance(identity, ODRecord)
    for sub, value in ((1, params.vendor_id), (2, params.product_code), (3, params.revision),
                       (4, 0x1000 + node_id)):
        identity[sub].default = value
    return od


class ForeignDrive:
    """One foreign CiA 402 drive and its leg. All entry points run under the group's lock."""

    def __init__(self, params: ForeignParams, network: canopen.Network, lock: threading.RLock,
                 clock: Callable[[], float] = time.monotonic):
        if not 1 <= params.node_id <= 127:
            raise ValueError(f"node id {params.node_id} outside 1..127")
        self.params = params
        self.initial_node_id = params.node_id
        self.node_id = params.node_id
        self._network = network
        self._lock = lock
        self._clock = clock
        self._rng = random.Random(f"{params.powerup_seed}:{params.node_id}")
        self._node: _DriveNode | None = None
        self._on_bus = False
        self._values: dict[tuple[int, int], int] = {}
        self._live: dict[tuple[int, int], Callable[[], int]] = {
            (0x1001, 0): self._error_register, (0x603F, 0): lambda: self._fault_code,
            (0x6041, 0): self.statusword, (0x6061, 0): lambda: self._mode_display,
            (0x6062, 0): lambda: _clip_i32(self._demand), (0x6064, 0): self.position_actual,
            (0x606C, 0): lambda: _clip_i32(self._velocity_m_s * self._counts_per_m_signed),
            (0x60F4, 0): lambda: _clip_i32(self._demand - self._actual_counts())}
        # the leg is metal, not memory: it keeps its place through NMT resets
        self.stroke_m = min(max(params.start_stroke_m, 0.0), params.stroke_m)
        self._velocity_m_s = 0.0
        self._t_plant: float | None = None
        self._at_end = False
        # introspection for tests
        self.sdo_writes: list[tuple[int, int, bytes]] = []
        self.sdo_aborts: list[tuple[int, int, int]] = []
        self.emcys_sent: list[tuple[int, int]] = []
        self.internal_errors: list[str] = []
        self.node_id_written: int | None = None
        self.bitrate_written: int | None = None
        self.counters = _Counters()
        self.max_abs_stroke_m = abs(self.stroke_m)
        self.min_stroke_m = self.stroke_m
        self.demand_min_stroke_m: float | None = None
        self.demand_max_stroke_m: float | None = None
        self._pending_node_id: int | None = None
        self._subscribed: dict[int, Callable[[int, bytearray, float], None]] = {}
        self.nmt_state = NMT_INITIALISING
        self._last_tick: float | None = None
        self._reset_application()

    # ------------------------------------------------------------------ units and the leg
    @property
    def _counts_per_m_signed(self) -> float:
        return float(self.params.polarity * self.params.counts_per_m)

    def _offset(self) -> float:
        return float(self.params.offset_counts if self.params.encoder == "absolute" else self._ref_offset)

    def _actual_counts(self) -> float:
        return self._counts_per_m_signed * self.stroke_m + self._offset()

    def _counts_to_stroke(self, counts: float) -> float:
        return (counts - self._offset()) / self._counts_per_m_signed

    def position_actual(self) -> int:
        return _clip_i32(self._actual_counts())

    @property
    def homed(self) -> bool:
        """The position reference is known: always for an absolute encoder, else once homed."""
        return self.params.encoder == "absolute" or self._referenced

    @property
    def state(self) -> State402:
        return self._state

    # ------------------------------------------------------------------ power-up and resets
    def power_up(self) -> None:
        """Switch-on: the drive boots like after an NMT reset node."""
        self._reset_node(self._clock())

    def shutdown(self) -> None:
        """Leave the bus (the group is stopping); the object dictionary stays for the report."""
        self._on_bus = False
        self._unsubscribe_all()
        if self._node is not None:
            self._node.remove_network()

    def _reset_application(self) -> None:
        p = self.params
        self._state = S.NOT_READY_TO_SWITCH_ON
        self._cw = 0
        self._enable_since: float | None = None
        self._mode_display = 0
        self._mode_pending: tuple[int, float] | None = None
        self._referenced = False
        self._ref_offset = float(self._rng.randint(-p.powerup_offset_range, p.powerup_offset_range))
        self._demand = self._actual_counts()
        self._target_new = False
        self._limit_active = False
        self._fe_time_s = 0.0
        self._fe_latched = False
        self._ramp_v: float | None = None  # quick stop / fault reaction ramp, counts/s
        self._homing: Literal["idle", "running", "attained", "error", "interrupted"] = "idle"
        self._homing_v = 0.0
        self._homing_dir = 0
        self._homing_attained_once = False
        self._errors: dict[int, int] = {}
        self._fault_code = 0
        self._fault_register = 0
        self._oe_syncs = 0
        self._warn_left: int | None = None
        self._warned = False

    def _reset_node(self, now: float) -> None:
        self._reset_application()
        self._reset_communication(now, keep_application=False)

    def _reset_communication(self, now: float, keep_application: bool = True) -> None:
        if self._pending_node_id is not None:
            # 0x2000 takes effect at a reset: the drive vanishes from its old id
            self.node_id, self._pending_node_id = self._pending_node_id, None
        kept: dict[int, dict[int, bytes]] = {}
        if self._node is not None:
            if keep_application:
                kept = {i: dict(d) for i, d in self._node.data_store.items() if i >= 0x2000}
            self.shutdown()
        node = _DriveNode(self.node_id, load_od(self.params, self.node_id), self)
        node.data_store.update(kept)
        node.associate_network(self._network)
        self._node, self._on_bus = node, True
        self._values.clear()
        self._rpdo = {n: _PdoRuntime() for n in range(1, PDO_COUNT + 1)}
        self._tpdo = {n: _PdoRuntime() for n in range(1, PDO_COUNT + 1)}
        self._hb_next: float | None = None
        self._hb_monitors: dict[int, _HeartbeatMonitor] = {}
        self._resubscribe()
        self.nmt_state = NMT_INITIALISING
        self._send(0x700 + self.node_id, b"\x00")  # boot-up: a LocalNode would not send it
        self.counters.boot_ups += 1
        self._set_nmt(NMT_PRE_OPERATIONAL, now)

    # ------------------------------------------------------------------ object dictionary values
    @property
    def od(self) -> ObjectDictionary:
        assert self._node is not None
        return self._node.object_dictionary

    def _var(self, index: int, subindex: int) -> ODVariable | None:
        return lookup(self.od, index, subindex)

    def value(self, index: int, subindex: int = 0, default: int | None = None) -> int:
        """The current value of an object: live ones computed, the rest as stored or default.

        ``default`` is for optional objects: an EDS without them (tests cut the EDS down) makes
        the feature absent rather than the drive broken."""
        getter = self._live.get((index, subindex))
        if getter is not None:
            return getter()
        key = (index, subindex)
        cached = self._values.get(key)
        if cached is not None:
            return cached
        var = self._var(index, subindex)
        if var is None and default is not None:
            return default
        if var is None or self._node is None:
            raise KeyError(f"0x{index:04X}:{subindex} is not in the drive's EDS")
        raw = self._node.data_store.get(index, {}).get(subindex)
        decoded = var.decode_raw(raw) if raw is not None else var.default
        assert isinstance(decoded, int)
        self._values[key] = decoded
        return decoded

    def _store(self, index: int, subindex: int, value: int) -> None:
        var = self._var(index, subindex)
        assert var is not None and self._node is not None
        self._node.data_store.setdefault(index, {})[subindex] = var.encode_raw(value)
        self._values[(index, subindex)] = value

    def on_sdo_read(self, index: int, subindex: int, od: ODVariable, **_: Any) -> int | None:
        getter = self._live.get((index, subindex))
        return getter() if getter is not None else None

    def on_sdo_write(self, index: int, subindex: int, od: ODVariable, data: bytes, **_: Any) -> None:
        """LocalNode's write callback: raising SdoAbortedError here makes the server abort with
        that code, and LocalNode stores the data only if this returns."""
        decoded = od.decode_raw(bytes(data))
        if not isinstance(decoded, int):
            return
        self._check_write(index, subindex, decoded, od)
        self._values[(index, subindex)] = decoded
        self._after_write(index, subindex, decoded, self._clock())

    def on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            if self.nmt_state in (NMT_STOPPED, NMT_INITIALISING) or not self._on_bus or self._node is None:
                return  # no SDO in STOPPED: the master's request times out
            self._node.sdo.on_request(can_id, data, timestamp)  # type: ignore[no-untyped-call]

    # ------------------------------------------------------------------ write checks
    def _check_write(self, index: int, subindex: int, value: int, var: ODVariable) -> None:
        if (var.min is not None and value < var.min) or (var.max is not None and value > var.max):
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        pdo = _pdo_of(index)
        if pdo is not None:
            self._check_pdo_write(*pdo, subindex, value)
        elif index == 0x1016:
            self._check_heartbeat_consumer(subindex, value)
        elif (index == 0x1029 and value > 2) or (index == 0x6060 and value not in (MODE_HOMING, MODE_CSP)):
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        elif index == 0x60C2 and subindex == 2 and value != -3:
            raise SdoAbortedError(ABORT_VALUE_RANGE)  # this drive counts interpolation time in ms only

    def _check_pdo_write(self, kind: str, n: int, is_mapping: bool, subindex: int, value: int) -> None:
        cob = self.value(_comm_index(kind, n), 1)
        valid = not cob & COB_INVALID
        if is_mapping:
            self._check_mapping_write(kind, n, subindex, value, valid)
        elif subindex == 1:
            self._check_cob_write(cob, value)
        elif valid:
            raise SdoAbortedError(ABORT_DEVICE_STATE)  # CiA 301: only while the PDO is invalid
        elif subindex == 2 and not (value <= 240 or value in (254, 255)):
            raise SdoAbortedError(ABORT_VALUE_RANGE)  # no RTR-only types on this drive

    @staticmethod
    def _check_cob_write(old: int, new: int) -> None:
        if new & COB_RESERVED_BITS:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        old_valid, new_valid = not old & COB_INVALID, not new & COB_INVALID
        if old_valid and new_valid and (new & 0x7FF) != (old & 0x7FF):
            raise SdoAbortedError(ABORT_DEVICE_STATE)
        if new_valid and _restricted(new & 0x7FF):
            raise SdoAbortedError(ABORT_VALUE_RANGE)

    def _check_mapping_write(self, kind: str, n: int, subindex: int, value: int, valid: bool) -> None:
        if valid:
            raise SdoAbortedError(ABORT_DEVICE_STATE)
        if subindex != 0:
            if self.value(_map_index(kind, n), 0) != 0:
                raise SdoAbortedError(ABORT_DEVICE_STATE)
            return
        if value > 8:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        entries = [self.value(_map_index(kind, n), k) for k in range(1, value + 1)]
        for entry in entries:
            var = self._var(entry >> 16, (entry >> 8) & 0xFF)
            direction_ok = var is not None and (var.writable if kind == "rpdo" else var.readable)
            if var is None or not var.pdo_mappable or not direction_ok or len(var) != entry & 0xFF:
                raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        if sum(entry & 0xFF for entry in entries) > 64:
            raise SdoAbortedError(ABORT_PDO_LENGTH)

    def _check_heartbeat_consumer(self, subindex: int, value: int) -> None:
        if value >> 24:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        node, ms = (value >> 16) & 0xFF, value & 0xFFFF
        if node == 0 or ms == 0:
            return
        for sub in self._hb_subs():
            other = self.value(0x1016, sub)
            if sub != subindex and (other >> 16) & 0xFF == node and other & 0xFFFF:
                raise SdoAbortedError(ABORT_INCOMPATIBLE)  # CiA 301: one entry per node

    def _hb_subs(self) -> list[int]:
        record = self.od.get(0x1016)
        if not isinstance(record, ODArray | ODRecord):
            return []  # no heartbeat consumer in this EDS
        return [s for s in record.subindices if s]

    # ------------------------------------------------------------------ effects of writes
    def _after_write(self, index: int, subindex: int, value: int, now: float) -> None:
        pdo = _pdo_of(index)
        if pdo is not None:
            self._after_pdo_write(pdo[0], pdo[1], now)
        elif index == 0x1016:
            self._resubscribe()
        elif index == 0x1017:
            self._hb_next = now + value / 1000.0 if value else None
        elif index == 0x2000:
            self.node_id_written = self._pending_node_id = value
        elif index == 0x2001:
            self.bitrate_written = value
        elif index == 0x6040:
            self._set_controlword(value, now)
        elif index == 0x6060:
            self._mode_pending = (value, now + self.params.mode_delay_s)
        elif index == 0x607A:
            self._target_new = True

    def _after_pdo_write(self, kind: PdoKind, n: int, now: float) -> None:
        runtime = (self._rpdo if kind == "rpdo" else self._tpdo)[n]
        runtime.sync_count = 0
        runtime.last_received = runtime.pending = runtime.last_data = None
        runtime.next_due = self._event_due(n, now) if kind == "tpdo" else None
        if kind == "rpdo":
            self._resubscribe()

    def _event_due(self, n: int, now: float) -> float | None:
        timer_ms = self.value(_comm_index("tpdo", n), 5, default=0)
        return now + timer_ms / 1000.0 if timer_ms else None

    # ------------------------------------------------------------------ subscriptions
    def _resubscribe(self) -> None:
        """Listen on the COB-IDs of the valid RPDOs and of the nodes whose heartbeat is consumed."""
        wanted: dict[int, Callable[[int, bytearray, float], None]] = {}
        for n in range(1, PDO_COUNT + 1):
            cob = self.value(_comm_index("rpdo", n), 1)
            if not cob & COB_INVALID:
                wanted[cob & 0x7FF] = self.on_rpdo
        monitors: dict[int, _HeartbeatMonitor] = {}
        for sub in self._hb_subs():
            entry = self.value(0x1016, sub)
            node, ms = (entry >> 16) & 0xFF, entry & 0xFFFF
            if 0 < node <= 127 and ms and node != self.node_id:
                monitors[node] = _HeartbeatMonitor(ms / 1000.0)
                wanted[0x700 + node] = self.on_heartbeat
        self._hb_monitors = monitors
        for cob, callback in list(self._subscribed.items()):
            if wanted.get(cob) != callback:
                self._network.unsubscribe(cob, callback)
                del self._subscribed[cob]
        for cob, callback in wanted.items():
            if cob not in self._subscribed:
                self._network.subscribe(cob, callback)
                self._subscribed[cob] = callback

    def _unsubscribe_all(self) -> None:
        for cob, callback in self._subscribed.items():
            self._network.unsubscribe(cob, callback)
        self._subscribed.clear()

    # ------------------------------------------------------------------ NMT
    def on_nmt(self, command: int, now: float) -> None:
        if command == 0x01 and self.nmt_state in (NMT_PRE_OPERATIONAL, NMT_STOPPED):
            self._set_nmt(NMT_OPERATIONAL, now)
        elif command == 0x02:
            self._set_nmt(NMT_STOPPED, now)
        elif command == 0x80:
            self._set_nmt(NMT_PRE_OPERATIONAL, now)
        elif command == 0x81:
            self._reset_node(now)
        elif command == 0x82:
            self._reset_communication(now)

    def _set_nmt(self, state: int, now: float) -> None:
        old, self.nmt_state = self.nmt_state, state
        if old == state:
            return
        if old == NMT_OPERATIONAL:
            for runtime in self._rpdo.values():
                runtime.last_received = runtime.pending = None  # no PDOs expected any more
        if state == NMT_OPERATIONAL:
            for n, runtime in self._tpdo.items():
                runtime.sync_count, runtime.last_data = 0, None
                runtime.next_due = self._event_due(n, now)

    # ------------------------------------------------------------------ frames
    def _send(self, can_id: int, data: bytes) -> None:
        try:
            self._network.send_message(can_id, data)
        except can.CanError as exc:
            self.internal_errors.append(f"send 0x{can_id:03X}: {exc!r}")

    def _send_emcy(self, code: int, mfr: bytes = b"") -> None:
        if self.nmt_state in (NMT_STOPPED, NMT_INITIALISING) or not self._on_bus or self._node is None:
            return  # CiA 301: no EMCY while STOPPED
        register = self._error_register()
        try:
            self._node.emcy.send(code, register, mfr)
        except can.CanError as exc:
            self.internal_errors.append(f"EMCY 0x{code:04X}: {exc!r}")
            return
        self.emcys_sent.append((code, register))

    def _error_register(self) -> int:
        register = self._fault_register
        for bits in self._errors.values():
            register |= bits
        return register

    def _raise_error(self, code: int, register: int, mfr: bytes = b"") -> None:
        if code not in self._errors:
            self._errors[code] = register
            self._send_emcy(code, mfr)

    def _clear_error(self, code: int) -> None:
        if self._errors.pop(code, None) is not None:
            self._send_emcy(EMCY_RESET)

    # ------------------------------------------------------------------ SYNC and PDOs
    def on_sync(self, now: float) -> None:
        self.counters.syncs += 1
        if self.nmt_state not in (NMT_PRE_OPERATIONAL, NMT_OPERATIONAL):
            return
        self._advance(now)
        if self.nmt_state == NMT_OPERATIONAL:
            for n, runtime in self._rpdo.items():
                if runtime.pending is not None:
                    data, runtime.pending = runtime.pending, None
                    self._apply_rpdo(n, data, now)
        self._apply_csp_target()
        self._sync_warning()
        self._step_state(now)
        if self.nmt_state == NMT_OPERATIONAL:
            self._send_sync_tpdos()

    def _send_sync_tpdos(self) -> None:
        for n, runtime in self._tpdo.items():
            cob = self.value(_comm_index("tpdo", n), 1)
            ttype = self.value(_comm_index("tpdo", n), 2)
            if cob & COB_INVALID or ttype > 240:
                continue
            data = self._pack_tpdo(n)
            if ttype == 0:  # acyclic synchronous: at the SYNC, when the data changed
                due = data != runtime.last_data
            else:
                runtime.sync_count += 1
                due = runtime.sync_count >= ttype
            if due:
                runtime.sync_count = 0
                self._send_tpdo(n, cob, data)

    def _send_tpdo(self, n: int, cob: int, data: bytes) -> None:
        runtime = self._tpdo[n]
        self._send(cob & 0x7FF, data)
        runtime.last_data, runtime.last_sent_at = data, self._clock()
        self.counters.tpdos_sent[n] += 1

    def _mapping(self, kind: str, n: int) -> list[tuple[int, int, int]]:
        index = _map_index(kind, n)
        entries = (self.value(index, k) for k in range(1, self.value(index, 0) + 1))
        return [(e >> 16, (e >> 8) & 0xFF, e & 0xFF) for e in entries]

    def _pack_tpdo(self, n: int) -> bytes:
        out = bytearray()
        for index, subindex, bits in self._mapping("tpdo", n):
            var = self._var(index, subindex)
            assert var is not None  # sub0 could only be set to entries that exist
            out += var.encode_raw(self.value(index, subindex))[: bits // 8]
        return bytes(out)

    def on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            try:
                self._receive_rpdo(can_id, bytes(data), self._clock())
            except Exception as exc:
                self.internal_errors.append(f"RPDO 0x{can_id:03X}: {exc!r}")
                log.exception("foreign drive %d: RPDO", self.node_id)

    def _receive_rpdo(self, can_id: int, data: bytes, now: float) -> None:
        if self.nmt_state != NMT_OPERATIONAL:
            return
        # masking with the invalid bit too: only a valid RPDO's COB-ID can equal the frame's id
        n = next((k for k in range(1, PDO_COUNT + 1)
                  if self.value(_comm_index("rpdo", k), 1) & (COB_INVALID | 0x7FF) == can_id), None)
        if n is None:
            return
        if len(data) != sum(bits for *_, bits in self._mapping("rpdo", n)) // 8:
            self._raise_error(EMCY_PDO_LENGTH, REG_COMMUNICATION, bytes([n]))
            return  # a PDO not matching its mapping is not processed
        self._clear_error(EMCY_PDO_LENGTH)
        self._clear_error(EMCY_RPDO_TIMEOUT)
        self.counters.rpdos_received[n] += 1
        runtime = self._rpdo[n]
        runtime.last_received = now
        if self.value(_comm_index("rpdo", n), 2) <= 240:
            runtime.pending = data  # synchronous: acts at the next SYNC
        else:
            self._apply_rpdo(n, data, now)

    def _apply_rpdo(self, n: int, data: bytes, now: float) -> None:
        offset = 0
        for index, subindex, bits in self._mapping("rpdo", n):
            var = self._var(index, subindex)
            assert var is not None
            chunk, offset = data[offset: offset + bits // 8], offset + bits // 8
            decoded = var.decode_raw(chunk)
            assert isinstance(decoded, int)
            try:
                self._check_write(index, subindex, decoded, var)
            except SdoAbortedError:
                continue  # e.g. an unsupported mode by PDO: ignored like by SDO
            self._store(index, subindex, decoded)
            self._after_write(index, subindex, decoded, now)

    # ------------------------------------------------------------------ heartbeat consumer
    def on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            monitor = self._hb_monitors.get(can_id - 0x700)
            if monitor is None:
                return
            monitor.last_seen, monitor.timed_out = self._clock(), False
            if not any(m.timed_out for m in self._hb_monitors.values()):
                self._clear_error(EMCY_HEARTBEAT)

    def _check_heartbeats(self, now: float) -> None:
        for node, monitor in self._hb_monitors.items():
            if monitor.last_seen is not None and now - monitor.last_seen > monitor.time_s:
                monitor.last_seen, monitor.timed_out = None, True
                self.counters.heartbeat_timeouts += 1
                self._communication_error(EMCY_HEARTBEAT, bytes([node]), now)

    def timeout_due(self, now: float) -> bool:
        """Whether a heartbeat-consumer or RPDO time-out would be judged now."""
        with self._lock:
            for monitor in self._hb_monitors.values():
                if monitor.last_seen is not None and now - monitor.last_seen > monitor.time_s:
                    return True
            if self.nmt_state != NMT_OPERATIONAL:
                return False
            for n, runtime in self._rpdo.items():
                timeout_ms = self.value(_comm_index("rpdo", n), 5, default=0)
                if timeout_ms and runtime.last_received is not None \
                        and now - runtime.last_received > timeout_ms / 1000.0:
                    return True
        return False

    def _check_rpdo_timeouts(self, now: float) -> None:
        if self.nmt_state != NMT_OPERATIONAL:
            return
        for n, runtime in self._rpdo.items():
            timeout_ms = self.value(_comm_index("rpdo", n), 5, default=0)
            if timeout_ms and runtime.last_received is not None \
                    and now - runtime.last_received > timeout_ms / 1000.0:
                runtime.last_received = None  # re-armed by the next RPDO
                self.counters.rpdo_timeouts += 1
                self._communication_error(EMCY_RPDO_TIMEOUT, bytes([n]), now)

    def _communication_error(self, code: int, mfr: bytes, now: float) -> None:
        """EMCY, then 0x1029:1 for NMT and 0x6007 for the motion."""
        self._raise_error(code, REG_COMMUNICATION, mfr)
        behaviour = self.value(0x1029, 1, default=1)
        if behaviour == 0 and self.nmt_state == NMT_OPERATIONAL:
            self._set_nmt(NMT_PRE_OPERATIONAL, now)
        elif behaviour == 2:
            self._set_nmt(NMT_STOPPED, now)
        option = self.value(0x6007, default=0)
        if option == 1:
            self._enter_fault(code, REG_COMMUNICATION, ramp=False)
        elif option == 2 and self._state in VOLTAGE_ENABLED_STATES:
            self._set_state(S.SWITCH_ON_DISABLED)
        elif option == 3 and self._state in VOLTAGE_ENABLED_STATES:
            self._enter_fault(code, REG_COMMUNICATION, ramp=self._state == S.OPERATION_ENABLED)

    # ------------------------------------------------------------------ EMCY warning mid-run
    def _sync_warning(self) -> None:
        if self._warn_left is not None:
            self._warn_left -= 1
            if self._warn_left <= 0:
                self._warn_left = None
                self._clear_error(EMCY_CAN_PASSIVE)
            return
        after = self.params.warn_after_syncs
        if after is None or self._warned or self._state != S.OPERATION_ENABLED:
            return
        self._oe_syncs += 1
        if self._oe_syncs >= after:
            self._warned = True
            self._warn_left = self.params.warn_syncs
            self._raise_error(EMCY_CAN_PASSIVE, REG_COMMUNICATION)

    # ------------------------------------------------------------------ CiA 402 state machine
    def _set_controlword(self, controlword: int, now: float) -> None:
        old, self._cw = self._cw, controlword
        if controlword & 0x80 and not old & 0x80:
            self._fault_reset()
        if controlword & 0x10 and not old & 0x10:
            self._start_homing()
        elif old & 0x10 and not controlword & 0x10 and self._homing == "running":
            self._stop_homing("interrupted")
        self._step_state(now)

    def _fault_reset(self) -> None:
        if self._state != S.FAULT:
            return
        self._set_state(S.SWITCH_ON_DISABLED)
        self._fault_code = self._fault_register = 0
        self._fe_latched = False
        self._errors.clear()
        self._send_emcy(EMCY_RESET)  # the errors are gone: error register 0

    def _set_state(self, new: State402) -> None:
        if self._state == S.OPERATION_ENABLED and new != S.OPERATION_ENABLED and self._homing == "running":
            self._stop_homing("interrupted")
        if new != S.SWITCHED_ON:
            self._enable_since = None
        if new == S.OPERATION_ENABLED:
            self._enter_csp_or_homing()
        self._state = new

    def _step_state(self, now: float) -> None:
        command = decode_command(self._cw)
        state = self._state
        if state == S.NOT_READY_TO_SWITCH_ON:
            self._set_state(S.SWITCH_ON_DISABLED)  # self-test done
        elif state == S.SWITCH_ON_DISABLED and command == "shutdown":
            self._set_state(S.READY_TO_SWITCH_ON)
        elif state == S.READY_TO_SWITCH_ON:
            self._step_ready(command, now)
        elif state == S.SWITCHED_ON:
            self._step_switched_on(command, now)
        elif state == S.OPERATION_ENABLED:
            self._step_enabled(command)
        elif state == S.QUICK_STOP_ACTIVE:
            self._step_quick_stop(command)
        elif state == S.FAULT_REACTION_ACTIVE and self._ramp_v is None:
            self._set_state(S.FAULT)

    def _step_ready(self, command: Command | None, now: float) -> None:
        if command in ("switch_on", "enable_operation"):
            self._set_state(S.SWITCHED_ON)
            self._step_switched_on(command, now)
        elif command in ("disable_voltage", "quick_stop"):
            self._set_state(S.SWITCH_ON_DISABLED)

    def _step_switched_on(self, command: Command | None, now: float) -> None:
        if command == "enable_operation":
            # brake release and commutation finding: seconds, not cycles
            if self._enable_since is None:
                self._enable_since = now
            if now - self._enable_since >= self.params.enable_delay_s:
                self._set_state(S.OPERATION_ENABLED)
            return
        self._enable_since = None
        if command == "shutdown":
            self._set_state(S.READY_TO_SWITCH_ON)
        elif command in ("disable_voltage", "quick_stop"):
            self._set_state(S.SWITCH_ON_DISABLED)

    def _step_enabled(self, command: Command | None) -> None:
        if command == "switch_on":
            self._set_state(S.SWITCHED_ON)
        elif command == "shutdown":
            self._set_state(S.READY_TO_SWITCH_ON)
        elif command == "disable_voltage":
            self._set_state(S.SWITCH_ON_DISABLED)
        elif command == "quick_stop":
            self._set_state(S.QUICK_STOP_ACTIVE)
            if self.value(0x605A, default=2) == 0:
                self._hold()  # option 0: disable the drive function, no ramp
            else:
                self._start_ramp()

    def _step_quick_stop(self, command: Command | None) -> None:
        option = self.value(0x605A, default=2)
        if command == "disable_voltage":
            self._set_state(S.SWITCH_ON_DISABLED)  # transition 12
        elif self._ramp_v is not None:
            return
        elif option <= 4:
            self._set_state(S.SWITCH_ON_DISABLED)  # transition 12 after the stop
        elif command == "enable_operation":
            self._set_state(S.OPERATION_ENABLED)  # transition 16, options 5..8

    def _enter_fault(self, code: int, register: int, ramp: bool) -> None:
        if self._state in (S.FAULT_REACTION_ACTIVE, S.FAULT):
            return
        self._fault_code, self._fault_register = code, register
        self._set_state(S.FAULT_REACTION_ACTIVE)
        if ramp:
            self._start_ramp()
        else:
            self._hold()

    def _enter_csp_or_homing(self) -> None:
        # a mode starts where the leg stands: no jump when CSP takes over from homing or a stop
        self._hold()
        self._target_new = False
        self._fe_time_s = 0.0
        if self._homing != "attained":
            self._homing = "idle"

    def _apply_mode_display(self, now: float) -> None:
        if self._mode_pending is None or now < self._mode_pending[1]:
            return
        mode, self._mode_pending = self._mode_pending[0], None
        if mode == self._mode_display:
            return
        if self._homing == "running":
            self._stop_homing("interrupted")
        self._mode_display = mode
        if self._state == S.OPERATION_ENABLED:
            self._enter_csp_or_homing()

    def statusword(self) -> int:
        state = self._state
        word = state.value | 0x0200  # bit 9 remote: always
        if state in VOLTAGE_ENABLED_STATES:
            word |= 0x0010
        if self._errors and state not in (S.FAULT, S.FAULT_REACTION_ACTIVE):
            word |= 0x0080  # warning
        if self._mode_display == MODE_CSP:
            word |= self._csp_status_bits()
        elif self._mode_display == MODE_HOMING and state == S.OPERATION_ENABLED:
            word |= {"idle": 0x0400, "interrupted": 0x0400, "running": 0x0000, "attained": 0x1400,
                     "error": 0x2400}[self._homing]
        return word

    def _csp_status_bits(self) -> int:
        bits = 0x2000 if self._fe_latched else 0
        if self._state != S.OPERATION_ENABLED:
            return bits
        following_error = abs(self._demand - self._actual_counts())
        bits |= 0x1000  # the drive follows the command value
        window = self._window()
        if window is not None and following_error > window:
            bits |= 0x2000
        if following_error <= TARGET_WINDOW_COUNTS:
            bits |= 0x0400
        if self._limit_active:
            bits |= 0x0800
        return bits

    # ------------------------------------------------------------------ motion
    def _hold(self) -> None:
        self._demand = self._actual_counts()
        self._ramp_v = None

    def _start_ramp(self) -> None:
        self._demand = self._actual_counts()
        self._ramp_v = self._velocity_m_s * self._counts_per_m_signed

    def _apply_csp_target(self) -> None:
        if not (self._target_new and self._state == S.OPERATION_ENABLED and self._mode_display == MODE_CSP):
            return
        self._target_new = False
        target = self.value(0x607A)
        low, high = self.value(0x607D, 1, default=I32_MIN), self.value(0x607D, 2, default=I32_MAX)
        demand = float(min(max(target, low), high))
        self._limit_active = demand != target
        window = self._window()
        if window is not None and abs(demand - self._demand) > window:
            self._following_error()  # a jump of the demand beyond the window at once
            return
        self._demand = demand
        # the leg's end stops keep stroke_m inside; a demand beyond them shows the master's frame is off
        stroke = self._counts_to_stroke(demand)
        low_s, high_s = self.demand_min_stroke_m, self.demand_max_stroke_m
        self.demand_min_stroke_m = stroke if low_s is None else min(low_s, stroke)
        self.demand_max_stroke_m = stroke if high_s is None else max(high_s, stroke)

    def _window(self) -> int | None:
        """0x6065, or None: following control off (0xFFFFFFFF, CiA 402) or no 0x6065 at all."""
        window = self.value(0x6065, default=0xFFFFFFFF)
        return None if window == 0xFFFFFFFF else window

    def _following_error(self) -> None:
        self.counters.following_errors += 1
        self._fe_latched = True
        self._raise_error(EMCY_FOLLOWING_ERROR, REG_PROFILE)
        self._enter_fault(EMCY_FOLLOWING_ERROR, REG_PROFILE, ramp=False)

    def _start_homing(self) -> None:
        if self._state != S.OPERATION_ENABLED or self._mode_display != MODE_HOMING:
            return
        direction = HOMING_METHODS.get(self.value(0x6098, default=0))
        if direction is None or (direction and self.value(0x6099, 1, default=0) == 0):
            self._stop_homing("error")
        elif direction == 0:
            self._set_home()
        else:
            self._homing, self._homing_v, self._homing_dir = "running", 0.0, direction
            self._demand = self._actual_counts()

    def _stop_homing(self, outcome: Literal["interrupted", "error", "attained"]) -> None:
        self._homing = outcome
        self._hold()

    def _set_home(self) -> None:
        if self.params.encoder == "incremental":
            # the arbitrary power-up offset is gone: 0x607C is where the leg stands now
            self._ref_offset = self.value(0x607C, default=0) - self._counts_per_m_signed * self.stroke_m
        self._referenced = self._homing_attained_once = True
        self._stop_homing("attained")

    def _homing_step(self, dt: float) -> None:
        direction = self._homing_dir  # as started: 0x6098 may be rewritten meanwhile
        speed, accel = float(self.value(0x6099, 1, default=0)), float(self.value(0x609A, default=0))
        self._homing_v = speed if accel == 0 else min(speed, self._homing_v + accel * dt)
        self._demand += direction * self._homing_v * dt
        leg_direction = direction * self.params.polarity
        end = 0.0 if leg_direction < 0 else self.params.stroke_m
        if abs(self.stroke_m - end) < 1e-9:
            self._set_home()  # the limit switch is the leg's mechanical end

    def _ramp_step(self, dt: float) -> None:
        assert self._ramp_v is not None
        step = float(self.value(0x6085, default=1_000_000)) * dt
        v = self._ramp_v
        v = 0.0 if abs(v) <= step else v - math.copysign(step, v)
        self._demand += v * dt
        self._ramp_v = None if v == 0.0 else v

    def _motion_step(self, dt: float) -> None:
        state, mode = self._state, self._mode_display
        if state == S.OPERATION_ENABLED and mode == MODE_CSP:
            pass  # the demand is what the last SYNC set
        elif state == S.OPERATION_ENABLED and mode == MODE_HOMING and self._homing == "running":
            self._homing_step(dt)
        elif state in (S.QUICK_STOP_ACTIVE, S.FAULT_REACTION_ACTIVE) and self._ramp_v is not None:
            self._ramp_step(dt)
        else:
            # brake on / holding: the leg stays exactly (no round trip through counts)
            self._demand, self._velocity_m_s, self._at_end = self._actual_counts(), 0.0, False
            return
        self._plant_step(dt)
        if state == S.OPERATION_ENABLED and mode == MODE_CSP:
            self._check_following(dt)

    def _plant_step(self, dt: float) -> None:
        p = self.params
        target = self._counts_to_stroke(self._demand)
        ds = (target - self.stroke_m) * (1.0 - math.exp(-dt / p.time_constant_s))
        cap = p.max_speed_m_s * dt
        ds = max(-cap, min(cap, ds))
        new = self.stroke_m + ds
        clamped = min(max(new, 0.0), p.stroke_m)
        at_end = clamped != new
        if at_end and not self._at_end:
            self.counters.end_stop_hits += 1
        self._at_end = at_end
        self._velocity_m_s = (clamped - self.stroke_m) / dt
        self.stroke_m = clamped
        self.max_abs_stroke_m = max(self.max_abs_stroke_m, abs(clamped))
        self.min_stroke_m = min(self.min_stroke_m, clamped)

    def _check_following(self, dt: float) -> None:
        window = self._window()
        if window is None or abs(self._demand - self._actual_counts()) <= window:
            self._fe_time_s = 0.0
            return
        self._fe_time_s += dt
        if self._fe_time_s > FOLLOWING_ERROR_TIME_S:
            self._following_error()

    def _advance(self, now: float) -> None:
        """Step the leg up to ``now`` in steps of at most 1 ms (a late tick catches up)."""
        if self._t_plant is None:
            self._t_plant = now
            return
        elapsed = now - self._t_plant
        if elapsed <= 0.0:
            return
        steps = min(max(1, math.ceil(elapsed / 0.001)), 1000)
        for _ in range(steps):
            self._motion_step(elapsed / steps)
        self._t_plant = now

    # ------------------------------------------------------------------ the tick
    def tick(self, now: float) -> None:
        """The 1 ms cycle: leg, mode display, state machine, heartbeats, time-outs, event TPDOs."""
        if not self._on_bus:
            return
        held = self._last_tick is not None and now - self._last_tick > HELD_TICK_S
        self._last_tick = now
        self._advance(now)
        self._apply_mode_display(now)
        self._step_state(now)
        self._produce_heartbeat(now)
        if held:
            # This process was held by the host (a real drive's loop never is): frames that came
            # meanwhile wait in the receiver, unhandled, so silence now proves nothing. The
            # watches start over from here rather than blame the master.
            self._rearm_watches(now)
        self._check_heartbeats(now)
        self._check_rpdo_timeouts(now)
        self._send_event_tpdos(now)

    def _rearm_watches(self, now: float) -> None:
        self.counters.held_ticks += 1
        for monitor in self._hb_monitors.values():
            if monitor.last_seen is not None:
                monitor.last_seen = now
        for runtime in self._rpdo.values():
            if runtime.last_received is not None:
                runtime.last_received = now

    def _produce_heartbeat(self, now: float) -> None:
        if self._hb_next is None or now < self._hb_next:
            return
        self._send(0x700 + self.node_id, bytes([self.nmt_state]))
        period = self.value(0x1017, default=0) / 1000.0
        self._hb_next = self._hb_next + period if self._hb_next + period > now else now + period

    def _send_event_tpdos(self, now: float) -> None:
        if self.nmt_state != NMT_OPERATIONAL:
            return
        for n, runtime in self._tpdo.items():
            comm = _comm_index("tpdo", n)
            cob = self.value(comm, 1)
            if cob & COB_INVALID or self.value(comm, 2) < 254 or runtime.next_due is None:
                continue
            inhibit_s = self.value(comm, 3, default=0) * 100e-6
            if now >= runtime.next_due and now - runtime.last_sent_at >= inhibit_s:
                self._send_tpdo(n, cob, self._pack_tpdo(n))
                runtime.next_due = self._event_due(n, now)

    # ------------------------------------------------------------------ report
    def report(self) -> dict[str, Any]:
        c = self.counters
        return {
            "node_id": self.node_id, "initial_node_id": self.initial_node_id,
            "nmt_state": NMT_NAMES.get(self.nmt_state, str(self.nmt_state)),
            "state": self._state.name, "statusword": self.statusword(), "controlword": self._cw,
            "mode_display": self._mode_display, "stroke_m": self.stroke_m,
            "velocity_m_s": self._velocity_m_s, "position_actual": self.position_actual(),
            "position_demand": _clip_i32(self._demand), "homed": self.homed,
            "homing_attained": self._homing_attained_once, "error_register": self._error_register(),
            "error_code": self._fault_code,
            "sdo_writes": [[i, s, d.hex()] for i, s, d in self.sdo_writes],
            "sdo_aborts": [[i, s, code] for i, s, code in self.sdo_aborts],
            "node_id_written": self.node_id_written, "bitrate_written": self.bitrate_written,
            "emcys": [[code, reg] for code, reg in self.emcys_sent], "syncs": c.syncs,
            "boot_ups": c.boot_ups, "tpdos_sent": {str(k): v for k, v in c.tpdos_sent.items()},
            "rpdos_received": {str(k): v for k, v in c.rpdos_received.items()},
            "rpdo_timeouts": c.rpdo_timeouts, "heartbeat_timeouts": c.heartbeat_timeouts,
            "held_ticks": c.held_ticks,
            "following_errors": c.following_errors, "end_stop_hits": c.end_stop_hits,
            "max_abs_stroke_m": self.max_abs_stroke_m, "min_stroke_m": self.min_stroke_m,
            "demand_min_stroke_m": self.demand_min_stroke_m,
            "demand_max_stroke_m": self.demand_max_stroke_m,
            "internal_errors": list(self.internal_errors),
        }


class ForeignDrives:
    """Several foreign drives on one canopen Network (one python-can bus) and their tick thread."""

    def __init__(self, params: Iterable[ForeignParams], *, interface: str = "virtual",
                 channel: str = "foreign-drives", bus: can.BusABC | None = None, tick_s: float = 0.001,
                 clock: Callable[[], float] = time.monotonic, **bus_kwargs: Any):
        self.params = list(params)
        ids = [p.node_id for p in self.params]
        if len(set(ids)) != len(ids):
            raise ValueError(f"duplicate node ids {ids}")
        self.interface, self.channel, self.tick_s = interface, channel, tick_s
        self._bus_kwargs = bus_kwargs
        self._clock = clock
        self.lock = threading.RLock()
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05  # canopen's 1 s would hold stop() for up to 1 s
        self.drives = [ForeignDrive(p, self.network, self.lock, clock) for p in self.params]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.started_at: float | None = None
        self.late_ticks = 0
        self.drained = 0  # frames handed over by the tick thread before a time-out check

    def __enter__(self) -> ForeignDrives:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def drive(self, node_id: int) -> ForeignDrive:
        """The drive answering at ``node_id`` now (or constructed with it)."""
        for d in self.drives:
            if d.node_id == node_id:
                return d
        for d in self.drives:
            if d.initial_node_id == node_id:
                return d
        raise KeyError(node_id)

    def start(self) -> ForeignDrives:
        if self._thread is not None:
            return self
        if self.network.bus is None:
            self.network.connect(interface=self.interface, channel=self.channel, **self._bus_kwargs)
        else:
            self.network.connect()
        self.network.subscribe(0x000, self._on_nmt)
        self.network.subscribe(0x080, self._on_sync)
        with self.lock:
            for d in self.drives:
                d.power_up()  # each sends its boot-up: it just got power
        self.started_at = self._clock()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="foreign-drives-tick", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=10)
        self._thread = None
        with self.lock:
            for d in self.drives:
                d.shutdown()
        self.network.unsubscribe(0x000, self._on_nmt)
        self.network.unsubscribe(0x080, self._on_sync)
        self.network.disconnect()

    def drain(self) -> int:
        """Hand over the frames already waiting on the bus, in this thread: a drive's CAN
        interrupt would have taken them; a receiver thread starved by the host has not yet.
        Called before a time-out is judged, so silence means the master's, not this host's."""
        bus = self.network.bus
        n = 0
        while bus is not None and n < 512:
            try:
                msg = bus.recv(timeout=0)
            except Exception:  # the bus went away meanwhile: nothing to hand over
                return n
            if msg is None:
                break
            self.network.notify(msg.arbitration_id, msg.data, msg.timestamp)
            n += 1
        self.drained += n
        return n

    def _run(self) -> None:
        next_at = self._clock()
        while not self._stop.is_set():
            now = self._clock()
            if any(d.timeout_due(now) for d in self.drives):
                with self.lock:
                    self.drain()
                now = self._clock()
            with self.lock:
                for d in self.drives:
                    try:
                        d.tick(now)
                    except Exception as exc:
                        d.internal_errors.append(f"tick: {exc!r}")
                        log.exception("foreign drive %d: tick", d.node_id)
            next_at += self.tick_s
            delay = next_at - self._clock()
            if delay < -0.1:  # starved host: do not try to run the missed ticks at once
                self.late_ticks += 1
                next_at = self._clock()
            self._stop.wait(max(delay, 0.0))

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) < 2:
            return
        command, target = data[0], data[1]
        with self.lock:
            now = self._clock()
            for d in list(self.drives):
                if target in (0, d.node_id):
                    self._guarded(d, "NMT", d.on_nmt, command, now)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) > 1:
            return
        with self.lock:
            now = self._clock()
            for d in self.drives:
                self._guarded(d, "SYNC", d.on_sync, now)

    @staticmethod
    def _guarded(drive: ForeignDrive, what: str, call: Callable[..., None], *args: Any) -> None:
        # canopen's listener would only log an exception; the report must show it
        try:
            call(*args)
        except Exception as exc:
            drive.internal_errors.append(f"{what}: {exc!r}")
            log.exception("foreign drive %d: %s", drive.node_id, what)

    def report(self) -> dict[str, Any]:
        with self.lock:
            return {
                "interface": self.interface, "channel": self.channel, "tick_s": self.tick_s,
                "uptime_s": None if self.started_at is None else self._clock() - self.started_at,
                "late_ticks": self.late_ticks, "drained": self.drained,
                "drives": {str(d.initial_node_id): d.report() for d in self.drives},
            }
