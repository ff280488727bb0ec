"""How the operator (or a test) asks a run to stop: set by signal handlers in the CLI."""

from __future__ import annotations

import signal
import types
from collections.abc import Iterator
from contextlib import contextmanager


class StopFlag:
    """The first request asks for a controlled return home; a second one, for an immediate disable."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.immediate = False

    def request(self, reason: str) -> None:
        if self.reason is None:
            self.reason = reason
        else:
            self.immediate = True

    @property
    def requested(self) -> bool:
        return self.reason is not None


@contextmanager
def stop_on_signals(flag: StopFlag) -> Iterator[StopFlag]:
    """Route SIGINT and SIGTERM to ``flag`` for the duration of a run."""

    def handler(signum: int, _frame: types.FrameType | None) -> None:
        flag.request(signal.Signals(signum).name)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, h in old.items():
            signal.signal(s, h)
