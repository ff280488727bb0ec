"""Opening the bus from configuration alone, and recording everything on it.

Which bus: for each of interface, channel and bitrate, the command line wins,
then python-can's own configuration (``CAN_INTERFACE`` / ``CAN_CHANNEL`` /
``CAN_BITRATE``, ``CAN_CONFIG`` as JSON, then ``~/can.conf``, ``/etc/can.conf``,
``~/.canrc``), then the ``[can]`` section. A channel is only taken from a source
that also named the interface in use, so e.g. ``--interface udp_multicast`` does
not inherit the virtual bus's channel name. Nothing after this module depends
on which interface it is.

Recording: every frame this process sends goes through :meth:`MasterNetwork.send_message`
and every frame received passes one listener, so a single ``can.Logger`` (format
by the file's extension) sees all the traffic once. Interfaces that hand a
process its own frames back (udp_multicast does, whatever
``receive_own_messages`` says) would record them twice and feed them to the
subscribers; :class:`_Inbound` drops such echoes by matching them against what
was just sent.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import math
import subprocess
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import canopen

from hil.canmaster.canconfig import CanConfig
from hil.canmaster.echo import OwnFrames
from hil.canmaster.frames import CanFrame
from hil.canmaster.lockstep import LockstepBus
from hil.errors import BackendError, InputError

_LOG_SUFFIXES = (".asc", ".blf", ".log")


@dataclass(frozen=True)
class BusSettings:
    interface: str
    channel: str | None
    bitrate: int
    extra: dict[str, Any] = field(default_factory=dict)  # other keys from python-can's config
    sources: dict[str, str] = field(default_factory=dict)  # key -> "option" | "python-can" | "[can]"

    def kwargs(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.extra)
        out["interface"] = self.interface
        if self.channel is not None:
            out["channel"] = self.channel
        out["bitrate"] = self.bitrate
        return out

    def describe(self) -> str:
        return f"{self.interface}:{self.channel if self.channel is not None else '(default)'}"


def _python_can_config() -> dict[str, Any]:
    """python-can's configuration sources in its own order (``can.rc``, environment,
    config files), first value per key, without its check that an interface was found."""
    merged: dict[str, Any] = {}
    sources: list[dict[str, Any]] = [dict(can.rc), dict(can.util.load_environment_config())]
    try:
        sources.append(dict(can.util.load_file_config()))
    except (OSError, ValueError) as exc:
        raise InputError(f"python-can config file: {exc}") from None
    for cfg in sources:
        if "bustype" in cfg and not cfg.get("interface"):
            cfg["interface"] = cfg["bustype"]
        cfg.pop("bustype", None)
        for key, val in cfg.items():
            if key not in merged and val is not None:
                merged[key] = can.util.cast_from_string(val) if isinstance(val, str) else val
    return merged


def check_bitrate(bitrate: int) -> int:
    if not 10_000 <= bitrate <= 1_000_000:
        raise InputError(f"CAN bitrate {bitrate} bit/s outside 10000..1000000 (classic CAN)")
    return bitrate


def resolve_settings(cfg: CanConfig, options: Mapping[str, Any],
                     pc: Mapping[str, Any] | None = None) -> BusSettings:
    """Interface, channel and bitrate by precedence; ``pc`` is python-can's config (for tests)."""
    pc = dict(_python_can_config() if pc is None else pc)
    sources: dict[str, str] = {}
    if options.get("interface"):
        interface, sources["interface"] = str(options["interface"]), "option"
    elif pc.get("interface"):
        interface, sources["interface"] = str(pc["interface"]), "python-can"
    else:
        interface, sources["interface"] = cfg.interface, "[can]"
    if interface not in can.VALID_INTERFACES:
        raise InputError(f"unknown python-can interface {interface!r}; "
                         f"known: {', '.join(sorted(can.VALID_INTERFACES))}")
    channel: str | None = None
    if options.get("channel") is not None:
        channel, sources["channel"] = str(options["channel"]), "option"
    elif pc.get("channel") is not None and pc.get("interface", interface) == interface:
        channel, sources["channel"] = str(pc["channel"]), "python-can"
    elif cfg.interface == interface:
        channel, sources["channel"] = cfg.channel, "[can]"
    raw_bitrate: Any
    if options.get("bitrate") is not None:
        raw_bitrate, sources["bitrate"] = options["bitrate"], "option"
    elif pc.get("bitrate") is not None:
        raw_bitrate, sources["bitrate"] = pc["bitrate"], "python-can"
    else:
        raw_bitrate, sources["bitrate"] = cfg.bitrate, "[can]"
    try:
        bitrate = int(raw_bitrate)
    except (TypeError, ValueError):
        raise InputError(f"CAN bitrate {raw_bitrate!r} is not a whole number of bit/s") from None
    check_bitrate(bitrate)
    extra = {k: v for k, v in pc.items() if k not in ("interface", "channel", "bitrate")}
    if pc.get("interface") != interface:
        extra = {}  # keys such as a PCAN device id belong to the interface they were set for
    for key, value in (options.get("can_opts") or {}).items():  # --can-opt KEY=VALUE wins
        if key in ("interface", "channel", "bitrate"):
            raise InputError(f"--can-opt {key}=...: use --{key} for that")
        extra[key] = can.util.cast_from_string(value) if isinstance(value, str) else value
        sources[key] = "option"
    return BusSettings(interface, channel, bitrate, extra, sources)


def parse_can_opts(items: list[str] | None) -> dict[str, str]:
    """``--can-opt KEY=VALUE`` (repeatable): options passed to ``can.Bus`` as they are."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not key.strip().isidentifier():
            raise InputError(f"--can-opt {item!r}: must be KEY=VALUE (a python-can bus option, e.g. "
                             "receive_own_messages=false, fd=true, can_filters is not supported)")
        out[key.strip()] = value.strip()
    return out


# SocketCAN's error classes (linux/can/error.h: bits of an error frame's id); python-can's
# socketcan hands them over as the arbitration id, other interfaces as they can.
_ERROR_CLASSES = (
    (0x001, "tx_timeout"), (0x002, "lost_arbitration"), (0x004, "controller"),
    (0x008, "protocol"), (0x010, "transceiver"), (0x020, "no_ack"), (0x040, "bus_off"),
    (0x080, "bus_error"), (0x100, "restarted"),
)


@dataclass
class ErrorFrames:
    """Error frames the adapter reported, counted by class."""

    total: int = 0
    classes: dict[str, int] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, msg: can.Message) -> None:
        bits = int(msg.arbitration_id)
        names = [name for bit, name in _ERROR_CLASSES if bits & bit] or ["other"]
        with self._lock:
            self.total += 1
            for name in names:
                self.classes[name] = self.classes.get(name, 0) + 1

    @property
    def no_ack(self) -> bool:
        return bool(self.classes.get("no_ack"))

    def describe(self) -> str:
        parts = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sorted(self.classes.items()))
        return f"{self.total} error frame(s): {parts}"

    def as_dict(self) -> dict[str, Any]:
        return {"total": self.total, "classes": dict(sorted(self.classes.items()))}


def kernel_bitrate(channel: str | None) -> int | None:
    """A socketcan interface's bit rate as the kernel has it (``ip -details``), if it says."""
    if not channel:
        return None
    path = Path("/sys/class/net") / channel
    if not path.exists():
        return None
    try:
        r = subprocess.run(["ip", "-details", "-json", "link", "show", channel], capture_output=True,
                           text=True, timeout=5)
        info = json.loads(r.stdout or "[]")
        rate = info[0]["linkinfo"]["info_data"]["bittiming"]["bitrate"]
    except (OSError, ValueError, KeyError, IndexError, TypeError, subprocess.SubprocessError):
        return None
    return int(rate)


def bitrate_note(settings: BusSettings) -> str | None:
    """python-can's socketcan takes no bit rate (the kernel sets it): say so where one was asked."""
    if settings.interface != "socketcan" or settings.sources.get("bitrate") == "[can]":
        return None
    have = kernel_bitrate(settings.channel)
    if have == settings.bitrate:
        return None
    kernel = f"the kernel's is {have} bit/s" if have else "the kernel's applies (vcan has none)"
    return (f"socketcan: bitrate {settings.bitrate} bit/s is not applied by python-can; {kernel}; "
            f"set it with: ip link set {settings.channel} type can bitrate {settings.bitrate}")


class _HalfBuiltBus(logging.Filter):
    """Drops python-can's "was not properly shut down" for a bus whose constructor failed:
    there is nothing to shut down, and the error already says why in one line."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "not properly shut down" not in record.getMessage()


def open_bus(settings: BusSettings) -> can.BusABC:
    failure = ""
    bus_log = logging.getLogger("can.bus")
    quiet = _HalfBuiltBus()
    bus_log.addFilter(quiet)
    try:
        try:
            return can.Bus(**settings.kwargs())
        except OSError as exc:
            hint = ""
            if exc.errno == errno.EAFNOSUPPORT:
                hint = " (this kernel has no CAN support; see docs/can.md for vcan0 or a real adapter)"
            failure = f"{exc}{hint}"
        except (can.CanError, ValueError, ImportError, TypeError) as exc:
            failure = str(exc)
        # Leaving the handler dropped the traceback, and with it the half-built bus (its
        # __del__ ran just now, inside the filter).
    finally:
        bus_log.removeFilter(quiet)
    raise BackendError(f"can: cannot open {settings.describe()}: {failure}")


def check_log_path(path: str) -> Path:
    p = Path(path)
    if p.suffix.lower() not in _LOG_SUFFIXES:
        raise InputError(f"--can-log {path}: format by extension, one of {', '.join(_LOG_SUFFIXES)}")
    return p


def _copy(msg: can.Message, *, timestamp: float, channel: Any) -> can.Message:
    # A copy, not an edit: the same Message object is also dispatched to the master.
    return can.Message(
        timestamp=timestamp, arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=msg.data, is_fd=msg.is_fd,
        is_rx=msg.is_rx, bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator, channel=channel,
    )


def _numeric_channel(msg: can.Message) -> can.Message:
    """``msg`` itself, or a copy without a channel its log format cannot number."""
    ch = msg.channel
    if not isinstance(ch, str):
        return msg
    n = can.util.channel2int(ch)
    if n is not None and 0 <= n <= 0xFFFF:
        return msg
    return _copy(msg, timestamp=msg.timestamp, channel=None)


def _restamped(msg: can.Message, stamp: float) -> can.Message:
    return _copy(msg, timestamp=stamp, channel=msg.channel)


class TrafficLog:
    """A ``can.Logger`` fed from several threads (receiver, cycle, heartbeat)."""

    def __init__(self, path: str | Path, clock: Callable[[], float] | None = None) -> None:
        p = Path(path)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            self._writer = can.Logger(str(p))
        except (OSError, ValueError) as exc:
            raise InputError(f"--can-log {p}: {exc}") from None
        self.path = p
        # Lockstep passes its stepped time, so the log replays at the motion's pace rather
        # than at the speed the run was computed. Without it the frames keep the bus's own
        # stamps, never earlier than the last one logged: the receiver and the cycle log
        # from two threads, and ASC and BLF writers take an earlier stamp for absolute.
        self._clock = clock
        self._last_stamp = -math.inf
        # BLF and ASC store the channel as a small number: python-can takes a channel name's
        # trailing digits, which for a name like "bench-3f2a91774" overflow the field.
        self._numeric_channels = p.suffix.lower() in (".blf", ".asc")
        self._lock = threading.Lock()
        self._stopped = False
        self.frames = 0

    def __call__(self, msg: can.Message) -> None:
        if self._numeric_channels:
            msg = _numeric_channel(msg)
        with self._lock:
            if not self._stopped:
                stamp = self._clock() if self._clock is not None else msg.timestamp
                stamp = max(stamp, self._last_stamp)
                if stamp != msg.timestamp:
                    msg = _restamped(msg, stamp)
                self._last_stamp = stamp
                self._writer.on_message_received(msg)
                self.frames += 1

    def stop(self) -> None:
        with self._lock:
            if not self._stopped:
                self._stopped = True
                self._writer.stop()


class _Inbound(can.Listener):
    """Every received frame: echoes of our own dropped, the rest recorded and dispatched."""

    def __init__(self, network: MasterNetwork, downstream: can.Listener) -> None:
        self.network = network
        self.downstream = downstream

    def on_message_received(self, msg: can.Message) -> None:
        with self.network.rx_gate:
            if self.network.is_echo(msg):
                return
            self.network.received += 1
            if self.network.log is not None:
                self.network.log(msg)
            if msg.is_error_frame:
                self.network.errors.add(msg)
            if self.network.well_formed(msg):
                self.downstream.on_message_received(msg)

    def on_error(self, exc: Exception) -> None:
        self.network.receive_error = exc


class MasterNetwork(canopen.Network):
    """canopen's network on a bus we opened, with every frame in and out recorded."""

    def __init__(self, bus: can.BusABC, log: TrafficLog | None = None) -> None:
        super().__init__(bus)
        self.log = log
        self.sent = 0
        self.received = 0
        self.send_errors = 0
        self.receive_error: Exception | None = None
        self.errors = ErrorFrames()
        self._own = OwnFrames()  # what was sent, to recognise its echo
        # Held by the cycle over its burst (RPDOs + SYNC): the receiving thread hands nothing
        # over meanwhile. On an interface that echoes, each frame of the burst comes straight
        # back, and the receiver would take the interpreter from the sender at every send to
        # drop it, delaying the SYNC by six echoes; held off, it drops them while the drives
        # answer. Re-entrant: in lockstep the cycle's own thread may dispatch inside a burst.
        self.rx_gate: contextlib.AbstractContextManager[object] = threading.RLock()
        self.malformed = 0
        # Lockstep (a LockstepBus answering what is sent): the answer is dispatched here,
        # right after the send, before a blocking canopen call waits for it.
        self._dispatching = False
        # Kept from the start: a fault injector may later wrap the bus it was given.
        self.lockstep: LockstepBus | None = bus if isinstance(bus, LockstepBus) else None
        self._lengths: dict[int, int] = {}
        self.listeners = [_Inbound(self, self.listeners[0])]  # type: ignore[list-item]
        # A short notifier cycle: stopping the notifier (lockstep hand-over) waits for it.
        self.NOTIFIER_CYCLE = 0.05

    def expect_length(self, cob_id: int, n_bytes: int) -> None:
        """Frames on ``cob_id`` with another length are recorded but never dispatched."""
        self._lengths[cob_id] = n_bytes

    def well_formed(self, msg: can.Message) -> bool:
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            # None of these is CANopen traffic of ours; a 29-bit id would alias an 11-bit one.
            return False
        want = self._lengths.get(int(msg.arbitration_id))
        if want is not None and len(msg.data) != want:
            self.malformed += 1
            return False
        return True

    def pump(self, limit: int | None = None) -> int:
        """Dispatch what is waiting on the bus (at most ``limit`` frames), in this thread
        (notifier stopped): lockstep, and the wall-clock run's cycle."""
        n = 0
        bus = self.bus
        if bus is None:
            return 0
        inbound = self.listeners[0]
        while limit is None or n < limit:
            try:
                msg = bus.recv(timeout=0)
            except can.CanError as exc:
                self.receive_error = exc  # kept as receive_one and the notifier keep it
                raise
            if msg is None:
                break
            inbound.on_message_received(msg)  # type: ignore[no-untyped-call]
            n += 1
        return n

    def receive_one(self, timeout_s: float) -> bool:
        """The next frame within ``timeout_s``, dispatched in this thread; False if none came.

        The wall-clock run's cycle receives its answers itself (notifier stopped): no
        second thread to wake per frame and to hand the answers over, none competing for
        the interpreter while the burst goes out (the frames wait in the interface's queue,
        stamped as they came). A receive error is kept, as the notifier keeps it, and
        raised: the cycle ends on it."""
        bus = self.bus
        if bus is None:
            raise BackendError("can: not connected to a bus")
        try:
            msg = bus.recv(timeout=timeout_s)
        except can.CanError as exc:
            self.receive_error = exc
            raise
        if msg is None:
            return False
        self.listeners[0].on_message_received(msg)  # type: ignore[no-untyped-call]
        return True

    def start_notifier(self) -> None:
        if self.notifier is None and self.bus is not None:
            self.notifier = can.Notifier(self.bus, self.listeners, self.NOTIFIER_CYCLE)

    def stop_notifier(self) -> None:
        if self.notifier is not None:
            self.notifier.stop(2.0)
            self.notifier = None

    def start(self) -> None:
        # canopen's connect() with a bus already set only starts the notifier.
        self.connect()

    @property
    def echoes(self) -> int:
        """Own frames handed back by the interface, recognised and dropped."""
        return self._own.echoes

    def is_echo(self, msg: can.Message) -> bool:
        return self._own.is_echo(msg)

    def send_message(self, can_id: int, data: bytes | bytearray | list[int] | None,
                     remote: bool = False) -> None:
        payload = bytes(data or b"")
        msg = can.Message(arbitration_id=can_id, data=payload, is_extended_id=can_id > 0x7FF,
                          is_remote_frame=remote, is_rx=False)
        if self.bus is None:
            raise BackendError("can: not connected to a bus")
        key = (can_id, payload, remote)
        with self.send_lock:
            # Registered before it goes out: on a loopback its echo may be back (and read by
            # the notifier thread) before send() returns.
            t_reg = self._own.register(key)
            try:
                self.bus.send(msg)
            except can.CanError:
                self.send_errors += 1
                self._own.unregister(key, t_reg)
                raise
            msg.timestamp = time.time()
            self.sent += 1
            if self.log is not None:
                self.log(msg)
        ls = self.lockstep
        if ls is not None and ls.answer_sends and not self._dispatching:
            self._dispatching = True
            try:
                self.pump()
            finally:
                self._dispatching = False

    def send_frame(self, frame: CanFrame) -> None:
        self.send_message(frame.cob_id, frame.data)

    def close(self) -> None:
        """Stop receiving and shut the bus; safe to call twice."""
        if self.notifier is not None:
            with contextlib.suppress(Exception):
                self.notifier.stop(1.0)
            self.notifier = None
        if self.bus is not None:
            with contextlib.suppress(Exception):
                self.bus.shutdown()
            self.bus = None
