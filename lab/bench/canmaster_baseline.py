"""What the CAN bench's baseline undoes, for a before/after in the same bench run.

:data:`BASELINE` says what; :func:`baseline_drives` and :func:`baseline_master` put the
drives' and the master's old ways back, with the drives in the bench's process
(:mod:`lab.bench.canmaster`) or in their own (:mod:`lab.bench.canmaster_external`,
which also lets the drives hear their own frames again).
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

import can

BASELINE = ("the run's answers received by canopen's notifier thread, not by the cycle's own "
            "(CanBackend._receive_in_cycle)",
            "the master's receiver not held off over the RPDO + SYNC burst (hil.canmaster.bus rx_gate)",
            "the drives' process hearing its own frames back from udp_multicast (hil.canmaster.echo)",
            "each drive's frame looped back to the others before the next goes out (DriveGroup._emit)")


def _emit_before(self: Any, out: Iterable[tuple[int, Any]]) -> None:
    """``firmware_proto.group.DriveGroup._emit`` as it was before it sent a batch first: the
    baseline's, kept here only to be measured against."""
    # lazy: drive-core, only where drives run (the external master imports this module too)
    from firmware_proto.group import _MAX_ROUND, to_message

    queue = deque(out)
    rounds = 0
    while queue and rounds < _MAX_ROUND:
        rounds += 1
        sender, frame = queue.popleft()
        try:
            self.bus.send(to_message(frame))
        except can.CanError:
            self.send_errors += 1
        if self.loopback:
            for n, d in self.drives.items():
                if n != sender:
                    queue.extend((n, f) for f in d.receive(frame))


@contextlib.contextmanager
def baseline_drives() -> Iterator[None]:
    """The drive group with the baseline's ``_emit`` while inside (this process only)."""
    from firmware_proto.group import DriveGroup  # lazy: drive-core, as in _emit_before

    now = DriveGroup._emit
    DriveGroup._emit = _emit_before  # type: ignore[method-assign]
    try:
        yield
    finally:
        DriveGroup._emit = now  # type: ignore[method-assign]


def baseline_master(b: Any) -> None:
    """The baseline's master (enabled): canopen's notifier receives during the run, and
    hands frames over during the burst too."""
    assert b.network is not None
    b._receive_in_cycle(False)
    b.network.rx_gate = contextlib.nullcontext()
