"""Types of the backend seam: what goes down (Setpoint) and what comes up (Feedback)."""

from __future__ import annotations

import abc
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any


@dataclass(frozen=True)
class Setpoint:
    """One tick's command for all six actuators; positions are absolute, never deltas.

    ``stroke_m`` is the actuator position, 0 = fully retracted (home).
    """

    t_s: float  # command time (the scheduler's clock) at which this applies
    stroke_m: tuple[float, ...]
    velocity_m_s: tuple[float, ...]
    pulse_us: tuple[float, ...]


@dataclass(frozen=True)
class Feedback:
    """What a backend measured, as of its last read."""

    t_s: float
    stroke_m: tuple[float, ...]
    forces_n: tuple[float | None, ...] | None = None  # per leg where the backend measures it
    pose: tuple[float, ...] | None = None  # measured platform pose (the twin), else None
    status: tuple[str, ...] | None = None  # per-leg state text (e.g. a 402 state)
    extra: Mapping[str, float] = field(default_factory=dict)  # e.g. constraint_gap_m


class BackendOptions(dict[str, Any]):
    """Backend-specific options from the command line (``interface``, ``gui``...)."""

    def get_str(self, key: str, default: str | None = None) -> str | None:
        v = self.get(key, default)
        return None if v is None else str(v)


class Backend(abc.ABC):
    """Everything below the scheduler. ``close`` is safe to call twice."""

    name: str = "?"

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the transport / world; nothing moves."""

    @abc.abstractmethod
    def enable(self) -> Feedback:
        """Power the actuators holding their present positions; return where they are."""

    @abc.abstractmethod
    def write(self, setpoint: Setpoint) -> None:
        """Send one tick's setpoints (already through the workspace guard)."""

    @abc.abstractmethod
    def read(self) -> Feedback:
        """Measured state after the last write."""

    @abc.abstractmethod
    def disable(self) -> None:
        """Stop and de-energize; positions are held by the mechanics."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release everything; idempotent."""

    def summary(self) -> dict[str, Any]:
        """Backend-specific figures for summary.json (bus load, saturation...)."""
        return {}

    def idle_limit_s(self) -> float | None:
        """How long the backend may go without a write once enabled before its hardware
        stops by itself (a drive's RPDO time-out), or None: no limit. Longer work between
        enable and the first tick (planning a long run) is done with the legs held by
        writes at this rate (``Runner``)."""
        return None

    def latency_s(self, period_s: float) -> float:
        """How far measured positions trail the command (tracking error is taken against
        the command this long ago). One tick by default: a drive latches a setpoint at
        one tick and reports the motion it caused at the next."""
        return period_s

    def __enter__(self) -> Backend:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
