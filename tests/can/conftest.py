"""Shared pieces of the CAN master's tests: unique virtual channels, a backend on them,
and a reader of CAN logs (frames are lost on purpose with hil.testing.injectors)."""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from hil.backends.base import BackendOptions, Setpoint
from hil.canmaster.backend import CanBackend
from hil.config import Config
from hil.geometry import Platform


@pytest.fixture
def channel() -> str:
    return f"can-test-{uuid.uuid4().hex[:12]}"


@pytest.fixture
def backend_factory(config: Config, platform: Platform, channel: str) -> Iterator[Callable[..., CanBackend]]:
    made: list[CanBackend] = []

    def make(cfg: Config | None = None, **options: Any) -> CanBackend:
        # The test hooks go to the constructor; the rest are the backend's options.
        hooks = {k: options.pop(k) for k in ("plant", "drive_bus_wrap") if k in options}
        opts: dict[str, Any] = {"channel": channel, "clock": "sim"}
        opts.update(options)
        b = CanBackend(cfg or config, platform, BackendOptions(opts), **hooks)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def hold(backend: CanBackend, stroke: tuple[float, ...], ticks: int, t0: float = 0.0) -> float:
    """Command the same strokes for ``ticks`` ticks; returns the next tick time."""
    period = backend.period_s
    t = t0
    for _ in range(ticks):
        backend.write(Setpoint(t, stroke, (0.0,) * 6, (1500.0,) * 6))
        backend.read(t)
        t += period
    return t


def ramp(backend: CanBackend, start: tuple[float, ...], speed_m_s: float, ticks: int,
         t0: float = 0.0) -> float:
    period = backend.period_s
    t = t0
    for k in range(1, ticks + 1):
        stroke = tuple(s + speed_m_s * period * k for s in start)
        backend.write(Setpoint(t, stroke, (speed_m_s,) * 6, (1500.0,) * 6))
        backend.read(t)
        t += period
    return t


def read_log(path: Path) -> list[can.Message]:
    return list(can.LogReader(str(path)))


def count_cycles(messages: list[can.Message], n_drives: int = 6) -> tuple[int, list[int]]:
    """SYNCs in a log and, for each, how many RPDOs were sent since the previous one."""
    syncs = 0
    per_sync: list[int] = []
    rpdos = 0
    for m in messages:
        cob = m.arbitration_id
        if cob == 0x080 and len(m.data) == 0:
            syncs += 1
            per_sync.append(rpdos)
            rpdos = 0
        elif 0x201 <= cob <= 0x27F:
            rpdos += 1
    return syncs, per_sync
