"""Finding drives on a bus and reading what bring-up would do to them (read-only).

:func:`scan` listens for boot-ups and heartbeats, asks every node id for 0x1000
by SDO (as canopen's ``network.scanner`` does, but with the answers' bytes kept)
and runs an LSS fast scan for nodes without a node id. :func:`probe` reads one
node's identity and every object of its bring-up plan (:mod:`hil.canmaster.plan`)
and says, beside each current value, what bring-up would do. Nothing here
sends NMT or writes an object unless ``configure`` asks for the plan to be applied.
"""

from __future__ import annotations

import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import canopen
from canopen.lss import LssError
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from hil.canmaster import bringup
from hil.canmaster import objects as od
from hil.canmaster.bus import BusSettings, MasterNetwork, open_bus
from hil.canmaster.plan import Identity, Kind, Policy, Step, configuration_steps
from hil.config import Config
from hil.errors import BackendError


@dataclass
class Found:
    node: int
    how: set[str] = field(default_factory=set)  # "boot-up", "heartbeat", "sdo"
    nmt_state: str | None = None
    device_type: int | None = None
    sdo_abort: int | None = None
    identity: dict[str, str | None] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"node": self.node, "found_by": sorted(self.how), "nmt_state": self.nmt_state,
                "device_type": None if self.device_type is None else f"0x{self.device_type:08X}",
                "cia402": None if self.device_type is None else self.device_type & 0xFFFF == od.PROFILE_402,
                "sdo_abort": None if self.sdo_abort is None else f"0x{self.sdo_abort:08X}",
                **self.identity}


@dataclass
class ScanResult:
    bus: str
    nodes: dict[int, Found]
    lss: dict[str, Any]
    error_frames: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return {"bus": self.bus, "nodes": [f.as_dict() for f in sorted(self.nodes.values(),
                                                                        key=lambda f: f.node)],
                "lss": self.lss, "error_frames": self.error_frames}


def _network(settings: BusSettings) -> MasterNetwork:
    net = MasterNetwork(open_bus(settings))
    net.start()
    return net


def scan(settings: BusSettings, *, ids: range = range(1, 128), listen_s: float = 1.5,
         sdo_wait_s: float = 0.3, lss: bool = True, sdo_timeout_s: float = 0.5) -> ScanResult:
    """Who is on the bus: boot-ups/heartbeats heard in ``listen_s``, SDO answers to 0x1000 of
    each id in ``ids``, then the identity of each node that answered, then LSS."""
    net = _network(settings)
    found: dict[int, Found] = {}
    lock = threading.Lock()

    def get(n: int) -> Found:
        return found.setdefault(n, Found(n))

    def on_heartbeat(can_id: int, data: bytearray, _t: float) -> None:
        if len(data) != 1:
            return
        state = data[0] & 0x7F
        with lock:
            f = get(can_id - od.COB_HEARTBEAT)
            f.how.add("boot-up" if state == od.HB_BOOTUP else "heartbeat")
            f.nmt_state = od.NMT_STATE_NAMES.get(state, f"0x{state:02X}")

    def on_sdo(can_id: int, data: bytearray, _t: float) -> None:
        if len(data) != 8 or bytes(data[1:4]) != b"\x00\x10\x00":
            return
        with lock:
            f = get(can_id - od.COB_SDO_TX)
            f.how.add("sdo")
            if data[0] == 0x80:
                f.sdo_abort = struct.unpack_from("<I", data, 4)[0]
            elif data[0] & 0xE0 == 0x40:
                f.device_type = struct.unpack_from("<I", data, 4)[0]

    try:
        for n in range(1, 128):
            net.subscribe(od.COB_HEARTBEAT + n, on_heartbeat)
            net.subscribe(od.COB_SDO_TX + n, on_sdo)
        time.sleep(listen_s)
        for n in ids:
            net.send_message(od.COB_SDO_RX + n, bringup.SDO_UPLOAD_DEVICE_TYPE)
            time.sleep(0.0005)  # a burst of 127 frames would overrun small adapters' queues
        time.sleep(sdo_wait_s)
        for n in range(1, 128):
            net.unsubscribe(od.COB_SDO_TX + n, on_sdo)
        for n, f in sorted(found.items()):
            if "sdo" in f.how and f.sdo_abort is None:
                node = canopen.RemoteNode(n, canopen.ObjectDictionary())  # type: ignore[no-untyped-call]
                node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
                net.add_node(node)
                f.identity = _identity_of(node)
        lss_out = _lss_scan(net) if lss else {"ran": False}
        return ScanResult(settings.describe(), found, lss_out, net.errors.as_dict())
    finally:
        net.close()


def _identity_of(node: canopen.RemoteNode) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for sub, name in ((1, "vendor_id"), (2, "product_code"), (3, "revision"), (4, "serial")):
        try:
            out[name] = f"0x{bringup.try_read(node, od.IDENTITY, sub, 4) or 0:08X}"
        except BackendError:
            out[name] = None
    vendor, product = out.get("vendor_id"), out.get("product_code")
    out["own_drive"] = str(vendor == f"0x{od.OWN_VENDOR_ID:08X}"
                           and product == f"0x{od.OWN_PRODUCT_CODE:08X}").lower()
    return out


def _lss_scan(net: MasterNetwork) -> dict[str, Any]:
    """LSS fast scan (CiA 305): finds a node in LSS mode without a valid node id."""
    try:
        ok, ident = net.lss.fast_scan()  # type: ignore[no-untyped-call]
    except (LssError, SdoCommunicationError, OSError) as exc:
        return {"ran": True, "error": str(exc)}
    if not ok or ident is None:
        return {"ran": True, "unconfigured": []}
    names = ("vendor_id", "product_code", "revision", "serial")
    return {"ran": True, "unconfigured": [{k: f"0x{v:08X}" for k, v in zip(names, ident, strict=False)}]}


# -- probe ----------------------------------------------------------------------------------
@dataclass
class ProbeRow:
    key: str
    what: str
    policy: str
    current: str
    planned: str
    action: str

    def as_dict(self) -> dict[str, str]:
        return dict(self.__dict__)


def _read_raw(node: canopen.RemoteNode, step: Step) -> tuple[int | None, str]:
    try:
        return bringup._upload(node, step.index, step.sub, step.size, step.signed), ""
    except bringup.SdoRefused as exc:
        return None, "absent" if exc.absent else f"refused: {exc}"


def _fmt(step: Step, value: int) -> str:
    hexed = 0x1400 <= step.index < 0x1C00 or step.index == od.HB_CONSUMER
    return f"0x{value:08X}" if hexed else str(value)


def _row(node: canopen.RemoteNode, step: Step) -> ProbeRow:
    current, why = _read_raw(node, step)
    cur = why if current is None else _fmt(step, current)
    required = step.policy is Policy.REQUIRED
    if step.kind is Kind.INVALIDATE:
        planned = "not valid (bit 31)"
        if current is None:
            action = "REFUSE: missing" if required else "nothing (no such PDO)"
        elif current & od.PDO_INVALID:
            action = "nothing (already not valid)"
        else:
            action = f"write 0x{current | od.PDO_INVALID:08X}"
        cur = cur if current is None else f"0x{current:08X}"
        return ProbeRow(step.key, step.what, step.policy.value, cur, planned, action)
    if step.kind is Kind.INTERPOLATION:
        idx, _ = _read_raw(node, Step(step.index, 2, 1, True, Kind.READ, step.policy, None, ""))
        cur = why if current is None else f"{current} x 10^{idx}"
        planned = f"{step.value} x 10^{step.index_value}"
        action = ("skip (optional, absent)" if current is None
                  else "nothing (already)" if (current, idx) == (step.value, step.index_value)
                  else "write both, read back")
        return ProbeRow("0x60C2:1-2", step.what, step.policy.value, cur, planned, action)
    planned = "" if step.value is None else _fmt(step, step.value)
    if step.kind is Kind.READ:
        action = "read"
    elif current is None and why == "absent":
        action = "REFUSE: missing" if required else "skip (optional, absent)"
    elif current == step.value:
        action = "nothing (already)"
    else:
        action = f"write {step.value}" + (", read back" if step.readback else "")
    return ProbeRow(step.key, step.what, step.policy.value, cur, planned, action)


def probe(settings: BusSettings, config: Config, node_id: int, period_s: float, *,
          configure: bool = False) -> dict[str, Any]:
    """One node: its identity, each object of its plan with current value and what bring-up
    would do, and where its position is in its leg's frame. ``configure``: apply the plan's
    writes (PRE-OPERATIONAL configuration only: no NMT start, nothing enabled)."""
    c = config.can
    if node_id not in c.node_ids:
        raise BackendError(f"can probe: node {node_id} is not in [can] node_ids {list(c.node_ids)}: "
                           "the plan is per leg (give --config with the drive table)")
    leg = list(c.node_ids).index(node_id)
    plan = bringup.leg_plan(config, leg, period_s)
    net = _network(settings)
    try:
        node = canopen.RemoteNode(node_id, canopen.ObjectDictionary())  # type: ignore[no-untyped-call]
        node.sdo.RESPONSE_TIMEOUT = c.sdo_timeout_s
        net.add_node(node)
        try:
            device = bringup.sdo_read(node, od.DEVICE_TYPE, 0, 4)
        except BackendError as exc:
            raise BackendError(f"can probe: node {node_id} does not answer SDO on {settings.describe()}: "
                               f"{exc}") from None
        ids = {k: bringup.try_read(node, od.IDENTITY, s, 4) for k, s in
               (("vendor", 1), ("product", 2), ("revision", 3), ("serial", 4))}
        identity = Identity(device, ids["vendor"] or 0, ids["product"], ids["revision"], ids["serial"])
        modes = bringup.try_read(node, od.SUPPORTED_MODES, 0, 4)
        rows = [_row(node, s) for s in configuration_steps(plan, identity)]
        actual = bringup.sdo_read(node, od.POSITION_ACTUAL, 0, 4, signed=True)
        stroke = plan.units.stroke_m(actual)
        in_stroke = -bringup.AT_END_TOLERANCE_M <= stroke <= plan.stroke_m + bringup.AT_END_TOLERANCE_M
        out: dict[str, Any] = {
            "node": node_id, "leg": leg + 1, "bus": settings.describe(),
            "identity": identity.as_dict(),
            "supported_modes": None if modes is None else f"0x{modes:08X}",
            "csp": bool(modes and modes & od.SUPPORTED_CSP),
            "homing_mode": bool(modes and modes & od.SUPPORTED_HOMING),
            "units": plan.units.describe(), "homing": plan.homing,
            "position_actual_counts": actual, "position_stroke_mm": round(1000 * stroke, 3),
            "reference": ("homing at bring-up" if plan.homing == "cia402" else
                          "in the stroke" if in_stroke else "OUTSIDE the stroke: bring-up refuses"),
            "objects": [r.as_dict() for r in rows],
        }
        guards = [r.key for r in rows if r.key in ("0x1016:1", "0x6007:0", "0x1400:5")
                  and not r.current.startswith(("absent", "refused"))]
        out["stops_by_itself_via"] = guards
        if configure:
            done = bringup.configure(node, plan, identity, state_timeout_s=c.state_timeout_s,
                                     now=time.monotonic, pause=time.sleep)
            out["configured"] = {"written": done.done, "warnings": done.warnings}
        return out
    except (SdoAbortedError, SdoCommunicationError) as exc:
        raise BackendError(f"can probe: node {node_id}: {exc}") from None
    finally:
        net.close()
