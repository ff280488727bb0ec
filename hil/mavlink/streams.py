"""Asking the vehicle for its motion messages, as a ground station does.

Autopilots send little of their own accord: ArduPilot streams what its SRn_*
parameters or a ground station ask for, PX4 a fixed set that may lack an IMU
message. :class:`StreamRequester` is the pure state machine that asks: per
wanted message one MAV_CMD_SET_MESSAGE_INTERVAL (511; param1 message id,
param2 interval in µs) to the locked vehicle, retried until a COMMAND_ACK
answers; where the vehicle does not know the command (UNSUPPORTED) or never
answers, REQUEST_DATA_STREAM for the group that carries the message on
ArduPilot. It asks again when the vehicle reboots or the link comes back,
since both forget what was asked.

Nothing here does I/O or reads a clock: the feed passes ``now`` (seconds,
monotonic) in, sends what :meth:`StreamRequester.due` returns and hands every
COMMAND_ACK, HEARTBEAT and boot time of the locked vehicle back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import all as mavlink2

from hil.errors import ConfigError
from hil.mavlink.mavconfig import MavlinkConfig

MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_IN_PROGRESS = 5

# The REQUEST_DATA_STREAM group that carries each message on ArduPilot (the
# STREAM_*_msgs tables of libraries/GCS_MAVLink): RAW_SENSORS has RAW_IMU and
# SCALED_IMU2/3, EXTRA1 ATTITUDE and AHRS2, POSITION LOCAL_POSITION_NED, EXTRA3
# SYSTEM_TIME. EXTRA1's simulator state is SIMSTATE (164, ArduPilot's dialect), not
# the SIM_STATE (108) decoded here, which is in no group. A message not here is
# reached only by SET_MESSAGE_INTERVAL (PX4 ignores REQUEST_DATA_STREAM anyway).
DATA_STREAM_OF: dict[str, int] = {
    "ATTITUDE": mavlink2.MAV_DATA_STREAM_EXTRA1,
    "AHRS2": mavlink2.MAV_DATA_STREAM_EXTRA1,
    "RAW_IMU": mavlink2.MAV_DATA_STREAM_RAW_SENSORS,
    "SCALED_IMU2": mavlink2.MAV_DATA_STREAM_RAW_SENSORS,
    "LOCAL_POSITION_NED": mavlink2.MAV_DATA_STREAM_POSITION,
    "SYSTEM_TIME": mavlink2.MAV_DATA_STREAM_EXTRA3,
}
STREAM_NAMES: dict[int, str] = {
    k: v.name.removeprefix("MAV_DATA_STREAM_") for k, v in mavlink2.enums["MAV_DATA_STREAM"].items()
}

# The vehicle does not take the command for this message: the data stream may still work.
_FALL_BACK = {"unsupported", "no_ack"}
# Boot time (time_boot_ms) going back by more than this is a candidate reboot; a
# reordered or injected packet is rarely that far behind, and a reboot always is
# unless the vehicle ran for less than this.
REBOOT_BACKSTEP_MS = 1000
# ... confirmed by this many messages in a row behind the old series (one stray
# packet must not restart the asking, nor hide a fault counted as time_backwards).
REBOOT_CONFIRM = 3


def result_name(code: int) -> str:
    """``MAV_RESULT_DENIED`` → ``denied``; an unknown code → ``result N``."""
    entry = mavlink2.enums["MAV_RESULT"].get(code)
    if entry is None or entry.name.endswith("ENUM_END"):
        return f"result {code}"
    return str(entry.name).removeprefix("MAV_RESULT_").lower()


def message_names(text: str, key: str) -> tuple[str, ...]:
    """A comma-separated list of MAVLink message names, each known to the dialect."""
    names = tuple(n.strip().upper() for n in text.split(",") if n.strip())
    for name in names:
        if not hasattr(mavlink2, f"MAVLINK_MSG_ID_{name}"):
            raise ConfigError(f"mavlink.{key}: {name!r} is not a MAVLink message")
    if len(set(names)) != len(names):
        raise ConfigError(f"mavlink.{key} = {text!r}: a message is listed twice")
    return names


@dataclass(frozen=True)
class Wanted:
    name: str
    msg_id: int
    rate_hz: float
    stream: int | None  # the REQUEST_DATA_STREAM group that carries it, if any


def wanted_messages(config: MavlinkConfig) -> tuple[Wanted, ...]:
    """The messages to ask for, motion first, from ``stream_messages`` and
    ``stream_slow_messages``; a message in both is asked at the motion rate."""
    fast = message_names(config.stream_messages, "stream_messages")
    slow = [n for n in message_names(config.stream_slow_messages, "stream_slow_messages")
            if n not in fast]
    out = [Wanted(n, int(getattr(mavlink2, f"MAVLINK_MSG_ID_{n}")), config.stream_rate_hz,
                  DATA_STREAM_OF.get(n)) for n in fast]
    out += [Wanted(n, int(getattr(mavlink2, f"MAVLINK_MSG_ID_{n}")), config.stream_slow_rate_hz,
                   DATA_STREAM_OF.get(n)) for n in slow]
    return tuple(out)


@dataclass
class _Ask:
    """One message's asking in the present round."""

    want: Wanted
    result: str | None = None  # None until final: accepted, denied, failed, no_ack ...
    last_answer: str | None = None  # the latest non-final answer (temporarily_rejected ...)
    tries: int = 0
    sent_s: float | None = None


def _rate_text(hz: float) -> str:
    return f"{hz:g} Hz"


class StreamRequester:
    """What to ask the locked vehicle for, and when; the feed sends it."""

    def __init__(self, config: MavlinkConfig, *, enabled: bool | None = None) -> None:
        self.config = config
        self.enabled = config.stream_request if enabled is None else enabled
        self.wanted = wanted_messages(config)
        self.target: tuple[int, int] | None = None
        self.rounds = 0  # times asked: the first time and every re-ask
        self.reasks: list[tuple[float, str]] = []
        self.commands_sent = 0
        self.acks = 0
        self.stray_acks = 0  # COMMAND_ACKs for 511 that answered nothing we had in flight
        self.data_streams_sent = 0
        self._asks: list[_Ask] = []
        self._current: int | None = None  # index of the message in flight
        self._acked_this_round = False
        self._command_known = False  # an answer this round other than UNSUPPORTED
        self._streams: dict[int, int] = {}  # data stream → rate (Hz) asked this round
        self._streams_planned = False
        self._stream_sends_left = 0
        self._next_stream_s = 0.0
        self._idle = False  # this round all asked and sent: nothing more until the next
        self._last_heartbeat_s: float | None = None
        self._again_at_heartbeat: str | None = None  # why, when asking waits for a heartbeat
        self._boot_ms: int | None = None  # newest time_boot_ms of the series followed
        self._behind: list[int] = []  # boot times behind it, in a row (a reboot, once confirmed)

    # --- what the feed tells it ---------------------------------------------------

    def heartbeat(self, target: tuple[int, int], now: float) -> None:
        """A HEARTBEAT of the locked vehicle: asking starts at the first; one after
        more than ``vehicle_timeout_s`` of silence is a vehicle back from a reboot."""
        last, self._last_heartbeat_s = self._last_heartbeat_s, now
        if self.target is None:
            self.target = target
            self._start(now, None)
        elif self._again_at_heartbeat is not None:
            why, self._again_at_heartbeat = self._again_at_heartbeat, None
            self._start(now, why)
        elif last is not None and now - last > self.config.vehicle_timeout_s:
            self._boot_ms = None  # a rebooted vehicle's boot time starts a new series
            self._behind.clear()
            self._start(now, f"vehicle back after {now - last:.1f} s without a heartbeat")

    def boot_time(self, time_boot_ms: int, now: float) -> bool:
        """A ``time_boot_ms`` of the locked vehicle (any message); True when it
        confirms a reboot (the series started again from a smaller time) and the
        asking starts again (not before the vehicle's first heartbeat)."""
        t = int(time_boot_ms)
        if self._boot_ms is None or t >= self._boot_ms - REBOOT_BACKSTEP_MS:
            self._boot_ms = t if self._boot_ms is None else max(self._boot_ms, t)
            self._behind.clear()
            return False
        if self._behind and t < self._behind[-1]:
            self._behind.clear()  # not one new series counting up
        self._behind.append(t)
        if len(self._behind) < REBOOT_CONFIRM:
            return False
        old, self._boot_ms = self._boot_ms, t
        self._behind.clear()
        if self.target is None:
            return False
        self._start(now, f"vehicle rebooted (boot time {old / 1000:.1f} s → {t / 1000:.1f} s)")
        return True

    def link_restored(self, now: float) -> None:
        """The link came back (a TCP reconnect): the other end may have restarted, and
        may still be starting. Asked again at its next HEARTBEAT, when it can answer."""
        self._boot_ms = None
        self._behind.clear()
        self._last_heartbeat_s = None
        if self.target is not None:
            self._asks = []
            self._current = None
            self._idle = False
            self._again_at_heartbeat = "link back"

    def ack(self, msg: Any, own: tuple[int, int], now: float) -> None:
        """A COMMAND_ACK from the locked vehicle."""
        if int(msg.command) != MAV_CMD_SET_MESSAGE_INTERVAL:
            return
        # MAVLink 2 acks name whom they answer; one for another GCS is not ours.
        ts, tc = int(getattr(msg, "target_system", 0)), int(getattr(msg, "target_component", 0))
        if (ts and ts != own[0]) or (tc and tc != own[1]):
            return
        if self._current is None:
            self.stray_acks += 1
            return
        self.acks += 1
        self._acked_this_round = True
        ask = self._asks[self._current]
        code = int(msg.result)
        name = result_name(code)
        if code == MAV_RESULT_IN_PROGRESS:
            ask.sent_s = now  # a final answer is to follow: wait for it afresh
            ask.last_answer = name
            return
        if code == MAV_RESULT_TEMPORARILY_REJECTED:
            ask.last_answer = name  # asked again when the ack timeout runs out
            return
        ask.result = name
        self._current = None
        if code != MAV_RESULT_UNSUPPORTED:
            self._command_known = True
        elif not self._command_known:
            # The first answer, UNSUPPORTED: the command itself is unknown to the vehicle
            # (ArduPilot before it had SET_MESSAGE_INTERVAL), and none of the rest would
            # fare better: all go to the data streams at once. After another answer it
            # is this message only (INAV answers so for a message it cannot send).
            for other in self._asks:
                if other.result is None:
                    other.result = "unsupported"

    # --- what to send ----------------------------------------------------------

    def due(self, now: float, *, can_send: bool) -> list[Any]:
        """The messages to send now (pymavlink message objects), in order."""
        if (self._idle or not self.enabled or self.target is None or not can_send
                or not self._asks):
            return []
        out: list[Any] = []
        if self._current is not None:
            ask = self._asks[self._current]
            assert ask.sent_s is not None
            if now - ask.sent_s < self.config.stream_ack_timeout_s:
                return []
            if ask.tries < self.config.stream_tries:
                out.append(self._command(ask, now))
                return out
            ask.result = ask.last_answer if ask.last_answer is not None else "no_ack"
            self._current = None
            if ask.result == "no_ack" and not self._acked_this_round:
                # Not one answer this round: the vehicle does not answer the command
                # (or nothing reaches it); waiting out every message would take
                # len(messages) × tries × timeout before the data streams.
                for other in self._asks:
                    if other.result is None:
                        other.result = "no_ack"
        for i, ask in enumerate(self._asks):
            if ask.result is None:
                self._current = i
                out.append(self._command(ask, now))
                return out
        if not self._streams_planned:
            self._plan_streams()
        if self._stream_sends_left > 0 and now >= self._next_stream_s:
            # No ack exists for REQUEST_DATA_STREAM: sent a few times for a lossy link.
            self._stream_sends_left -= 1
            self._next_stream_s = now + self.config.stream_ack_timeout_s
            tsys, tcomp = self.target
            for stream, rate in self._streams.items():
                out.append(mavlink2.MAVLink_request_data_stream_message(
                    tsys, tcomp, stream, rate, 1))
                self.data_streams_sent += 1
        # All asked: the polls that follow cost one test until a new round.
        self._idle = self._stream_sends_left == 0
        return out

    @property
    def settled(self) -> bool:
        """Every message of this round answered or given up, data streams sent."""
        return (bool(self._asks) and all(a.result is not None for a in self._asks)
                and self._current is None and self._stream_sends_left == 0)

    # --- reports ------------------------------------------------------------------

    def results(self) -> dict[str, str]:
        """Per message, its answer in this round (``asking`` while in flight,
        ``waiting`` before its turn)."""
        out: dict[str, str] = {}
        for i, a in enumerate(self._asks):
            if a.result is not None:
                out[a.want.name] = a.result
            elif i == self._current:
                out[a.want.name] = "asking"
            else:
                out[a.want.name] = "waiting"
        return out

    def describe(self, can_send: bool = True) -> str:
        """What was asked, how and at what rate, and the answers, for one line."""
        if not self.enabled:
            return "asked nothing (stream requests off)"
        if self.target is None:
            return "asked nothing (no vehicle heartbeat yet)"
        if self._again_at_heartbeat is not None:
            return f"asking again at the vehicle's next heartbeat ({self._again_at_heartbeat})"
        if not self._asks or (self.commands_sent == 0 and not can_send):
            return "asked nothing yet (the connection cannot send yet)"
        by_rate: dict[float, list[str]] = {}
        for w in self.wanted:
            by_rate.setdefault(w.rate_hz, []).append(w.name)
        what = ", ".join(f"{','.join(names)} at {_rate_text(hz)}" for hz, names in by_rate.items())
        grouped: dict[str, list[str]] = {}
        for name, result in self.results().items():
            grouped.setdefault(result.replace("_", " "), []).append(name)
        # The commonest answer as a count, the others by name: one line stays readable.
        common = max(grouped, key=lambda r: len(grouped[r]))
        if len(grouped) == 1:
            acks = f"all {common}"
        else:
            named = [f"{r} {','.join(n)}" for r, n in grouped.items() if r != common]
            acks = "; ".join([*named, f"{common} the other {len(grouped[common])}"])
        text = f"asked SET_MESSAGE_INTERVAL for {what} (acks: {acks})"
        if self._streams:
            streams = ", ".join(f"{STREAM_NAMES.get(s, s)} at {r} Hz"
                                for s, r in self._streams.items())
            text += f"; REQUEST_DATA_STREAM {streams}"
        if self.rounds > 1:
            text += f"; asked {self.rounds} times"
        return text

    def summary(self) -> dict[str, Any]:
        return {
            "enabled": self.enabled,
            "rate_hz": self.config.stream_rate_hz,
            "slow_rate_hz": self.config.stream_slow_rate_hz,
            "rounds": self.rounds,
            "reasks": [{"t_s": round(t, 6), "why": why} for t, why in self.reasks],
            "results": self.results(),
            "data_streams": {STREAM_NAMES.get(s, str(s)): r for s, r in self._streams.items()},
            "commands_sent": self.commands_sent,
            "acks": self.acks,
            "stray_acks": self.stray_acks,
            "data_stream_requests_sent": self.data_streams_sent,
        }

    # --- inside -----------------------------------------------------------------

    def _start(self, now: float, why: str | None) -> None:
        self._again_at_heartbeat = None
        self.rounds += 1
        if why is not None:
            self.reasks.append((now, why))
        self._asks = [_Ask(w) for w in self.wanted]
        self._current = None
        self._acked_this_round = False
        self._command_known = False
        self._streams = {}
        self._streams_planned = False
        self._stream_sends_left = 0
        self._next_stream_s = now
        self._idle = False

    def _command(self, ask: _Ask, now: float) -> Any:
        assert self.target is not None
        # confirmation counts the retransmissions of one command, as the spec asks.
        confirmation = min(ask.tries, 255)
        ask.tries += 1
        ask.sent_s = now
        self.commands_sent += 1
        interval_us = 1e6 / ask.want.rate_hz
        tsys, tcomp = self.target
        return mavlink2.MAVLink_command_long_message(
            tsys, tcomp, MAV_CMD_SET_MESSAGE_INTERVAL, confirmation,
            float(ask.want.msg_id), interval_us, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _plan_streams(self) -> None:
        streams: dict[int, int] = {}
        for a in self._asks:
            if a.result in _FALL_BACK and a.want.stream is not None:
                # REQUEST_DATA_STREAM's rate is whole Hz; a group goes at its fastest member's.
                rate = max(1, round(a.want.rate_hz))
                streams[a.want.stream] = max(streams.get(a.want.stream, 0), rate)
        self._streams = streams
        self._streams_planned = True
        self._stream_sends_left = self.config.stream_tries if streams else 0
