"""Walking the drives through the CiA 402 power states, one cycle at a time.

Each step is a full cycle (RPDOs, SYNC, TPDOs), so the controlword changes only at
SYNC and every drive is watched on every cycle. ``pace`` waits for the next cycle's
time (on the wall clock; in lockstep it returns at once). Every wait is in seconds
of the cycle's clock, not in cycles: a drive releasing its brake or finding its
commutation takes as long as it takes whatever the tick rate (ros2_canopen allows
5 s per state change; ``[can] state_timeout_s``). Nothing here opens a bus or
keeps state between calls: the backend passes the cycle in, with ``fit`` (a
reported position to the target to hold it at, refusing one outside the stroke).
"""

from __future__ import annotations

from collections.abc import Callable, Collection

from hil.canmaster import objects as od
from hil.canmaster.cycle import Cycle
from hil.errors import BackendError

DISABLE_CYCLES = 10
DISABLE_TIMEOUT_S = 0.5  # the brake engaging; NMT stop follows either way
MAX_FAULT_RESETS = 3
# A drive whose homing-attained bit was already set before the start edge (homed before,
# a method that homes where it stands) is taken as homed after this many cycles.
_ALREADY_HOMED_CYCLES = 3

Pace = Callable[[], None]
Fit = Callable[[int, int], int]  # (node, reported counts) -> target counts


def _emcy_text(cycle: Cycle, node: int) -> str | None:
    emcy = cycle.last_emcy.get(node)
    if emcy is None:
        return None
    return f"0x{emcy.code:04X} {od.error_meaning(emcy.code, emcy.manufacturer)}"


def walk_to_enabled(cycle: Cycle, ids: list[int], targets: list[int], pace: Pace,
                    events: list[str], fit: Fit, timeout_s: float,
                    unreferenced: Collection[int] = ()) -> None:
    """Bring every drive to OPERATION ENABLED with its target at its actual position
    (``fit``; a drive in ``unreferenced`` is homing first, its target is not used).

    A drive in FAULT gets a fault reset (a rising edge of bit 7, so the controlword
    drops back first), at most MAX_FAULT_RESETS times; each first fault is recorded
    in ``events``. A drive in QUICK STOP ACTIVE gets disable voltage (transition 12).
    Raises BackendError naming the drives that did not change state within
    ``timeout_s``.
    """
    targets = list(targets)
    cws = [od.CW_SHUTDOWN] * len(ids)
    resets = dict.fromkeys(ids, 0)
    seen: dict[int, od.State402] = {}
    since = dict.fromkeys(ids, cycle.now())
    while True:
        cycle.exchange(cws, targets, check="enable")
        got = cycle.last  # a node that missed this SYNC: its newest answer
        if any(n not in got for n in ids):
            # No answer yet from some drive (the host held at the first SYNC): nothing to
            # walk from. The cycle's watch stops it if it stays silent (tpdo_miss_cycles).
            pace()
            continue
        states = {n: od.decode_statusword(got[n].statusword) for n in ids}
        if all(s is od.State402.OPERATION_ENABLED for s in states.values()):
            return
        now = cycle.now()
        for i, n in enumerate(ids):
            s = states[n]
            if seen.get(n) is not s:
                seen[n], since[n] = s, now
            actual = got[n].position_counts
            targets[i] = actual if n in unreferenced else fit(n, actual)  # = actual until enabled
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
        stuck = [n for n in ids if states[n] is not od.State402.OPERATION_ENABLED
                 and now - since[n] > timeout_s]
        if stuck:
            bad = ", ".join(f"node {n}: {states[n].value}" for n in stuck)
            raise BackendError(f"can: not OPERATION ENABLED: no state change within {timeout_s:g} s "
                               f"([can] state_timeout_s): {bad}")
        pace()


def home(cycle: Cycle, ids: list[int], homing: dict[int, float], held: list[int], pace: Pace) -> None:
    """CiA 402 homing (mode 6, already set) of the drives in ``homing`` (node -> time-out,
    s), all at once, the others held at ``held``. Each must show homing attained and
    target reached (statusword bits 12 and 10) in time, without homing error (bit 13)
    and without leaving OPERATION ENABLED; else BackendError naming the leg's node."""
    cws = [od.CW_ENABLE_OPERATION] * len(ids)
    targets = list(held)
    cycle.exchange(cws, targets, check="enable")  # bit 4 low first: the start is an edge
    got = cycle.last
    before = {n: bool(got[n].statusword & od.SW_HOMING_ATTAINED) for n in homing}
    cleared = {n: not before[n] for n in homing}
    for i, n in enumerate(ids):
        if n in homing:
            cws[i] = od.CW_HOMING_START
    start = cycle.now()
    done: set[int] = set()
    cycles = 0
    while len(done) < len(homing):
        pace()
        cycle.exchange(cws, targets, check="enable")
        got = cycle.last
        cycles += 1
        now = cycle.now()
        for i, n in enumerate(ids):
            sw = got[n].statusword
            state = od.decode_statusword(sw)
            if state is not od.State402.OPERATION_ENABLED:
                why = _emcy_text(cycle, n)
                raise BackendError(f"can: node {n}: {state.value} while "
                                   + ("homing" if n in homing else "other drives homed")
                                   + (f" ({why})" if why else f" (statusword 0x{sw:04X})"))
            if n not in homing or n in done:
                continue
            if sw & od.SW_HOMING_ERROR:
                raise BackendError(f"can: node {n}: homing error (statusword 0x{sw:04X} bit 13): "
                                   "check homing_method and the homing speeds of its [[can.drive]]")
            attained = bool(sw & od.SW_HOMING_ATTAINED) and bool(sw & od.SW_TARGET_REACHED)
            if not attained:
                cleared[n] = True
            elif cleared[n] or cycles >= _ALREADY_HOMED_CYCLES:
                done.add(n)
                cws[i] = od.CW_ENABLE_OPERATION
                continue
            if now - start > homing[n]:
                raise BackendError(f"can: node {n}: not homed within {homing[n]:g} s (homing_timeout_s "
                                   f"of its [[can.drive]]): statusword 0x{sw:04X}; not enabled for motion")
    pace()
    cycle.exchange([od.CW_ENABLE_OPERATION] * len(ids), targets, check="enable")


def hold_enabled(cycle: Cycle, ids: list[int], cycles: int, pace: Pace, fit: Fit) -> list[int]:
    """Hold the positions just reached for ``cycles`` cycles, then check that every drive
    follows the command (statusword bit 12). Returns the held targets."""
    held = [fit(n, cycle.last[n].position_counts) for n in ids]
    got = cycle.last
    for _ in range(max(1, cycles)):
        pace()
        cycle.exchange([od.CW_ENABLE_OPERATION] * len(ids), held)
        got = cycle.last
    lost = [n for n in ids if not got[n].statusword & od.SW_TARGET_FOLLOWED]
    if lost:
        raise BackendError("can: after enable, not following the command (statusword bit 12): "
                           + ", ".join(f"node {n} 0x{got[n].statusword:04X}" for n in lost))
    return held


def walk_to_disabled(cycle: Cycle, ids: list[int], targets: list[int], pace: Pace,
                     timeout_s: float = DISABLE_TIMEOUT_S) -> None:
    """Disable voltage until every drive is SWITCH ON DISABLED (or in FAULT), for at least
    DISABLE_CYCLES cycles and ``timeout_s``; the caller sends NMT stop after it either way."""
    off = (od.State402.SWITCH_ON_DISABLED, od.State402.FAULT)
    end = cycle.now() + timeout_s
    for k in range(10**9):
        got = cycle.exchange([od.CW_DISABLE_VOLTAGE] * len(ids), targets, check="shutdown")
        if all(n in got and od.decode_statusword(got[n].statusword) in off for n in ids):
            return
        if k + 1 >= DISABLE_CYCLES and cycle.now() >= end:
            return
        pace()
