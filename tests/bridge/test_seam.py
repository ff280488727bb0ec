"""The backend seam as a template: the base class owns the lifecycle, for every backend alike.

A plain subclass that records which of its parts were called shows what the base does
itself (refusals, the setpoint check, release after a failed connect, FAULTED after a drive
fault, close twice); each registered backend then goes through the same table of refusals."""

from __future__ import annotations

import dataclasses
import math
import uuid
from collections.abc import Iterator

import pytest

from hil.backends import REGISTRY, create_backend
from hil.backends.base import Backend, Feedback, Setpoint, State
from hil.config import Config
from hil.errors import BackendError, DriveFault, InputError
from hil.geometry import Platform

START = (0.05,) * 6


def sp(t: float, stroke: tuple[float, ...] = START) -> Setpoint:
    return Setpoint(t, stroke, (0.0,) * len(stroke), (1500.0,) * len(stroke))


class Parts(Backend):
    """Fills in the parts; records each call, fails where told."""

    name = "parts"

    def __init__(self, fail_connect: bool = False, fault_at_write: int | None = None) -> None:
        self.calls: list[str] = []
        self.fail_connect = fail_connect
        self.fault_at_write = fault_at_write
        self.writes = 0

    def _connect(self) -> None:
        self.calls.append("connect")
        if self.fail_connect:
            raise BackendError("parts: no such device")

    def _enable(self) -> Feedback:
        self.calls.append("enable")
        return Feedback(0.0, START)

    def _write(self, setpoint: Setpoint) -> None:
        self.calls.append("write")
        self.writes += 1
        if self.writes == self.fault_at_write:
            raise DriveFault(2, 0x8611, "following error")

    def _read(self, t_s: float) -> Feedback:
        self.calls.append(f"read {t_s:g}")
        return Feedback(t_s, START)

    def _disable(self, was: State) -> None:
        self.calls.append(f"disable from {was.value}")

    def _close(self) -> None:
        self.calls.append("close")


def test_the_lifecycle_in_order_and_close_twice() -> None:
    b = Parts()
    assert b.state is State.CLOSED
    b.connect()
    assert b.state is State.CONNECTED
    assert b.enable().stroke_m == START and b.state is State.ENABLED
    b.write(sp(0.02))
    assert b.read(0.02).t_s == 0.02
    b.disable()
    b.disable()  # nothing left to do: not called again
    assert b.state is State.DISABLED
    b.close()
    b.close()
    assert b.state is State.CLOSED
    assert b.calls == ["connect", "enable", "write", "read 0.02", "disable from enabled", "close"]


@pytest.mark.parametrize("stroke", [(0.05,) * 5, (0.05,) * 7, (0.05,) * 5 + (math.nan,),
                                    (0.05,) * 5 + (math.inf,)])
def test_a_setpoint_without_six_finite_strokes_never_reaches_the_backend(
        stroke: tuple[float, ...]) -> None:
    b = Parts()
    b.connect()
    b.enable()
    with pytest.raises(BackendError, match=r"^parts: a setpoint needs 6 finite strokes, got \("):
        b.write(sp(0.0, stroke))
    with pytest.raises(BackendError, match=r"^parts: setpoint time nan is not finite$"):
        b.write(sp(math.nan))
    assert "write" not in b.calls and b.state is State.ENABLED


def test_a_failed_connect_releases_what_it_opened() -> None:
    b = Parts(fail_connect=True)
    with pytest.raises(BackendError, match="no such device"):
        b.connect()
    assert b.state is State.CLOSED and b.calls == ["connect", "close"]
    b.close()
    assert b.calls == ["connect", "close"]


def test_a_drive_fault_leaves_it_faulted_and_disable_still_walks_down() -> None:
    b = Parts(fault_at_write=2)
    b.connect()
    b.enable()
    b.write(sp(0.0))
    with pytest.raises(DriveFault):
        b.write(sp(0.02))
    assert b.state is State.FAULTED
    with pytest.raises(BackendError, match=r"^parts: write in state faulted$"):
        b.write(sp(0.04))
    assert b.read(0.04).t_s == 0.04  # the legs can still be read
    b.disable()
    b.close()
    assert b.calls[-2:] == ["disable from faulted", "close"]


@pytest.fixture(params=sorted(REGISTRY))
def each_backend(request: pytest.FixtureRequest, config: Config,
                 platform: Platform) -> Iterator[Backend]:
    options: dict[str, object] = {} if request.param == "sim" else {"start_stroke_m": START}
    if request.param == "can":
        options.update(channel=f"seam-{uuid.uuid4().hex[:8]}", clock="sim")
    b = create_backend(request.param, config, platform, options)
    yield b
    b.close()


def test_every_backend_refuses_the_same_calls_in_the_same_words(each_backend: Backend) -> None:
    b, name = each_backend, each_backend.name
    for call, what in ((lambda: b.enable(), "enable"), (lambda: b.write(sp(0.0)), "write"),
                       (lambda: b.read(0.0), "read")):
        with pytest.raises(BackendError, match=f"^{name}: {what} in state closed$"):
            call()
    b.connect()
    with pytest.raises(BackendError, match=f"^{name}: connect in state connected$"):
        b.connect()
    with pytest.raises(BackendError, match=f"^{name}: write in state connected$"):
        b.write(sp(0.0))
    b.enable()
    with pytest.raises(BackendError, match=f"^{name}: enable in state enabled$"):
        b.enable()
    with pytest.raises(BackendError, match=f"^{name}: a setpoint needs 6 finite strokes"):
        b.write(sp(0.0, (0.05,) * 5 + (math.nan,)))
    b.write(sp(0.0))
    fb = b.read(0.0)
    assert len(fb.stroke_m) == 6 and all(math.isfinite(v) for v in fb.stroke_m)
    b.disable()
    assert b.state is State.DISABLED
    with pytest.raises(BackendError, match=f"^{name}: write in state disabled$"):
        b.write(sp(0.02))
    b.close()
    b.close()
    assert b.state is State.CLOSED


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_backend_takes_typed_options_and_refuses_an_unknown_one(
        name: str, config: Config, platform: Platform) -> None:
    with pytest.raises(InputError) as err:
        create_backend(name, config, platform, {"rate_hz": 50.0, "colour": "red"})
    assert str(err.value).startswith(f"{name}: unknown backend option 'colour'; allowed: ")
    assert "rate_hz" in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(InputError, match=rf"^{name} option rate_hz='fast': must be a number > 0$"):
        create_backend(name, config, platform, {"rate_hz": "fast"})
    b = create_backend(name, config, platform, {"rate_hz": 100.0, "clock": "sim"} if name == "can"
                       else {"rate_hz": 100.0})
    assert dataclasses.is_dataclass(b.options) and b.options.rate_hz == 100.0  # type: ignore[attr-defined]
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.options.rate_hz = 50.0  # type: ignore[attr-defined,misc]


@pytest.mark.parametrize("name", ["sim", "can"])
def test_a_backend_made_for_one_rate_refuses_a_run_at_another(
        name: str, config: Config, platform: Platform) -> None:
    options: dict[str, object] = {"rate_hz": 100.0}
    if name == "can":
        options.update(channel=f"seam-{uuid.uuid4().hex[:8]}", clock="sim")
    b = create_backend(name, config, platform, options)
    assert b.latency_s(0.01) >= 0.0
    with pytest.raises(BackendError, match=rf"^{name}: the run ticks at 50 Hz but this backend was "
                                           r"made for 100 Hz \(backend option rate_hz\)$"):
        b.latency_s(0.02)
