"""A process's own frames handed back by its interface (udp_multicast does, whatever
``receive_own_messages`` says), recognised by content and dropped.

On CANopen each COB-ID has one producer, so a received frame with the id, data and
remote flag of one this process sent within the last moments is that frame coming
back, not another node's. Sent frames are registered before they go out (on a
loopback the echo may be read by another thread before ``send`` returns) and expire
after ``ECHO_WINDOW_S``.

:class:`OwnFrames` is the matching (the master's network uses it);
:class:`EchoDroppingBus` wraps a bus for the virtual drives' process, whose drive group
already hands each drive's frames to the others itself: an echo would reach every
drive a second time.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import can

ECHO_WINDOW_S = 2.0  # an echo comes back within milliseconds; older entries are not echoes
# python-can interfaces that hand a process its own frames back.
ECHOING_INTERFACES = frozenset({"udp_multicast"})

Key = tuple[int, bytes, bool]


def key_of(msg: can.Message) -> Key:
    return (int(msg.arbitration_id), bytes(msg.data), bool(msg.is_remote_frame))


class OwnFrames:
    """The frames sent in the last ``ECHO_WINDOW_S`` not yet matched by their echo."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        # Their order (for expiry) and a count per content (an O(1) look-up per frame).
        self._order: deque[tuple[float, Key]] = deque()
        self._times: dict[Key, deque[float]] = {}
        self._lock = threading.Lock()
        self.echoes = 0

    def _expire(self, now: float) -> None:
        # Global order for expiry; per content, the send times not yet matched by an echo.
        # A matched echo takes the oldest time of its content, so an expiring entry that
        # was matched is no longer at the front of its content's queue.
        order = self._order
        while order and now - order[0][0] > ECHO_WINDOW_S:
            t, key = order.popleft()
            times = self._times.get(key)
            if times and times[0] <= t:
                times.popleft()
            if times is not None and not times:
                del self._times[key]

    def register(self, key: Key) -> float:
        """Before sending: returns the time it is registered under (for :meth:`unregister`)."""
        with self._lock:
            now = self._clock()
            self._expire(now)
            self._order.append((now, key))
            self._times.setdefault(key, deque()).append(now)
            return float(now)

    def unregister(self, key: Key, t: float) -> None:
        """The send failed: no echo will come."""
        with self._lock:
            times = self._times.get(key)
            if times and times[-1] == t:
                times.pop()

    def is_echo(self, msg: can.Message) -> bool:
        key = key_of(msg)
        with self._lock:
            self._expire(self._clock())
            times = self._times.get(key)
            if not times:
                return False
            times.popleft()
            self.echoes += 1
            return True


class EchoDroppingBus(can.BusABC):
    """``bus`` with this process's own frames taken out of what it receives (``recv``
    returns the next frame that is not an echo, within the same timeout)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.own = OwnFrames()
        super().__init__(channel=bus.channel_info)
        self.channel_info = bus.channel_info

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        key = key_of(msg)
        t = self.own.register(key)
        try:
            self.bus.send(msg, timeout)
        except can.CanError:
            self.own.unregister(key, t)
            raise

    def recv(self, timeout: float | None = None) -> can.Message | None:
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            msg = self.bus.recv(left)
            if msg is None or not self.own.is_echo(msg):
                return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True  # recv itself is overridden; here for the ABC

    def fileno(self) -> int:
        return self.bus.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self.bus.shutdown()
