"""Walking the drives through the CiA 402 power states, one cycle at a time.

Each step is a full cycle (RPDOs, SYNC, TPDOs), so the controlword changes only at
SYNC and every drive is watched on every cycle. ``pace`` waits for the next cycle's
time (on the wall clock; in lockstep it returns at once). Nothing here opens a bus
or keeps state between calls: the backend passes the cycle in.
"""

from __future__ import annotations

from collections.abc import Callable

from hil.canmaster import objects as od
from hil.canmaster.bringup import enable_target
from hil.canmaster.cycle import Cycle
from hil.errors import BackendError

ENABLE_CYCLES = 40
DISABLE_CYCLES = 10
MAX_FAULT_RESETS = 3

Pace = Callable[[], None]


def _emcy_text(cycle: Cycle, node: int) -> str | None:
    emcy = cycle.last_emcy.get(node)
    if emcy is None:
        return None
    return f"0x{emcy.code:04X} {od.error_meaning(emcy.code, emcy.manufacturer)}"


def walk_to_enabled(cycle: Cycle, ids: list[int], targets: list[int], pace: Pace,
                    events: list[str], limits: tuple[int, int]) -> None:
    """Bring every drive to OPERATION ENABLED with its target at its actual position,
    which must be inside ``limits`` (counts; :func:`bringup.enable_target`).

    A drive in FAULT gets a fault reset (a rising edge of bit 7, so the controlword
    drops back first), at most MAX_FAULT_RESETS times; each first fault is recorded
    in ``events``. Raises BackendError naming the drives that did not get there.
    """
    targets = list(targets)
    cws = [od.CW_SHUTDOWN] * len(ids)
    resets = dict.fromkeys(ids, 0)
    for _ in range(ENABLE_CYCLES):
        got = cycle.exchange(cws, targets, check="enable")
        states = {n: od.decode_statusword(got[n].statusword) for n in ids}
        if all(s is od.State402.OPERATION_ENABLED for s in states.values()):
            return
        for i, n in enumerate(ids):
            s = states[n]
            targets[i] = enable_target(n, got[n].position_counts, *limits)  # = actual until enabled
            if s is od.State402.FAULT:
                if cws[i] == od.CW_FAULT_RESET:
                    cws[i] = od.CW_DISABLE_VOLTAGE
                    continue
                resets[n] += 1
                why = _emcy_text(cycle, n)
                if resets[n] == 1:
                    events.append(f"node {n} in FAULT at enable" + (f" ({why})" if why else "")
                                  + ": fault reset")
                if resets[n] > MAX_FAULT_RESETS:
                    raise BackendError(f"can: node {n} stays in FAULT after fault reset: "
                                       + (why or f"statusword 0x{got[n].statusword:04X}"))
            cws[i] = od.TOWARDS_ENABLED.get(s, od.CW_SHUTDOWN)
        pace()
    bad = ", ".join(f"node {n}: {od.decode_statusword(cycle.last[n].statusword).value}"
                    for n in ids
                    if od.decode_statusword(cycle.last[n].statusword) is not od.State402.OPERATION_ENABLED)
    raise BackendError(f"can: not OPERATION ENABLED after {ENABLE_CYCLES} cycles: {bad}")


def hold_enabled(cycle: Cycle, ids: list[int], cycles: int, pace: Pace,
                 limits: tuple[int, int]) -> list[int]:
    """Hold the positions just reached for ``cycles`` cycles, then check that every drive
    follows the command (statusword bit 12). Returns the held targets."""
    held = [enable_target(n, cycle.last[n].position_counts, *limits) for n in ids]
    got = cycle.last
    for _ in range(max(1, cycles)):
        pace()
        got = cycle.exchange([od.CW_ENABLE_OPERATION] * len(ids), held)
    lost = [n for n in ids if not got[n].statusword & od.SW_TARGET_FOLLOWED]
    if lost:
        raise BackendError("can: after enable, not following the command (statusword bit 12): "
                           + ", ".join(f"node {n} 0x{got[n].statusword:04X}" for n in lost))
    return held


def walk_to_disabled(cycle: Cycle, ids: list[int], targets: list[int], pace: Pace) -> None:
    """Disable voltage until every drive is SWITCH ON DISABLED (or in FAULT), for at most
    DISABLE_CYCLES cycles; the caller sends NMT stop after it either way."""
    off = (od.State402.SWITCH_ON_DISABLED, od.State402.FAULT)
    for _ in range(DISABLE_CYCLES):
        got = cycle.exchange([od.CW_DISABLE_VOLTAGE] * len(ids), targets, check="shutdown")
        if all(n in got and od.decode_statusword(got[n].statusword) in off for n in ids):
            return
        pace()
