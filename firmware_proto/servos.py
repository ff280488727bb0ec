"""Run virtual drives on any python-can interface until stopped (``stewart-hil servos``)."""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any

import can

from firmware_proto.group import DriveGroup
from firmware_proto.plant import Plant
from firmware_proto.virtual_drive import ServoCalibration
from hil.errors import BackendError
from hil.realtime import frozen_heap


def open_bus(interface: str, channel: str, bitrate: int | None) -> can.BusABC:
    kwargs: dict[str, Any] = {"interface": interface, "channel": channel}
    if bitrate is not None:
        kwargs["bitrate"] = bitrate
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BackendError(f"cannot open CAN {interface}:{channel}: {exc}") from exc


def run_servos(bus: can.BusABC, nodes: Sequence[int], duration_s: float | None = None,
               tick_s: float = 0.001, stop: threading.Event | None = None,
               on_ready: Callable[[], None] | None = None, plant: Plant | None = None,
               servo: ServoCalibration | None = None,
               on_stop: Callable[[DriveGroup, dict[str, Any]], None] | None = None) -> int:
    """Serve ``nodes`` on ``bus`` until ``stop`` is set, ``duration_s`` passes, or SIGTERM/SIGINT.

    ``on_ready`` runs once the drives are up and the signals are handled, so a
    supervisor that waits for it may signal the process from then on; ``on_stop``
    gets the stopped group (its drives' last states) and the garbage collector's
    pauses meanwhile, before the bus is let go.
    """
    stop = stop or threading.Event()
    previous: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():
        def _on_signal(signum: int, frame: FrameType | None) -> None:
            stop.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _on_signal)
    group = DriveGroup(bus, nodes, plant=plant, servo=servo)
    end = None if duration_s is None else time.monotonic() + duration_s
    # Full garbage collections would walk every object with the interpreter lock held
    # (5-9 ms with pybullet and numpy loaded: bench --only gc): the drives' thread held back.
    with frozen_heap() as pauses:
        group.start(tick_s=tick_s)
        try:
            if on_ready is not None:
                on_ready()
            while not stop.is_set():
                if end is not None and time.monotonic() >= end:
                    break
                stop.wait(0.05 if end is None else max(0.0, min(0.05, end - time.monotonic())))
        finally:
            group.stop()
            if on_stop is not None:
                on_stop(group, pauses.as_dict())
            for signum, handler in previous.items():
                signal.signal(signum, handler)
    return 0
