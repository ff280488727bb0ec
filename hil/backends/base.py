"""The backend seam: what goes down (Setpoint), what comes up (Feedback), and the base class
that owns every backend's lifecycle."""

from __future__ import annotations

import abc
import dataclasses
import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, TypeVar

from hil.errors import BackendError, DriveFault, InputError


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
    """Backend options as the command line gives them (``interface``, ``gui``...): each
    backend turns them into its own typed, frozen options (:func:`options_from`)."""

    def get_str(self, key: str, default: str | None = None) -> str | None:
        v = self.get(key, default)
        return None if v is None else str(v)


_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")

OptionsT = TypeVar("OptionsT")


def option_flag(backend: str, key: str, value: object) -> bool:
    """A flag option: a bool, or its text (``--can-opt``-style strings)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in _TRUE + _FALSE:
        return value.lower() in _TRUE
    raise InputError(f"{backend} option {key}={value!r}: must be true or false")


def option_number(backend: str, key: str, value: object, *, positive: bool = True) -> float:
    """A number option (Hz, ...): finite, and > 0 unless told otherwise."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or (positive and v <= 0):
        raise InputError(f"{backend} option {key}={value!r}: must be a number"
                         + (" > 0" if positive else ""))
    return v


def options_from(cls: type[OptionsT], backend: str, given: Mapping[str, Any] | OptionsT) -> OptionsT:
    """``cls`` (a backend's frozen options dataclass) from ``given``; an option it does not
    have is refused in one line naming those it has."""
    if isinstance(given, cls):
        return given
    assert isinstance(given, Mapping)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise InputError(f"{backend}: unknown backend option {unknown[0]!r}; allowed: "
                         f"{', '.join(sorted(names))}")
    return cls(**{k: v for k, v in given.items() if v is not None})


class State(enum.Enum):
    """Where a backend is in its life. The base class alone moves it (and a backend's
    fault handling, by :meth:`Backend._faulted`)."""

    CLOSED = "closed"
    CONNECTING = "connecting"
    CONNECTED = "connected"
    ENABLING = "enabling"  # from here a failure may leave some actuators powered
    ENABLED = "enabled"
    FAULTED = "faulted"  # a drive fault stopped the actuators; disable and close remain
    DISABLED = "disabled"


# The states a disable has work to do in: the actuators may be powered (or, for a bus,
# the drives started).
_POWERED = (State.CONNECTED, State.ENABLING, State.ENABLED, State.FAULTED)
_READABLE = (State.CONNECTED, State.ENABLING, State.ENABLED, State.FAULTED, State.DISABLED)


class Backend(abc.ABC):
    """Everything below the scheduler, as a template (python-can's ``BusABC``, ros2_control's
    hardware interface): this class owns the lifecycle

        CLOSED → connect → CONNECTED → enable → ENABLED → write/read per tick
               → disable → DISABLED → close → CLOSED

    with the checks that go with it: each call in the wrong state is refused, naming the
    state; a setpoint without ``legs`` finite strokes at a finite time is refused before
    any backend sees it; a failed connect releases what it opened; a ``DriveFault`` from a
    write leaves the backend FAULTED (disable and close still work); ``close`` is safe
    twice. Backends fill in ``_connect``, ``_enable``, ``_write``, ``_read``,
    ``_disable`` and ``_close``.
    """

    name: str = "?"
    legs: int = 6
    _state: State = State.CLOSED

    @property
    def state(self) -> State:
        return self._state

    def _refuse(self, what: str) -> BackendError:
        return BackendError(f"{self.name}: {what} in state {self._state.value}")

    # -- the lifecycle (not overridden) ---------------------------------------------------------
    def connect(self) -> None:
        """Open the transport / world; nothing moves."""
        if self._state is not State.CLOSED:
            raise self._refuse("connect")
        self._state = State.CONNECTING
        try:
            self._connect()
        except BaseException:
            try:
                self._close()
            finally:
                self._state = State.CLOSED
            raise
        self._state = State.CONNECTED

    def enable(self) -> Feedback:
        """Power the actuators holding their present positions; return where they are."""
        if self._state is not State.CONNECTED:
            raise self._refuse("enable")
        self._state = State.ENABLING
        fb = self._enable()  # raising, it leaves ENABLING (or FAULTED): disable walks down
        self._state = State.ENABLED
        return fb

    def write(self, setpoint: Setpoint) -> None:
        """Send one tick's setpoints (already through the workspace guard)."""
        if self._state is not State.ENABLED:
            raise self._refuse("write")
        strokes = setpoint.stroke_m
        if len(strokes) != self.legs or not all(math.isfinite(v) for v in strokes):
            raise BackendError(f"{self.name}: a setpoint needs {self.legs} finite strokes, "
                               f"got {strokes!r}")
        if not math.isfinite(setpoint.t_s):
            raise BackendError(f"{self.name}: setpoint time {setpoint.t_s!r} is not finite")
        try:
            self._write(setpoint)
        except DriveFault:
            self._state = State.FAULTED
            raise

    def read(self, t_s: float) -> Feedback:
        """Measured state after the last write, for the tick of time ``t_s`` (the scheduler's
        clock: the last setpoint's)."""
        if self._state not in _READABLE:
            raise self._refuse("read")
        return self._read(t_s)

    def disable(self) -> None:
        """Stop and de-energize; positions are held by the mechanics. Nothing to do unless
        connected."""
        if self._state not in _POWERED:
            return
        was = self._state
        try:
            self._disable(was)
        finally:
            self._state = State.DISABLED

    def close(self) -> None:
        """Release everything; safe to call twice."""
        if self._state is State.CLOSED:
            return
        try:
            self._close()
        finally:
            self._state = State.CLOSED

    def _require_period(self, run_period_s: float, own_period_s: float) -> None:
        """One route for the rate: a backend made for one tick rate (its ``rate_hz`` option)
        refuses a run at another."""
        if abs(run_period_s - own_period_s) > 1e-9 * own_period_s:
            raise BackendError(f"{self.name}: the run ticks at {1 / run_period_s:g} Hz but this "
                               f"backend was made for {1 / own_period_s:g} Hz (backend option rate_hz)")

    def _faulted(self) -> None:
        """For a backend that stops on a fault of its own (a quick stop at enable)."""
        if self._state is not State.CLOSED:
            self._state = State.FAULTED

    # -- what a backend fills in ----------------------------------------------------------------
    @abc.abstractmethod
    def _connect(self) -> None:
        """Open; on an exception the base calls ``_close`` (release what was opened)."""

    @abc.abstractmethod
    def _enable(self) -> Feedback: ...

    @abc.abstractmethod
    def _write(self, setpoint: Setpoint) -> None:
        """``setpoint`` has ``legs`` finite strokes at a finite time. A drive fault raises
        ``DriveFault`` (the base marks the backend FAULTED)."""

    @abc.abstractmethod
    def _read(self, t_s: float) -> Feedback: ...

    @abc.abstractmethod
    def _disable(self, was: State) -> None:
        """Called once per connection, in CONNECTED, ENABLING, ENABLED or FAULTED (``was``)."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release everything, whatever state; also after a failed ``_connect``."""

    # -- reporting --------------------------------------------------------------------------------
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
