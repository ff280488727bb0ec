"""The cycle's tick marks, which the bench splits the master's tick by: in order, every
tick, the decode time counted where TPDOs came, and the answers' stamps after the SYNC
they answer; and what was taken out of the tick:
the receiver held off over the burst, the statusword decoded by a table."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable
from typing import Any

from hil.canmaster import objects as od
from hil.canmaster.backend import CanBackend
from hil.canmaster.cycle import TickMarks
from tests.can.conftest import hold

START = (0.05,) * 6


def _ordered(m: TickMarks) -> bool:
    return 0 < m.begin <= m.sending <= m.sent <= m.answered <= m.end


def test_marks_are_in_order_every_tick_in_lockstep(backend_factory: Callable[..., CanBackend]) -> None:
    b = backend_factory(start_stroke_m=START)
    b.connect()
    b.enable()
    assert b.cycle is not None
    seen = []
    for k in range(5):
        hold(b, START, 1, t0=k * b.period_s)
        m = b.cycle.marks
        seen.append((m.begin, m.end))
        assert _ordered(m)
        assert m.decode_ns > 0  # six TPDOs parsed in this tick
        sync_wall, stamps = b.cycle.answer_stamps()
        assert len(stamps) == 6 and all(s >= sync_wall for s in stamps)
    # Each tick writes its own marks: they move on, never backwards.
    assert all(b0[1] <= b1[0] for b0, b1 in itertools.pairwise(seen))


def test_marks_on_the_wall_clock(backend_factory: Callable[..., CanBackend]) -> None:
    b = backend_factory(start_stroke_m=START, clock="wall", rate_hz=50.0)
    b.connect()
    b.enable()
    assert b.cycle is not None
    for k in range(10):
        hold(b, START, 1, t0=k * b.period_s)
        m = b.cycle.marks
        assert _ordered(m)
        sync_wall, stamps = b.cycle.answer_stamps()
        # A busy host may leave an answer for the next tick; none stamped before its SYNC.
        assert len(stamps) <= 6 and all(s >= sync_wall for s in stamps)
        assert not stamps or m.decode_ns > 0


def test_the_burst_goes_out_with_the_receiver_held_off(
        backend_factory: Callable[..., CanBackend]) -> None:
    b = backend_factory(start_stroke_m=START, clock="wall", rate_hz=50.0)
    b.connect()
    b.enable()
    net = b.network
    assert net is not None
    gate: Any = net.rx_gate
    held: list[bool] = []
    send = net.send_frame

    def free_elsewhere() -> bool:
        # Another thread, as the receiver is: can it take the gate now?
        res: list[bool] = []

        def attempt() -> None:
            took = gate.acquire(blocking=False)
            if took:
                gate.release()
            res.append(took)
        t = threading.Thread(target=attempt)
        t.start()
        t.join()
        return res[0]

    def watched(frame: Any) -> None:
        if frame.cob_id == 0x080 or 0x201 <= frame.cob_id <= 0x27F:  # not the heartbeat thread's
            held.append(not free_elsewhere())
        send(frame)

    net.send_frame = watched  # type: ignore[method-assign]
    hold(b, START, 1)
    net.send_frame = send  # type: ignore[method-assign]
    assert held == [True] * 7  # six RPDOs and the SYNC, each with the gate held
    assert free_elsewhere()  # and free again once the SYNC is out


def test_the_statusword_table_agrees_with_the_patterns_for_every_word() -> None:
    # The table stands for the pattern scan over all 65536 statuswords, bits 7-15 included.
    assert all(od.decode_statusword(sw) is od._scan_statusword(sw) for sw in range(0x10000))
    assert od.decode_statusword(0x1237) is od.State402.OPERATION_ENABLED
    assert od.decode_statusword(0x0218) is od.State402.FAULT
