"""What bring-up does to one drive, as data: every object the master reads or writes.

The plan is built apart from sending it (:mod:`hil.canmaster.bringup` sends it,
``stewart-hil can probe`` shows it beside each object's current value). Each
step has a policy:

- ``required``: a drive that lacks or refuses it is not brought up (exit 5);
- ``optional``: a drive that lacks it gets a warning and goes on (CiA 402 makes
  0x6066, 0x607D, 0x605A, 0x60C2, 0x1016 and the rest optional);
- ``verify``: read only, compared with what the master needs.

Values are in the drive's own units (:mod:`hil.canmaster.units`). The
manufacturer area (0x2000-0x5FFF) means something else on every make, so this
project's objects there are only in the plan of this project's own drive,
told by its identity (0x1018).

Pure: no bus.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from hil.canmaster import objects as od
from hil.canmaster.units import LegUnits


class Policy(Enum):
    REQUIRED = "required"
    OPTIONAL = "optional"
    VERIFY = "verify"


class Kind(Enum):
    WRITE = "write"  # write value (and read it back if readback)
    READ = "read"  # read, nothing written
    INVALIDATE = "invalidate"  # read a PDO's COB-ID, write it back with bit 31 (not valid)
    INTERPOLATION = "interpolation"  # 0x60C2 value and index, read back (see bringup)


@dataclass(frozen=True)
class Step:
    index: int
    sub: int
    size: int  # bytes
    signed: bool
    kind: Kind
    policy: Policy
    value: int | None
    what: str  # why the master touches it, for messages and the probe table
    readback: bool = False
    index_value: int | None = None  # INTERPOLATION: 0x60C2:2 (value is 0x60C2:1)

    @property
    def key(self) -> str:
        return f"0x{self.index:04X}:{self.sub}"


@dataclass(frozen=True)
class Identity:
    """0x1000 and 0x1018 of a node (None where the drive has no such sub-index)."""

    device_type: int
    vendor_id: int
    product_code: int | None = None
    revision: int | None = None
    serial: int | None = None

    @property
    def own(self) -> bool:
        """This project's drive (firmware_proto): its manufacturer objects may be written."""
        return self.vendor_id == od.OWN_VENDOR_ID and self.product_code == od.OWN_PRODUCT_CODE

    def as_dict(self) -> dict[str, str | None]:
        def hx(v: int | None) -> str | None:
            return None if v is None else f"0x{v:08X}"
        return {"device_type": hx(self.device_type), "vendor_id": hx(self.vendor_id),
                "product_code": hx(self.product_code), "revision": hx(self.revision),
                "serial": hx(self.serial), "own_drive": str(self.own).lower()}


@dataclass(frozen=True)
class LegPlan:
    """The inputs of one drive's plan, from the config (see :func:`leg_plan`)."""

    node: int
    units: LegUnits
    period_s: float
    stroke_m: float
    master_id: int
    heartbeat_ms: int
    consumer_ms: int
    following_window_m: float
    following_timeout_ms: int
    rpdo_timeout_ms: int
    quick_stop_deceleration_m_s2: float
    homing: str = "absolute"
    homing_method: int = 0
    home_stroke_m: float = 0.0
    homing_speed_switch_m_s: float = 0.01
    homing_speed_zero_m_s: float = 0.002
    homing_acceleration_m_s2: float = 0.1
    pulse_min_us: int = 1000
    pulse_max_us: int = 2000
    lead_m: float = 0.005
    quick_stop_option: int = 6  # stop on the quick-stop ramp and stay in QUICK STOP ACTIVE
    abort_connection_option: int = 3  # 0x6007: master lost -> quick stop
    error_behaviour: int = 0  # 0x1029:1: a communication error -> PRE-OPERATIONAL

    @property
    def mode(self) -> int:
        return od.MODE_HOMING if self.homing == "cia402" else od.MODE_CSP

    @property
    def limits_counts(self) -> tuple[int, int]:
        return self.units.span(0.0, self.stroke_m)


def interpolation_for(period_s: float) -> tuple[int, int]:
    """0x60C2 for a period: whole milliseconds at index -3 (the index every drive takes; some
    take no other), else the finest index that fits."""
    ms = period_s * 1000.0
    if abs(ms - round(ms)) < 1e-9 and 1 <= round(ms) <= 255:
        return round(ms), -3
    return od.interpolation_period(period_s)


def _w(index: int, sub: int, size: int, value: int, policy: Policy, what: str, *,
       signed: bool = False, readback: bool = False) -> Step:
    return Step(index, sub, size, signed, Kind.WRITE, policy, value, what, readback)


def _pdo(comm: int, mapping: int, cob: int, entries: tuple[int, ...], label: str,
         event_ms: int | None, event_what: str, tpdo: bool) -> list[Step]:
    """CiA 301: the PDO made not valid first; transmission type, inhibit time, event timer
    and the mapping written while it is not valid; valid again last."""
    req, opt = Policy.REQUIRED, Policy.OPTIONAL
    steps = [Step(comm, 1, 4, False, Kind.INVALIDATE, req, None, f"{label} not valid while mapped"),
             _w(comm, 2, 1, od.TRANSMISSION_SYNC, req, f"{label} synchronous, every SYNC")]
    if tpdo:
        steps.append(_w(comm, 3, 2, 0, opt, f"{label} no inhibit time"))
    if event_ms is not None:
        steps.append(_w(comm, 5, 2, event_ms, opt, event_what, readback=event_ms > 0))
    steps.append(_w(mapping, 0, 1, 0, req, f"{label} mapping cleared"))
    steps += [_w(mapping, i, 4, e, req, f"{label} entry {i}: 0x{e >> 16:04X}")
              for i, e in enumerate(entries, 1)]
    steps.append(_w(mapping, 0, 1, len(entries), req, f"{label} {len(entries)} entries"))
    steps.append(_w(comm, 1, 4, cob, req, f"{label} valid at COB-ID 0x{cob:03X}"))
    return steps


def identity_steps(homing: bool) -> list[Step]:
    """Read before the plan is made: the plan depends on who the drive is."""
    req, opt = Policy.REQUIRED, Policy.OPTIONAL
    modes = "CSP (bit 7)" + (" and homing (bit 5)" if homing else "")
    return [Step(od.DEVICE_TYPE, 0, 4, False, Kind.READ, req, None, "device type: a CiA 402 drive"),
            Step(od.IDENTITY, 1, 4, False, Kind.READ, req, None, "vendor id"),
            Step(od.IDENTITY, 2, 4, False, Kind.READ, opt, None, "product code"),
            Step(od.IDENTITY, 3, 4, False, Kind.READ, opt, None, "revision"),
            Step(od.IDENTITY, 4, 4, False, Kind.READ, opt, None, "serial number"),
            Step(od.SUPPORTED_MODES, 0, 4, False, Kind.READ, req, None, f"supported modes: {modes}")]


def configuration_steps(p: LegPlan, identity: Identity) -> list[Step]:
    """Every write of the configuration, in order (PRE-OPERATIONAL, before NMT start)."""
    req, opt = Policy.REQUIRED, Policy.OPTIONAL
    n, u = p.node, p.units
    period_us = round(p.period_s * 1e6)
    steps: list[Step] = [_w(od.HB_PRODUCER, 0, 2, p.heartbeat_ms, req, "heartbeat producer, ms")]
    steps += _pdo(od.RPDO1_COMM, od.RPDO1_MAP, od.COB_RPDO1 + n, od.RPDO1_ENTRIES, "RPDO1",
                  p.rpdo_timeout_ms, "RPDO time-out, ms: the drive stops when the master goes "
                  "quiet", tpdo=False)
    steps += _pdo(od.TPDO1_COMM, od.TPDO1_MAP, od.COB_TPDO1 + n, od.TPDO1_ENTRIES, "TPDO1",
                  0, "TPDO1 no event timer: only SYNC sends it", tpdo=True)
    for k in (1, 2, 3):  # the PDOs the master does not use: off, so they neither act nor load the bus
        steps.append(Step(od.RPDO1_COMM + k, 1, 4, False, Kind.INVALIDATE, opt, None,
                          f"RPDO{k + 1} off (not used)"))
        steps.append(Step(od.TPDO1_COMM + k, 1, 4, False, Kind.INVALIDATE, opt, None,
                          f"TPDO{k + 1} off (not used)"))
    steps += [
        _w(od.COMM_CYCLE_PERIOD, 0, 4, period_us, opt, "communication cycle period, us", readback=True),
        _w(od.SYNC_WINDOW, 0, 4, 0, opt, "no synchronous window: a late TPDO is still data"),
        _w(od.ERROR_BEHAVIOUR, 1, 1, p.error_behaviour, opt,
           "error behaviour: a communication error -> PRE-OPERATIONAL", readback=True),
    ]
    value, index = interpolation_for(p.period_s)
    steps.append(Step(od.INTERPOLATION_PERIOD, 1, 1, False, Kind.INTERPOLATION, opt, value,
                      f"interpolation period {value} x 10^{index} s", index_value=index))
    lo, hi = p.limits_counts
    steps += [
        _w(od.SOFTWARE_LIMIT, 1, 4, lo, opt, "software limit min: the stroke's low end", signed=True,
           readback=True),
        _w(od.SOFTWARE_LIMIT, 2, 4, hi, opt, "software limit max: the stroke's high end", signed=True,
           readback=True),
    ]
    if identity.own:
        steps += [
            _w(od.STROKE_COUNTS, 0, 4, u.distance(p.stroke_m), opt, "this drive's stroke, counts"),
            _w(od.LEAD_UM, 0, 4, round(p.lead_m * 1e6), opt, "this drive's lead, um"),
            _w(od.PWM_RETRACTED_US, 0, 2, p.pulse_min_us, opt, "this drive's pulse at retracted, us"),
            _w(od.PWM_EXTENDED_US, 0, 2, p.pulse_max_us, opt, "this drive's pulse at extended, us"),
        ]
    steps += [
        _w(od.FOLLOWING_ERROR_WINDOW, 0, 4, u.distance(p.following_window_m), opt,
           "following error window, counts", readback=True),
        _w(od.FOLLOWING_ERROR_TIMEOUT, 0, 2, p.following_timeout_ms, opt, "following error time-out, ms",
           readback=True),
        _w(od.QUICK_STOP_OPTION, 0, 2, p.quick_stop_option, opt, "quick stop: ramp, then stay",
           signed=True, readback=True),
        _w(od.QUICK_STOP_DECELERATION, 0, 4, u.per_second(p.quick_stop_deceleration_m_s2), opt,
           "quick stop deceleration, counts/s^2", readback=True),
        _w(od.ABORT_CONNECTION, 0, 2, p.abort_connection_option, opt,
           "abort connection option: master lost -> quick stop", signed=True, readback=True),
        _w(od.MODES_OF_OPERATION, 0, 1, p.mode, req,
           "mode: homing first" if p.mode == od.MODE_HOMING else "mode: cyclic synchronous position",
           signed=True),
    ]
    if p.homing == "cia402":
        home = u.counts(p.home_stroke_m)
        steps += [
            _w(od.HOMING_METHOD, 0, 1, p.homing_method, req, "homing method", signed=True, readback=True),
            _w(od.HOMING_SPEEDS, 1, 4, u.per_second(p.homing_speed_switch_m_s), req,
               "homing speed, search for switch, counts/s"),
            _w(od.HOMING_SPEEDS, 2, 4, u.per_second(p.homing_speed_zero_m_s), opt,
               "homing speed, search for zero, counts/s"),
            _w(od.HOMING_ACCELERATION, 0, 4, u.per_second(p.homing_acceleration_m_s2), opt,
               "homing acceleration, counts/s^2"),
            _w(od.HOME_OFFSET, 0, 4, home, req, f"home offset: the count at stroke "
               f"{1000 * p.home_stroke_m:g} mm", signed=True, readback=True),
        ]
    steps.append(_w(od.HB_CONSUMER, 1, 4, (p.master_id << 16) | p.consumer_ms, opt,
                    "heartbeat consumer of the master: the drive stops when the master is lost",
                    readback=True))
    return steps

