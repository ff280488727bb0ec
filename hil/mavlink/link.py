"""``tcp:HOST:PORT`` as a client that never blocks the control loop.

pymavlink's ``mavtcp`` connects with a blocking ``connect()`` and, when asked to
reconnect, retries with ``time.sleep(reconnect_delay)`` in between (6 tries of
1 s by default); without ``autoreconnect`` a closed connection is never noticed
and the feed would read nothing, silently, for the rest of the run. ArduPilot
SITL serves MAVLink on TCP 5760 and closes it when it restarts.

:class:`TcpLink` connects with a non-blocking ``connect`` that :meth:`service`
checks each poll (the socket's pending error, then whether it has a peer), notices a drop (EOF, reset,
refused) in :meth:`recv` or :meth:`write`, and reconnects after a wait that
doubles from ``tcp_reconnect_min_s`` to ``tcp_reconnect_max_s``. It has the
``recv``/``write``/``close`` that pymavlink's encoder and the feed use. The
clock is passed in to :meth:`service`; nothing here sleeps.
"""

from __future__ import annotations

import errno
import os
import socket

from hil.errors import InputError

# Bytes written while the peer reads nothing are kept up to this, then the
# connection counts as dropped (a stuck peer): a partial packet must never go out
# and the rest be lost, which would break the stream's framing.
MAX_PENDING_BYTES = 65536
# A connect still unanswered after this long is given up and tried again.
CONNECT_TIMEOUT_S = 2.0
_WOULD_BLOCK = {errno.EAGAIN, errno.EWOULDBLOCK, errno.EINPROGRESS, errno.EALREADY}


class TcpLink:
    """A TCP client connection to HOST:PORT with non-blocking (re)connects."""

    def __init__(self, host: str, port: int, *, min_backoff_s: float,
                 max_backoff_s: float) -> None:
        try:
            infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_STREAM)
        except (OSError, UnicodeError) as exc:
            raise InputError(f"tcp:{host}:{port}: cannot resolve {host!r}: {exc}") from None
        addr = infos[0][4]
        self.address: tuple[str, int] = (str(addr[0]), int(addr[1]))
        self.min_backoff_s = min_backoff_s
        self.max_backoff_s = max_backoff_s
        self._sock: socket.socket | None = None
        self.state = "idle"  # idle (waiting to try), connecting, connected, closed
        self._now = 0.0
        self._next_try_s: float | None = None  # None: at the first service
        self._try_started_s = 0.0
        self._backoff_s = min_backoff_s
        self._pending = bytearray()
        self.attempts = 0
        self.connects = 0
        self.drops = 0
        self.failed_attempts = 0
        self.last_error: str | None = None
        self._new_connection = False

    # --- the poll ------------------------------------------------------------------

    def service(self, now: float) -> bool:
        """Advance connecting; True once when a connection has just been made."""
        self._now = now
        if self.state == "closed":
            return False
        if self.state == "idle" and (self._next_try_s is None or now >= self._next_try_s):
            self._start_connect(now)
        if self.state == "connecting":
            self._check_connect(now)
        if self.state == "connected" and self._pending:
            self._flush()
        made, self._new_connection = self._new_connection, False
        return made

    @property
    def connected(self) -> bool:
        return self.state == "connected"

    @property
    def can_send(self) -> bool:
        """What the feed asks of any connection before it asks the vehicle for data."""
        return self.connected

    def describe(self) -> str:
        """The link's state for one line."""
        if self.connected:
            return "connected"
        why = f": {self.last_error}" if self.last_error else ""
        return (f"not connected{why} ({self.failed_attempts} failed tries, retrying "
                f"every ≤ {self.max_backoff_s:g} s)")

    # --- what pymavlink and the feed call -----------------------------------------------

    def recv(self, n: int = 4096) -> bytes:
        if self._sock is None or not self.connected:
            return b""
        try:
            data = self._sock.recv(n)
        except BlockingIOError:
            return b""
        except OSError as exc:
            self._drop(exc.strerror or str(exc))
            return b""
        if not data:
            self._drop("closed by the other end")
        return data

    def write(self, buf: bytes | bytearray) -> None:
        # While down, packets are dropped, not queued: a stale heartbeat or request
        # is worth nothing after a reconnect, which asks afresh.
        if self._sock is None or not self.connected:
            return
        self._pending += buf
        if len(self._pending) > MAX_PENDING_BYTES:
            self._drop("the other end reads nothing")
            return
        self._flush()

    def close(self) -> None:
        self._close_socket()
        self.state = "closed"

    # --- inside --------------------------------------------------------------------

    def _start_connect(self, now: float) -> None:
        self.attempts += 1
        self._try_started_s = now
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        code = sock.connect_ex(self.address)
        if code == 0:
            self._connected()
        elif code in _WOULD_BLOCK:
            self.state = "connecting"
        else:
            self._failed(os.strerror(code), now)

    def _check_connect(self, now: float) -> None:
        assert self._sock is not None
        # Neither call waits: a failed connect leaves its error pending, a made one a peer.
        code = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if code != 0:
            self._failed(os.strerror(code), now)
            return
        try:
            self._sock.getpeername()
        except OSError:  # ENOTCONN: still under way
            if now - self._try_started_s > CONNECT_TIMEOUT_S:
                self._failed("no answer to connect", now)
            return
        self._connected()

    def _connected(self) -> None:
        self.state = "connected"
        self.connects += 1
        self._backoff_s = self.min_backoff_s
        self._pending.clear()
        self._new_connection = True

    def _failed(self, why: str, now: float) -> None:
        self.failed_attempts += 1
        self.last_error = why
        self._close_socket()
        self.state = "idle"
        self._next_try_s = now + self._backoff_s
        self._backoff_s = min(self.max_backoff_s, 2 * self._backoff_s)

    def _drop(self, why: str) -> None:
        self.drops += 1
        self.last_error = why
        self._close_socket()
        self.state = "idle"
        # The first retry comes soon: a server that restarts listens again quickly.
        self._backoff_s = self.min_backoff_s
        self._next_try_s = self._now + self._backoff_s

    def _flush(self) -> None:
        assert self._sock is not None
        try:
            sent = self._sock.send(self._pending)
        except BlockingIOError:
            return
        except OSError as exc:
            self._drop(exc.strerror or str(exc))
            return
        del self._pending[:sent]

    def _close_socket(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._pending.clear()
