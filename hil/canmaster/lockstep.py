"""Lockstep as a bus: the master's python-can bus when the in-process drives run on its time.

With ``--clock sim`` the master and its six drives share one thread, and the drives' time
passes only when the master's cycle says so (:meth:`LockstepBus.advance`), so a run is the
same every time and takes no wall time waiting. A frame the master sends is answered at
once, before ``send`` returns, while ``answer_sends`` is on (bring-up, SDO transfers between
cycles, shutdown: a blocking canopen call then finds its answer already there); during the
run it is off and the drives answer the SYNC as their time passes. Receiving is what it is
on any bus: the master's network takes what is waiting (``recv``), in its own thread.
"""

from __future__ import annotations

from typing import Protocol

import can


class SteppedDrives(Protocol):
    """What the bus steps: the in-process drives (:class:`hil.canmaster.localdrives.LocalDrives`)."""

    def step(self, dt_s: float) -> None: ...

    def answer_now(self) -> None: ...


class LockstepBus(can.BusABC):
    """``inner`` (the master's own bus), with the drives on the other end stepped by it."""

    def __init__(self, inner: can.BusABC, drives: SteppedDrives) -> None:
        self.inner = inner
        self.drives = drives
        self.answer_sends = True
        self.time_s = 0.0  # the drives' time: only advance moves it
        super().__init__(channel=getattr(inner, "channel_info", "lockstep"))
        self.channel_info = f"lockstep over {getattr(inner, 'channel_info', inner)}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        if self.answer_sends:
            self.drives.answer_now()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # Nothing comes while the drives' time stands still: what is there is all there is,
        # whatever the timeout (waiting would only spin).
        return self.inner.recv(timeout=0)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout=0), False

    def advance(self, dt_s: float) -> None:
        """Let ``dt_s`` of the drives' time pass (their answers wait on the bus)."""
        self.drives.step(dt_s)
        self.time_s += dt_s

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()
