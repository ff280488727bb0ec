"""CiA 301 / CiA 402 numbers the master uses, and the text it reports for them.

Pure: no bus, no python-can. Statusword decoding follows CiA 402-2, table
"state coding" (mask 0x6F, or 0x4F where bit 5 is "don't care").
"""

from __future__ import annotations

from enum import Enum

# -- object dictionary indices -------------------------------------------------------
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
COMM_CYCLE_PERIOD = 0x1006
SYNC_WINDOW = 0x1007
HB_CONSUMER = 0x1016
HB_PRODUCER = 0x1017
IDENTITY = 0x1018
ERROR_BEHAVIOUR = 0x1029
RPDO1_COMM = 0x1400
RPDO1_MAP = 0x1600
TPDO1_COMM = 0x1800
TPDO1_MAP = 0x1A00
PWM_RETRACTED_US = 0x2000  # manufacturer objects of this project's drive (drive.eds)
PWM_EXTENDED_US = 0x2001
LEAD_UM = 0x2002
STROKE_COUNTS = 0x2003
ERROR_CODE = 0x603F
ABORT_CONNECTION = 0x6007
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
FOLLOWING_ERROR_WINDOW = 0x6065
FOLLOWING_ERROR_TIMEOUT = 0x6066
TARGET_POSITION = 0x607A
HOME_OFFSET = 0x607C
SOFTWARE_LIMIT = 0x607D
QUICK_STOP_DECELERATION = 0x6085
HOMING_METHOD = 0x6098
HOMING_SPEEDS = 0x6099
HOMING_ACCELERATION = 0x609A
INTERPOLATION_PERIOD = 0x60C2
SUPPORTED_MODES = 0x6502

PROFILE_402 = 0x0192  # low word of 0x1000 for a CiA 402 drive
SUPPORTED_CSP = 1 << 7  # 0x6502 bit 7
SUPPORTED_HOMING = 1 << 5  # 0x6502 bit 5
MODE_CSP = 8
MODE_HOMING = 6
# This project's drive (firmware_proto core/src/od.c 0x1018): only it gets the
# manufacturer objects 0x2000-0x2003 written.
OWN_VENDOR_ID = 0x00000000
OWN_PRODUCT_CODE = 0x53480001
PDO_INVALID = 0x80000000
TRANSMISSION_SYNC = 1  # synchronous, every SYNC

# Mapping entries: index << 16 | sub << 8 | bit length.
RPDO1_ENTRIES = ((CONTROLWORD << 16) | 16, (TARGET_POSITION << 16) | 32)
TPDO1_ENTRIES = ((STATUSWORD << 16) | 16, (POSITION_ACTUAL << 16) | 32)
PDO_BYTES = 6  # both PDOs carry u16 + i32

# -- COB-IDs (CiA 301 predefined connection set) ----------------------------------------
COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080
COB_TPDO1 = 0x180
COB_RPDO1 = 0x200
COB_SDO_TX = 0x580
COB_SDO_RX = 0x600
COB_HEARTBEAT = 0x700

# -- NMT -------------------------------------------------------------------------------
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82

HB_BOOTUP = 0x00
HB_STOPPED = 0x04
HB_OPERATIONAL = 0x05
HB_PRE_OPERATIONAL = 0x7F

NMT_STATE_NAMES = {
    HB_BOOTUP: "boot-up",
    HB_STOPPED: "STOPPED",
    HB_OPERATIONAL: "OPERATIONAL",
    HB_PRE_OPERATIONAL: "PRE-OPERATIONAL",
}

# -- CiA 402 controlwords -----------------------------------------------------------------
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080  # acts on the rising edge of bit 7
CW_HOMING_START = 0x001F  # enable operation + bit 4 (homing operation start, rising edge)

SW_WARNING = 1 << 7
SW_TARGET_REACHED = 1 << 10
SW_HOMING_ATTAINED = 1 << 12  # homing mode
SW_HOMING_ERROR = 1 << 13  # homing mode
SW_TARGET_FOLLOWED = 1 << 12  # CSP: "drive follows the command value"
SW_FOLLOWING_ERROR = 1 << 13
SW_INTERNAL_LIMIT = 1 << 11


class State402(Enum):
    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"
    UNKNOWN = "UNKNOWN"


# (mask, value, state) in CiA 402's order: the first that matches names the state.
_STATUS_PATTERNS = (
    (0x4F, 0x00, State402.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State402.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State402.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State402.SWITCHED_ON),
    (0x6F, 0x27, State402.OPERATION_ENABLED),
    (0x6F, 0x07, State402.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State402.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State402.FAULT),
)


def _scan_statusword(sw: int) -> State402:
    return next((state for mask, value, state in _STATUS_PATTERNS if sw & mask == value),
                State402.UNKNOWN)


# Every pattern looks at bits 0-6 only: the state of each of their 128 values, worked out
# once (the cycle decodes twelve statuswords a tick).
_STATE_OF_LOW_BITS = tuple(_scan_statusword(sw) for sw in range(0x80))


def decode_statusword(sw: int) -> State402:
    """The 402 state a statusword shows."""
    return _STATE_OF_LOW_BITS[sw & 0x7F]


def is_fault(sw: int) -> bool:
    return decode_statusword(sw) in (State402.FAULT, State402.FAULT_REACTION_ACTIVE)


# The controlword that moves a drive one step from a state towards OPERATION ENABLED
# (CiA 402-2 transitions 2, 3, 4, and 15 for the fault reset).
TOWARDS_ENABLED: dict[State402, int] = {
    State402.SWITCH_ON_DISABLED: CW_SHUTDOWN,
    State402.READY_TO_SWITCH_ON: CW_SWITCH_ON,
    State402.SWITCHED_ON: CW_ENABLE_OPERATION,
    State402.OPERATION_ENABLED: CW_ENABLE_OPERATION,
    # Transition 12: the way out of QUICK STOP ACTIVE is disable voltage (shutdown is no
    # transition from there), then 2, 3, 4 again.
    State402.QUICK_STOP_ACTIVE: CW_DISABLE_VOLTAGE,
    State402.FAULT: CW_FAULT_RESET,
}

# -- EMCY / 0x603F error codes ----------------------------------------------------------
# Exact codes first (CiA 301 table 21, CiA 402-2 annex), then classes by the high byte.
ERROR_CODES: dict[int, str] = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard or heartbeat error",
    0x8140: "recovered from bus off",
    0x8150: "CAN-ID collision",
    0x8210: "PDO not processed due to length error",
    0x8220: "PDO length exceeded",
    0x8240: "unexpected SYNC data length",
    0x8250: "RPDO timeout",
    0x8611: "following error",
    0x8612: "reference limit",
    0xFF00: "device specific",
}

_ERROR_CLASSES: dict[int, str] = {
    0x10: "generic error",
    0x20: "current",
    0x30: "voltage",
    0x40: "temperature",
    0x50: "device hardware",
    0x60: "device software",
    0x70: "additional modules",
    0x80: "monitoring",
    0x81: "communication",
    0x82: "protocol error",
    0x86: "control (position)",
    0x90: "external error",
    0xF0: "additional functions",
    0xFF: "device specific",
}

# Reasons this project's drive gives in EMCY manufacturer byte 0 (firmware_proto drive.h).
_FOLLOWING_REASONS = {1: "setpoint jump larger than the window", 2: "position outside the window too long",
                      3: "target not at the actual position at enable"}


# Codes many drives send as warnings: the drive goes on (CAN error passive, a frame overrun,
# back from bus-off). With an error register of communication and generic bits only, they
# are counted, not a fault; the statusword still says FAULT if the drive did stop.
WARNING_CODES = frozenset({0x8110, 0x8120, 0x8140})
_WARNING_REGISTER_BITS = 0x11  # generic | communication


def emcy_is_fault(code: int, error_register: int) -> bool:
    """Whether an EMCY reports a fault (stop now) or a warning (count it, go on)."""
    if code & 0xFF00 == 0:
        return False  # error reset / no error
    if error_register == 0:
        return False  # nothing active: a notice
    return not (code in WARNING_CODES and error_register & ~_WARNING_REGISTER_BITS == 0)


def error_meaning(code: int, manufacturer: bytes = b"") -> str:
    """Text for an EMCY / 0x603F error code, with this drive's reason byte where known."""
    text = ERROR_CODES.get(code)
    if text is None:
        text = _ERROR_CLASSES.get(code >> 8) or _ERROR_CLASSES.get((code >> 12) << 4) or "unknown error"
        text += f" (code 0x{code:04X})"
    if code == 0x8611 and manufacturer and manufacturer[0] in _FOLLOWING_REASONS:
        text += f": {_FOLLOWING_REASONS[manufacturer[0]]}"
    if code == 0x8130 and manufacturer and manufacturer[0]:
        text += f": no heartbeat from node {manufacturer[0]}"
    return text


SDO_ABORTS: dict[int, str] = {
    0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write only object",
    0x06010002: "attempt to write a read only object",
    0x06020000: "object does not exist",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "PDO length exceeded",
    0x06040043: "general parameter incompatibility",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06070012: "data type does not match, length too high",
    0x06070013: "data type does not match, length too low",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x06090036: "maximum value is less than minimum value",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored",
    0x08000022: "data cannot be transferred because of the present device state",
}


def sdo_abort_meaning(code: int) -> str:
    return SDO_ABORTS.get(code, f"abort code 0x{code:08X}")


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (value 1..255, index -6..-1) closest to ``period_s``, finest index first."""
    if not 1e-6 <= period_s <= 25.5:
        raise ValueError(f"interpolation period {period_s} s cannot be expressed in 0x60C2")
    best: tuple[float, int, int] | None = None
    for index in range(-6, 0):
        value = round(period_s / 10.0**index)
        if 1 <= value <= 255:
            err = abs(value * 10.0**index - period_s)
            if best is None or err < best[0] - 1e-15:
                best = (err, value, index)
    if best is None:
        raise ValueError(f"interpolation period {period_s} s cannot be expressed in 0x60C2")
    return best[1], best[2]
