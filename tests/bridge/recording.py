"""A mirror backend that records what the run loop did with it (shared by the bridge tests)."""

from __future__ import annotations

from hil.backends import create_backend
from hil.backends.base import Backend, Feedback, Setpoint, State
from hil.config import Config
from hil.errors import DriveFault
from hil.geometry import Platform


class Recorder(Backend):
    """The mirror, recording every setpoint sent and the order of the seam's calls (a run of
    writes counts once), optionally failing at a given write with a drive fault."""

    name = "mirror"

    def __init__(self, config: Config, platform: Platform, fail_at: int | None = None) -> None:
        self.inner = create_backend("mirror", config, platform)
        self.sent: list[Setpoint] = []
        self.fail_at = fail_at
        self.calls: list[str] = []

    def _connect(self) -> None:
        self.calls.append("connect")
        self.inner.connect()

    def _enable(self) -> Feedback:
        self.calls.append("enable")
        return self.inner.enable()

    def _write(self, setpoint: Setpoint) -> None:
        if self.fail_at is not None and len(self.sent) == self.fail_at:
            raise DriveFault(3, 0x8611, "following error")
        if self.calls[-1] != "write":
            self.calls.append("write")
        self.sent.append(setpoint)
        self.inner.write(setpoint)

    def _read(self, t_s: float) -> Feedback:
        return self.inner.read(t_s)

    def _disable(self, was: State) -> None:
        self.calls.append("disable")
        self.inner.disable()

    def _close(self) -> None:
        self.calls.append("close")
        self.inner.close()
