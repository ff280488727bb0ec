"""What an ArduPilot or a PX4 vehicle streams, and when: ``feed-sim --like``. Pure.

:class:`VehicleLike` is the part of an autopilot's MAVLink link that decides which
message goes out when: its default streams, the requests it answers and how, a
reboot. Time (seconds since feed-sim started) is passed in; nothing here touches a
socket or a clock. The loop that sends is :func:`hil.mavlink.publish.publish_like`,
the encodings are :func:`hil.mavlink.sender.encode_vehicle_message`.

The behaviours, read from the autopilots' sources (docs/mavlink.md, "feed-sim as
ArduPilot or PX4", names the files):

**ArduPilot** (``libraries/GCS_MAVLink``: GCS_Common.cpp, GCS_MAVLink_Parameters.cpp).
HEARTBEAT at 1 Hz; everything else by stream group, at the group's rate (the SRn_*
parameters, here all 0 as ArduCopter ships them, so nothing but HEARTBEAT until a
GCS asks), or per message:

* MAV_CMD_SET_MESSAGE_INTERVAL (511; param1 message id, param2 µs): −1 stops,
  0 is the message's group rate (FAILED for a message in no group), below 1000 µs
  is 1 ms, above 60 s is 60 s, else whole milliseconds (µs // 1000). ACCEPTED for a
  message it can send, FAILED for any other (``set_mavlink_message_id_interval``
  finds no ``ap_message``). The answer is a COMMAND_ACK.
* REQUEST_DATA_STREAM (no answer): start_stop 0 stops the group, 1 sets it to
  ``req_message_rate`` Hz, any other value is ignored; the group's messages then go
  every 1000 // rate ms (0 ms, i.e. off, above 1000 Hz); MAV_DATA_STREAM_ALL sets
  every group. Setting a group overrides what SET_MESSAGE_INTERVAL gave its members.
* MAV_CMD_REQUEST_MESSAGE (512) sends one; MAV_CMD_GET_MESSAGE_INTERVAL (510)
  answers MESSAGE_INTERVAL (0: cannot send it, −1: off). Other commands: UNSUPPORTED.

The groups, with the members emulated here (ArduPilot's others carry nothing the
bridge reads: SCALED_PRESSURE2/3, AIRSPEED, POWER_STATUS, MEMINFO, GPS_RAW_INT,
PID_TUNING, RPM, AHRS, WIND, EKF_STATUS_REPORT, VIBRATION, ...): :data:`AP_GROUPS`.
Not in any group, only on request: SIM_STATE (108), SCALED_IMU, HIGHRES_IMU,
ATTITUDE_QUATERNION, EXTENDED_SYS_STATE. EXTRA1 carries SIMSTATE (164, ArduPilot's
own dialect), not SIM_STATE.

**PX4** (``src/modules/mavlink``: mavlink_main.cpp ``configure_streams_to_default``,
mavlink_receiver.cpp ``set_message_interval``; ROMFS init.d-posix/px4-rc.mavlink). The
SITL ground-station link is the normal mode with ATTITUDE, ATTITUDE_QUATERNION,
LOCAL_POSITION_NED, GLOBAL_POSITION_INT raised to 50 Hz; no IMU message. HEARTBEAT
1 Hz, fixed (asking for it: FAILED). SET_MESSAGE_INTERVAL: a negative interval stops,
0 is the mode's default rate (off for a message without one), else 1e6 / interval Hz;
ACCEPTED for a stream it has, FAILED otherwise. REQUEST_DATA_STREAM is ignored
(deprecated in PX4). ``hil_state``: HIL_STATE_QUATERNION at 25 Hz as SIH's display
link sends it.

**Reboot** (``reboot_at_s``): silent for :data:`REBOOT_SILENCE_S`, then boot time
starts again from 0 and every request is forgotten (ArduPilot: nothing but HEARTBEAT;
PX4: its defaults). The I/O layer closes ArduPilot's TCP connection.

**Silent**: HEARTBEAT only, nothing streamed, nothing answered (requests are logged).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

Kind = Literal["ardupilot", "px4"]
KINDS: tuple[Kind, ...] = ("ardupilot", "px4")

# Message ids (common.xml; SIMSTATE and AHRS2 are ardupilotmega.xml).
HEARTBEAT = 0
SYS_STATUS = 1
SYSTEM_TIME = 2
SCALED_IMU = 26
RAW_IMU = 27
SCALED_PRESSURE = 29
ATTITUDE = 30
ATTITUDE_QUATERNION = 31
LOCAL_POSITION_NED = 32
GLOBAL_POSITION_INT = 33
VFR_HUD = 74
HIGHRES_IMU = 105
SIM_STATE = 108
HIL_STATE_QUATERNION = 115
SCALED_IMU2 = 116
SCALED_IMU3 = 129
SIMSTATE = 164
AHRS2 = 178
EXTENDED_SYS_STATE = 245

NAMES: dict[int, str] = {
    HEARTBEAT: "HEARTBEAT", SYS_STATUS: "SYS_STATUS", SYSTEM_TIME: "SYSTEM_TIME",
    SCALED_IMU: "SCALED_IMU", RAW_IMU: "RAW_IMU", SCALED_PRESSURE: "SCALED_PRESSURE",
    ATTITUDE: "ATTITUDE", ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
    LOCAL_POSITION_NED: "LOCAL_POSITION_NED", GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
    VFR_HUD: "VFR_HUD", HIGHRES_IMU: "HIGHRES_IMU", SIM_STATE: "SIM_STATE",
    HIL_STATE_QUATERNION: "HIL_STATE_QUATERNION", SCALED_IMU2: "SCALED_IMU2",
    SCALED_IMU3: "SCALED_IMU3", SIMSTATE: "SIMSTATE", AHRS2: "AHRS2",
    EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
}

# Commands and results (common.xml).
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
           4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
COMMANDS = {MAV_CMD_GET_MESSAGE_INTERVAL: "GET_MESSAGE_INTERVAL",
            MAV_CMD_SET_MESSAGE_INTERVAL: "SET_MESSAGE_INTERVAL",
            MAV_CMD_REQUEST_MESSAGE: "REQUEST_MESSAGE"}

MAV_DATA_STREAM_ALL = 0
# ArduPilot's stream groups by MAV_DATA_STREAM id: (name, the members emulated here).
AP_GROUPS: dict[int, tuple[str, tuple[int, ...]]] = {
    1: ("RAW_SENSORS", (RAW_IMU, SCALED_IMU2, SCALED_IMU3, SCALED_PRESSURE)),
    2: ("EXTENDED_STATUS", (SYS_STATUS,)),
    3: ("RC_CHANNELS", ()),
    4: ("RAW_CONTROLLER", ()),
    6: ("POSITION", (GLOBAL_POSITION_INT, LOCAL_POSITION_NED)),
    10: ("EXTRA1", (ATTITUDE, SIMSTATE, AHRS2)),
    11: ("EXTRA2", (VFR_HUD,)),
    12: ("EXTRA3", (SYSTEM_TIME,)),
}
AP_GROUP_OF: dict[int, int] = {m: g for g, (_, members) in AP_GROUPS.items() for m in members}
AP_MESSAGES: frozenset[int] = frozenset(
    {*AP_GROUP_OF, HEARTBEAT, SIM_STATE, SCALED_IMU, HIGHRES_IMU, ATTITUDE_QUATERNION,
     EXTENDED_SYS_STATE})

# PX4 SITL's GCS link: the normal mode's rates, four of them raised to 50 Hz by
# px4-rc.mavlink (only the messages emulated here).
PX4_DEFAULT_HZ: dict[int, float] = {
    ATTITUDE: 50.0, ATTITUDE_QUATERNION: 50.0, LOCAL_POSITION_NED: 50.0,
    GLOBAL_POSITION_INT: 50.0, EXTENDED_SYS_STATE: 1.0, SYS_STATUS: 1.0, VFR_HUD: 4.0,
    SCALED_PRESSURE: 1.0,
}
PX4_HIL_STATE_HZ = 25.0  # SIH's display link (px4-rc.mavlink)
PX4_MESSAGES: frozenset[int] = frozenset(
    {*PX4_DEFAULT_HZ, HIGHRES_IMU, SCALED_IMU, SCALED_IMU2, SCALED_IMU3, SYSTEM_TIME,
     HIL_STATE_QUATERNION})

HEARTBEAT_PERIOD_S = 1.0
REBOOT_SILENCE_S = 1.5
# Neither autopilot goes faster than one message a millisecond (ArduPilot's floor;
# PX4 has none, but a host loop could not keep a faster stream).
MIN_INTERVAL_S = 1e-3
# ArduPilot clamps an interval to a minute (set_message_interval).
MAX_INTERVAL_S = 60.0

# Phases of hil.mavlink.profiles in which the vehicle is on the ground.
GROUND_PHASES = frozenset({"standing", "take-off roll"})


def message_name(msg_id: int) -> str:
    return NAMES.get(msg_id, f"#{msg_id}")


@dataclass(frozen=True)
class Ack:
    """Answer a command: COMMAND_ACK to the sender."""

    command: int
    result: int
    target_system: int
    target_component: int


@dataclass(frozen=True)
class Once:
    """Send one instance of a message now (MAV_CMD_REQUEST_MESSAGE)."""

    msg_id: int


@dataclass(frozen=True)
class Interval:
    """Send MESSAGE_INTERVAL (MAV_CMD_GET_MESSAGE_INTERVAL)."""

    msg_id: int
    interval_us: int


Reply = Ack | Once | Interval


@dataclass(frozen=True)
class Request:
    """One request as it was heard: for the report."""

    t_s: float
    what: str  # SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM, REQUEST_MESSAGE, COMMAND 400, ...
    subject: str  # the message or group asked about ("" for other commands)
    rate_hz: float | None  # asked: Hz, 0 off, None default / not a rate
    result: str  # ACCEPTED, FAILED, ... ; "no answer" (REQUEST_DATA_STREAM), "ignored (...)"

    def line(self) -> str:
        rate = "" if self.rate_hz is None else f" {_hz(self.rate_hz)}"
        subject = f" {self.subject}" if self.subject else ""
        return f"{self.t_s:7.2f} s  {self.what}{subject}{rate}: {self.result}"


@dataclass(frozen=True)
class Step:
    """What :meth:`VehicleLike.step` says happened at one instant."""

    went_down: bool  # the vehicle began to reboot now
    came_up: bool  # it is back now (boot time 0)
    due: tuple[int, ...]  # message ids to send now


@dataclass
class _Stats:
    sent: int = 0
    asked_hz: float | None = None  # the last rate asked for (0: off)


def _hz(rate: float) -> str:
    return "off" if rate == 0 else f"{rate:g} Hz"


@dataclass
class VehicleLike:
    """One vehicle's link: what to send when, and how it answers.

    ``now_s`` everywhere is feed-sim's time (seconds since start, non-decreasing).
    Messages are due on a steady cadence from when they were set (first one at
    once); more than one interval behind (a stalled host) a message skips to the
    next slot from now instead of sending a burst, as the autopilots do.
    """

    kind: Kind
    system_id: int = 1
    component_id: int = 1
    silent: bool = False
    hil_state: bool = False
    reboot_at_s: float | None = None
    reboot_silence_s: float = REBOOT_SILENCE_S
    requests: list[Request] = field(default_factory=list)
    reboots: list[float] = field(default_factory=list)
    ignored: int = 0  # messages heard while silent or rebooting, or not for us
    _interval: dict[int, float] = field(default_factory=dict)  # s; absent: off
    _next: dict[int, float] = field(default_factory=dict)
    _group_hz: dict[int, int] = field(default_factory=dict)  # ArduPilot's SRn_*
    _stats: dict[int, _Stats] = field(default_factory=dict)
    _boot_at: float = 0.0
    _down_until: float | None = None
    _started: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind {self.kind!r}: use one of {', '.join(KINDS)}")
        if self.hil_state and self.kind != "px4":
            raise ValueError("hil_state is PX4 SIH's display link: kind must be px4")
        if self.reboot_at_s is not None and not (math.isfinite(self.reboot_at_s)
                                                 and self.reboot_at_s > 0):
            raise ValueError(f"reboot_at_s {self.reboot_at_s!r} must be finite and > 0")

    # --- what it can send ----------------------------------------------------------

    @property
    def messages(self) -> frozenset[int]:
        """Every message this vehicle can send."""
        return AP_MESSAGES if self.kind == "ardupilot" else PX4_MESSAGES

    def _defaults(self) -> dict[int, float]:
        """Intervals (s) right after boot."""
        out = {HEARTBEAT: HEARTBEAT_PERIOD_S}
        if self.kind == "px4" and not self.silent:
            out.update({m: 1.0 / hz for m, hz in PX4_DEFAULT_HZ.items()})
            if self.hil_state:
                out[HIL_STATE_QUATERNION] = 1.0 / PX4_HIL_STATE_HZ
        return out

    def _boot(self, now_s: float) -> None:
        self._boot_at = now_s
        self._interval = {}
        self._next = {}
        self._group_hz = {g: 0 for g in AP_GROUPS}
        for m, interval in self._defaults().items():
            self._set(m, interval, now_s)

    def _set(self, msg_id: int, interval_s: float, now_s: float) -> None:
        if interval_s <= 0:
            self._interval.pop(msg_id, None)
            self._next.pop(msg_id, None)
            return
        interval_s = min(MAX_INTERVAL_S, max(MIN_INTERVAL_S, interval_s))
        if self._interval.get(msg_id) != interval_s or msg_id not in self._next:
            self._next[msg_id] = now_s  # the first one at once
        self._interval[msg_id] = interval_s

    def interval_s(self, msg_id: int) -> float | None:
        """The current interval of a message, None when it is not streamed."""
        return self._interval.get(msg_id)

    # --- time ----------------------------------------------------------------------

    def up(self, now_s: float) -> bool:
        return self._started and (self._down_until is None or now_s >= self._down_until)

    def boot_time_s(self, now_s: float) -> float:
        """Seconds since this boot (0 while down)."""
        return max(0.0, now_s - self._boot_at) if self.up(now_s) else 0.0

    def _start(self, now_s: float) -> bool:
        """Boot at the first call (a step or a request, whichever comes first)."""
        if self._started:
            return False
        self._started = True
        self._boot(now_s)
        return True

    def step(self, now_s: float) -> Step:
        """Advance to ``now_s``: reboot events and the messages due now."""
        went_down = False
        came_up = self._start(now_s)
        if (self.reboot_at_s is not None and self._down_until is None
                and not self.reboots and now_s >= self.reboot_at_s):
            went_down = True
            self.reboots.append(now_s)
            self._down_until = now_s + self.reboot_silence_s
            self._interval, self._next = {}, {}
        if self._down_until is not None:
            if now_s < self._down_until:
                return Step(went_down, False, ())
            self._down_until = None
            self._boot(now_s)
            came_up = True
        due = []
        for m, nxt in sorted(self._next.items()):
            if nxt <= now_s:
                due.append(m)
                interval = self._interval[m]
                nxt += interval
                # Fell behind by more than a slot: the next one a slot from now.
                self._next[m] = nxt if nxt > now_s else now_s + interval
        return Step(went_down, came_up, tuple(due))

    def next_event_s(self, now_s: float) -> float:
        """When something is next due (a message, the reboot or the end of it)."""
        times = list(self._next.values())
        if self._down_until is not None:
            times.append(self._down_until)
        if self.reboot_at_s is not None and not self.reboots:
            times.append(self.reboot_at_s)
        return min(times) if times else now_s + HEARTBEAT_PERIOD_S

    # --- requests --------------------------------------------------------------------

    def _for_us(self, target_system: int, target_component: int) -> bool:
        return (target_system in (0, self.system_id)
                and target_component in (0, self.component_id))

    def handle(self, msg: Any, now_s: float) -> list[Reply]:
        """One received message (a pymavlink message or anything with its fields and
        ``get_type()``, ``get_srcSystem()``, ``get_srcComponent()``): what to answer."""
        kind = msg.get_type()
        if kind not in ("COMMAND_LONG", "COMMAND_INT", "REQUEST_DATA_STREAM"):
            return []  # a GCS's HEARTBEAT, ...: nothing to do
        self._start(now_s)
        if not self._for_us(int(msg.target_system), int(msg.target_component)):
            self.ignored += 1
            return []
        if not self.up(now_s):
            self.ignored += 1
            return []
        if kind == "REQUEST_DATA_STREAM":
            self._request_data_stream(msg, now_s)
            return []
        command = int(msg.command)
        sender = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        p1, p2 = float(msg.param1), float(msg.param2)
        if self.silent:
            self._log(now_s, _command_name(command), _subject(command, p1),
                      _asked_rate(command, p2), "ignored (--silent)")
            self.ignored += 1
            return []
        replies: list[Reply] = []
        if command == MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_message_interval(p1, p2, now_s)
        elif command == MAV_CMD_REQUEST_MESSAGE:
            result = MAV_RESULT_FAILED
            if _message_id(p1) in self.messages:
                result = MAV_RESULT_ACCEPTED
                replies.append(Once(int(p1)))
        elif command == MAV_CMD_GET_MESSAGE_INTERVAL:
            result = MAV_RESULT_ACCEPTED
            replies.append(Interval(int(p1) if math.isfinite(p1) else 0, self._reported(p1)))
        else:
            result = MAV_RESULT_UNSUPPORTED
        self._log(now_s, _command_name(command), _subject(command, p1),
                  _asked_rate(command, p2), RESULTS[result])
        return [Ack(command, result, *sender), *replies]

    def _set_message_interval(self, p1: float, p2: float, now_s: float) -> int:
        msg_id = _message_id(p1)
        if msg_id is None or not math.isfinite(p2):
            return MAV_RESULT_FAILED
        if self.kind == "ardupilot":
            return self._ap_set_interval(msg_id, int(p2), now_s)
        return self._px4_set_interval(msg_id, p2, now_s)

    def _ap_set_interval(self, msg_id: int, interval_us: int, now_s: float) -> int:
        # GCS_MAVLINK::set_message_interval, with the message known before the
        # default is looked up (either way an unknown one is FAILED).
        if msg_id not in AP_MESSAGES:
            return MAV_RESULT_FAILED
        if interval_us == 0:
            if msg_id == HEARTBEAT:
                ms = 1000
            elif msg_id in AP_GROUP_OF:
                ms = _ap_group_interval_ms(self._group_hz[AP_GROUP_OF[msg_id]])
            else:
                return MAV_RESULT_FAILED  # in no stream: no default
        elif interval_us == -1:
            ms = 0
        elif interval_us < 1000:
            ms = 1  # also any other negative value: ArduPilot's own reading
        elif interval_us > 60_000_000:
            ms = 60_000
        else:
            ms = interval_us // 1000
        self._set(msg_id, ms / 1000.0, now_s)
        self._stat(msg_id).asked_hz = 1000.0 / ms if ms else 0.0
        return MAV_RESULT_ACCEPTED

    def _px4_set_interval(self, msg_id: int, interval_us: float, now_s: float) -> int:
        # MavlinkReceiver::set_message_interval: HEARTBEAT and unknown streams fail.
        if msg_id == HEARTBEAT or msg_id not in PX4_MESSAGES:
            return MAV_RESULT_FAILED
        if interval_us < -1e-5:
            rate = 0.0
        elif interval_us > 1e-5:
            rate = 1e6 / interval_us
        else:
            rate = self._px4_default_hz(msg_id)
        self._set(msg_id, 1.0 / rate if rate > 0 else 0.0, now_s)
        self._stat(msg_id).asked_hz = rate
        return MAV_RESULT_ACCEPTED

    def _px4_default_hz(self, msg_id: int) -> float:
        if msg_id == HIL_STATE_QUATERNION:
            return PX4_HIL_STATE_HZ if self.hil_state else 0.0
        return PX4_DEFAULT_HZ.get(msg_id, 0.0)

    def _request_data_stream(self, msg: Any, now_s: float) -> None:
        stream, rate, start = int(msg.req_stream_id), int(msg.req_message_rate), int(msg.start_stop)
        group = ("ALL" if stream == MAV_DATA_STREAM_ALL
                 else AP_GROUPS[stream][0] if stream in AP_GROUPS else f"stream {stream}")
        asked = float(rate if start == 1 else 0)
        if self.silent:
            self._log(now_s, "REQUEST_DATA_STREAM", group, asked, "ignored (--silent)")
            self.ignored += 1
            return
        if self.kind == "px4":
            self._log(now_s, "REQUEST_DATA_STREAM", group, asked,
                      "ignored (PX4 ignores REQUEST_DATA_STREAM)")
            return
        if start not in (0, 1) or (stream not in AP_GROUPS and stream != MAV_DATA_STREAM_ALL):
            self._log(now_s, "REQUEST_DATA_STREAM", group, asked, "ignored (as ArduPilot does)")
            return
        freq = rate if start == 1 else 0
        for g in (AP_GROUPS if stream == MAV_DATA_STREAM_ALL else (stream,)):
            self._group_hz[g] = freq
            ms = _ap_group_interval_ms(freq)
            for m in AP_GROUPS[g][1]:
                self._set(m, ms / 1000.0, now_s)
                self._stat(m).asked_hz = 1000.0 / ms if ms else 0.0
        self._log(now_s, "REQUEST_DATA_STREAM", group, asked, "no answer (none is sent)")

    def _reported(self, p1: float) -> int:
        """MESSAGE_INTERVAL's interval_us for GET_MESSAGE_INTERVAL."""
        msg_id = _message_id(p1)
        interval = self._interval.get(msg_id) if msg_id is not None else None
        if msg_id is None or msg_id not in self.messages:
            return 0
        if interval is None:
            return -1 if self.kind == "ardupilot" else 0
        return round(interval * 1e6)

    # --- the report ------------------------------------------------------------------

    def _stat(self, msg_id: int) -> _Stats:
        return self._stats.setdefault(msg_id, _Stats())

    def _log(self, t: float, what: str, subject: str, rate: float | None, result: str) -> None:
        self.requests.append(Request(t, what, subject, rate, result))

    def note_sent(self, msg_id: int) -> None:
        """The I/O layer sent one of ``msg_id``."""
        self._stat(msg_id).sent += 1

    def summary(self) -> dict[str, Any]:
        """Per message: sent, the rate asked last (Hz, 0 off; None never asked) and now."""
        ids: Iterable[int] = sorted(set(self._stats) | set(self._interval))
        return {
            "like": self.kind,
            "silent": self.silent,
            "reboots_s": list(self.reboots),
            "ignored": self.ignored,
            "requests": [{"t_s": round(r.t_s, 3), "request": r.what, "subject": r.subject,
                          "rate_hz": r.rate_hz, "result": r.result} for r in self.requests],
            "messages": {
                message_name(m): {
                    "sent": self._stats.get(m, _Stats()).sent,
                    "asked_hz": self._stats.get(m, _Stats()).asked_hz,
                    "rate_hz": (round(1.0 / self._interval[m], 3) if m in self._interval
                                else 0.0),
                } for m in ids
            },
        }


def _ap_group_interval_ms(rate_hz: int) -> int:
    # GCS_MAVLINK::get_interval_for_stream: whole milliseconds, 0 (off) for 0 Hz.
    if rate_hz <= 0:
        return 0
    return min(60_000, 1000 // rate_hz)


def _message_id(p: float) -> int | None:
    if not math.isfinite(p) or p < 0 or p != int(p):
        return None
    return int(p)


def _command_name(command: int) -> str:
    return COMMANDS.get(command, f"COMMAND {command}")


def _subject(command: int, p1: float) -> str:
    if command in COMMANDS:
        m = _message_id(p1)
        return message_name(m) if m is not None else f"#{p1:g}"
    return ""


def _asked_rate(command: int, p2: float) -> float | None:
    """The rate a SET_MESSAGE_INTERVAL asks for (Hz; 0 off; None default)."""
    if command != MAV_CMD_SET_MESSAGE_INTERVAL or not math.isfinite(p2) or p2 == 0:
        return None
    return 0.0 if p2 < 0 else round(1e6 / p2, 3)
