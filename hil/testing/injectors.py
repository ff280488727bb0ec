"""Fault injectors that sit on a python-can bus: the pieces the fault harness arms mid-run.

``DriveBusTap`` goes around the in-process drives' bus (the CAN backend's
``drive_bus_wrap`` hook): frames the drives send can be dropped or held back.
``FailingBus`` goes around the master's own bus, swapped in at the injection
tick, and makes ``send``/``recv`` raise what an adapter in bus-off raises.
Both pass everything through untouched until armed, so the run up to the
injection is an ordinary run.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import can

Predicate = Callable[[can.Message], bool]


def _never(_msg: can.Message) -> bool:
    return False


def first(count: int, pred: Predicate) -> Predicate:
    """``pred``, but only for the first ``count`` frames it holds for: "lose one TPDO"."""
    left = [count]

    def once(msg: can.Message) -> bool:
        if left[0] > 0 and pred(msg):
            left[0] -= 1
            return True
        return False

    return once


class DriveBusTap:
    """Around the drives' bus: ``drop(msg)`` loses a frame, ``late(msg)`` sends it
    ``delay_s`` later from a timer thread (wall clock only: in lockstep nothing waits).
    """

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.drop: Predicate = _never
        self.late: Predicate = _never
        self.delay_s = 0.0
        self.dropped = 0
        self.delayed = 0
        self.released = 0
        self._timers: list[threading.Timer] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.drop(msg):
            self.dropped += 1
            return
        if self.late(msg):
            self.delayed += 1
            t = threading.Timer(self.delay_s, self._release, (msg,))
            t.daemon = True
            self._timers.append(t)
            t.start()
            return
        self.inner.send(msg, timeout)

    def _release(self, msg: can.Message) -> None:
        try:
            self.inner.send(msg)
            self.released += 1
        except can.CanError:
            pass  # the bus closed while the frame was on its way: it is lost, as on a wire

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.inner.recv(timeout)

    def shutdown(self) -> None:
        for t in self._timers:
            t.cancel()
        self.inner.shutdown()


class NullBus:
    """A bus that carries nothing: the drives' own time goes on after the master's bus is gone."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        return None

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return None

    def shutdown(self) -> None:
        return None


class FailingBus:
    """Around the master's bus: once ``armed``, ``send`` (unless ``fail_send`` is off) and
    ``recv`` (if ``fail_recv``) raise ``can.CanOperationError``, as python-can does for an
    adapter gone bus-off or one whose receive path failed."""

    def __init__(self, inner: Any, *, fail_recv: bool = False, fail_send: bool = True) -> None:
        self.inner = inner
        self.armed = False
        self.fail_recv = fail_recv
        self.fail_send = fail_send
        self.send_errors = 0
        self.recv_errors = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.armed and self.fail_send:
            self.send_errors += 1
            raise can.CanOperationError("injected: bus-off (transmit error counter > 255)")
        self.inner.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.armed and self.fail_recv:
            self.recv_errors += 1
            raise can.CanOperationError("injected: adapter receive error")
        msg: can.Message | None = self.inner.recv(timeout)
        return msg

    def shutdown(self) -> None:
        self.inner.shutdown()

    def __getattr__(self, name: str) -> Any:
        # canopen and python-can's Notifier ask the bus for more than send/recv.
        return getattr(self.inner, name)
