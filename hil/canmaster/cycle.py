"""The master's cycle: each tick six RPDOs, then one SYNC, then six TPDOs back.

canopen's own SYNC producer runs on a timer thread with no ordering against
the RPDOs (and ~1 ms of jitter), so the cycle sends both itself, as one burst
the heartbeat producer cannot split. Everything that can go wrong is watched
here: a TPDO late or missing, an EMCY, a statusword in fault or showing a
following error, a heartbeat lost or one that says the node left OPERATIONAL.
The first of these becomes a :class:`CycleFault` (node, code, meaning); the
caller quick-stops all drives before it reports it.

Two ways to receive, both the network's. Wall clock, bring-up and shutdown: canopen's
notifier thread calls the subscriptions and the cycle waits for the TPDOs with a timeout.
Wall clock, the run, and lockstep always: the cycle's own thread receives
(:meth:`receive_here`): it drains what came between ticks and takes the answers itself,
so no second thread is woken per frame or hands them over. In lockstep the network's
bus is a :class:`~hil.canmaster.lockstep.LockstepBus`: the cycle lets the drives' time
pass on it (``advance``) and then drains it, so a run is one thread and the same every
time.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from typing import Any

import canopen

from hil.canmaster import frames
from hil.canmaster import objects as od
from hil.canmaster.bus import MasterNetwork
from hil.canmaster.lockstep import LockstepBus
from hil.canmaster.watch import TpdoPolicy, TpdoWatch


class CycleFault(Exception):
    def __init__(self, node: int, code: int, meaning: str) -> None:
        super().__init__(f"node {node}: 0x{code:04X} {meaning}")
        self.node, self.code, self.meaning = node, code, meaning


CODE_PDO_TIMEOUT = 0x8250  # CiA 301 "RPDO timeout": the drive's TPDO is the master's RPDO
CODE_HEARTBEAT = 0x8130
CODE_COMMUNICATION = 0x8100
CODE_GENERIC = 0x1000
CODE_FOLLOWING = 0x8611
_WAIT_STEP_S = 0.001  # lockstep waits let time pass in steps of the drives' own tick
# A receive timestamp this close to time.time() is on this host's clock (virtual,
# udp_multicast and socketcan stamp in it); adapters with their own clocks are judged
# by when the frame was handed over instead.
_STAMP_ON_HOST_S = 1.0
_now_ns = time.perf_counter_ns
_DRAIN_LIMIT = 256  # frames taken at most after a wait: a flood must not hold the cycle


@dataclass
class TickMarks:
    """Where the last exchange's time went, as ``perf_counter_ns()`` marks: a handful of
    clock reads a tick, kept so ``stewart-hil bench`` can split the master's tick (send,
    wait, decode, the rest) without a hook in the cycle's path.

    ``decode_ns`` is the receiving thread's time in the TPDO callbacks of this tick
    (parse and hand-over). When, on the bus's own clock, the answers came is asked of
    :meth:`Cycle.answer_stamps` (a copy, made only on request).
    """

    begin: int = 0  # exchange entered
    sending: int = 0  # the checks before the burst done; RPDOs start
    sent: int = 0  # the SYNC is out
    answered: int = 0  # the wait for the TPDOs is over
    end: int = 0  # judged: exchange returns
    decode_ns: int = 0


@dataclass
class CycleStats:
    cycles: int = 0
    syncs: int = 0
    rpdos: int = 0
    tpdos: int = 0
    tpdo_duplicates: int = 0
    malformed: int = 0
    emcys: int = 0
    heartbeats_sent: int = 0
    wait_max_s: float = 0.0
    wait_sum_s: float = 0.0
    tpdo_missing: int = 0
    tpdo_late: int = 0
    wait_ran_out: int = 0
    faults: list[str] = field(default_factory=list)
    # EMCYs that reported a warning, not a fault, per node, and ticks with statusword bit 7.
    emcy_warnings: dict[int, int] = field(default_factory=dict)
    warning_ticks: dict[int, int] = field(default_factory=dict)
    notices: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        mean = self.wait_sum_s / self.cycles if self.cycles else 0.0
        return {
            "cycles": self.cycles, "syncs_sent": self.syncs, "rpdos_sent": self.rpdos,
            "tpdos_received": self.tpdos, "tpdo_duplicates": self.tpdo_duplicates,
            "tpdo_missing": self.tpdo_missing, "tpdo_late": self.tpdo_late,
            "tpdo_wait_ran_out_on_time": self.wait_ran_out, "malformed_frames": self.malformed,
            "emcys": self.emcys, "master_heartbeats_sent": self.heartbeats_sent,
            "tpdo_wait_max_ms": 1000.0 * self.wait_max_s, "tpdo_wait_mean_ms": 1000.0 * mean,
            "emcy_warnings": {str(n): c for n, c in sorted(self.emcy_warnings.items())},
            "statusword_warning_ticks": {str(n): c for n, c in sorted(self.warning_ticks.items())},
        }


class Cycle:
    """The PDO exchange with ``nodes`` and the watch over them."""

    def __init__(self, network: MasterNetwork, nodes: dict[int, canopen.RemoteNode], period_s: float,
                 *, master_id: int, heartbeat_period_s: float, heartbeat_timeout_s: float,
                 tpdo_timeout_s: float, clock: Callable[[], float] = time.monotonic,
                 policy: TpdoPolicy | None = None) -> None:
        policy = policy or TpdoPolicy()
        self.network = network
        self.nodes = nodes
        self.ids = list(nodes)
        self.period_s = period_s
        self.master_id = master_id
        self.heartbeat_period_s = heartbeat_period_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.tpdo_timeout_s = tpdo_timeout_s
        self._clock = clock
        # This thread receives (drains between ticks, takes the answers in the wait) instead
        # of canopen's notifier thread: always in lockstep; in a wall-clock run, once on.
        self.receiving_here = network.lockstep is not None
        self.drain_limit: int | None = None
        self.sim_t = 0.0
        self.stats = CycleStats()
        self.marks = TickMarks()
        self.burst_lock = threading.Lock()
        self._cond = threading.Condition()
        self._got: dict[int, frames.Tpdo1] = {}
        self._returned: set[int] = set()  # the nodes whose answer the last exchange returned
        self._late_prev: dict[int, frames.Tpdo1] = {}
        self._sync_wall = 0.0  # time.time() just before this cycle's SYNC went out
        self._sync_t = 0.0  # the cycle clock's time of this cycle's SYNC
        self.watch = TpdoWatch(policy, self.ids)
        # The nodes whose feedback is not fresh as of the last exchange (no answer to its SYNC).
        self.stale: set[int] = set()
        # Per node this cycle: the frame's receive timestamp and when it was handed over.
        self._stamps: dict[int, tuple[float, float]] = {}
        self.last: dict[int, frames.Tpdo1] = {}
        self.last_emcy: dict[int, frames.Emcy] = {}
        self.hb_state: dict[int, int] = {}
        self.hb_seen: dict[int, float] = {}
        self.bootups: dict[int, int] = dict.fromkeys(self.ids, 0)
        # Boot-ups and heartbeats from nodes not in the config: a hint when one is missing.
        self.strangers: set[int] = set()
        self.watch_heartbeat_state = False  # on once the nodes are OPERATIONAL
        # Off until the drives are enabled: an EMCY from before (a drive that was in fault
        # when we came) is history the enable's fault reset deals with.
        self.watch_emcy = False
        self._fault: CycleFault | None = None
        self._next_hb = 0.0
        self.last_targets: dict[int, int] = {}
        # The stroke in counts, set by the backend: a target made from a measured position
        # (to hold a drive where it is) is kept inside it, since a TPDO may claim anything.
        self.target_limits: dict[int, tuple[int, int]] = dict.fromkeys(self.ids, (-(2**31), 2**31 - 1))
        self._warning_on: dict[int, bool] = dict.fromkeys(self.ids, False)
        for other in range(1, 128):
            if other not in nodes and other != master_id:
                network.subscribe(od.COB_HEARTBEAT + other, self._on_stranger)
        for n, node in nodes.items():
            network.expect_length(od.COB_TPDO1 + n, od.PDO_BYTES)
            network.expect_length(od.COB_EMCY + n, 8)
            network.expect_length(od.COB_HEARTBEAT + n, 1)
            network.expect_length(od.COB_SDO_TX + n, 8)
            network.subscribe(od.COB_TPDO1 + n, self._on_tpdo)
            node.emcy.add_callback(self._emcy_callback(n))
            node.nmt.add_heartbeat_callback(self._heartbeat_callback(n))

    # -- time -----------------------------------------------------------------------------
    @property
    def lockstep_bus(self) -> LockstepBus | None:
        return self.network.lockstep

    @property
    def lockstep(self) -> bool:
        return self.network.lockstep is not None

    def receive_here(self, on: bool, drain_limit: int | None = None) -> None:
        """Wall clock: this thread receives (the notifier stopped by the caller), or not."""
        self.receiving_here, self.drain_limit = on, drain_limit

    def now(self) -> float:
        return self.sim_t if self.lockstep else self._clock()

    # -- receiving ------------------------------------------------------------------------
    def _on_tpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        t_in = _now_ns()
        node = can_id - od.COB_TPDO1
        sample = frames.parse_tpdo1(bytes(data))  # length checked before dispatch
        with self._cond:
            if abs(timestamp - time.time()) < _STAMP_ON_HOST_S and timestamp < self._sync_wall:
                # Stamped before this cycle's SYNC went out: the answer to the one before,
                # handed over late. Data of that SYNC, never this one's.
                self._late_prev[node] = sample
                self.marks.decode_ns += _now_ns() - t_in
                return
            if node in self._got:
                # Two in one cycle: a drive held by its host answers the SYNC before and this
                # one back to back. Answers come in order: the later is this SYNC's.
                self.stats.tpdo_duplicates += 1
            self._got[node] = sample
            self._stamps[node] = (timestamp, time.perf_counter())
            self.stats.tpdos += 1
            if len(self._got) == len(self.ids):
                self._cond.notify_all()
            self.marks.decode_ns += _now_ns() - t_in

    def _on_stranger(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.strangers.add(can_id - od.COB_HEARTBEAT)

    def _emcy_callback(self, node: int) -> Callable[[Any], None]:
        def on_emcy(entry: Any) -> None:
            code = int(entry.code)
            emcy = frames.Emcy(code, int(entry.register), bytes(entry.data))
            with self._cond:
                self.stats.emcys += 1
                if code & 0xFF00 == 0:
                    return  # error reset / no error
                self.last_emcy[node] = emcy
                if not od.emcy_is_fault(code, emcy.error_register):
                    # A warning (CAN error passive, say): counted and shown, the run goes on;
                    # if the drive did stop, its statusword says FAULT at the next TPDO.
                    st = self.stats
                    st.emcy_warnings[node] = st.emcy_warnings.get(node, 0) + 1
                    if st.emcy_warnings[node] <= 3:
                        st.notices.append(f"node {node}: EMCY warning 0x{code:04X} "
                                          f"{od.error_meaning(code, emcy.manufacturer)} (error register "
                                          f"0x{emcy.error_register:02X}): counted, not a fault")
                    return
                if not self.watch_emcy:
                    return
                self._set_fault(CycleFault(node, code, "EMCY: " + od.error_meaning(code, emcy.manufacturer)))
        return on_emcy

    def _heartbeat_callback(self, node: int) -> Callable[[int], None]:
        def on_heartbeat(state: int) -> None:
            with self._cond:
                self.hb_seen[node] = self.now()
                self.hb_state[node] = state
                if state == od.HB_BOOTUP:
                    self.bootups[node] += 1
                if self.watch_heartbeat_state and state != od.HB_OPERATIONAL:
                    name = od.NMT_STATE_NAMES.get(state, f"state 0x{state:02X}")
                    self._set_fault(CycleFault(node, CODE_COMMUNICATION,
                                               f"heartbeat reports {name}: the node left OPERATIONAL"))
                self._cond.notify_all()
        return on_heartbeat

    def _set_fault(self, fault: CycleFault) -> None:
        if self._fault is None:
            self._fault = fault
            self.stats.faults.append(str(fault))
        self._cond.notify_all()

    @property
    def fault(self) -> CycleFault | None:
        return self._fault

    def raise_fault(self, fault: CycleFault) -> None:
        with self._cond:
            self._set_fault(fault)
        raise fault

    def wait_for(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until ``pred()`` holds: on the wall clock for a callback to make it so; in
        lockstep by letting the drives' time pass in 1 ms steps (up to ``timeout_s``)."""
        if not self.lockstep and self.receiving_here:
            end = time.perf_counter() + timeout_s
            while not pred():
                left = end - time.perf_counter()
                if left <= 0:
                    return False
                self.network.receive_one(left)
            return True
        if not self.lockstep:
            with self._cond:
                return self._cond.wait_for(pred, timeout_s)
        end = self.sim_t + timeout_s
        while not pred():
            if self.sim_t >= end - 1e-12:
                return False
            self._tick_lockstep(min(_WAIT_STEP_S, end - self.sim_t))
        return True

    # -- sending ----------------------------------------------------------------------------
    def master_heartbeat(self) -> None:
        with self.burst_lock:
            self.network.send_frame(frames.heartbeat(self.master_id, od.HB_OPERATIONAL))
            self.stats.heartbeats_sent += 1

    def _send_burst(self, cws: Sequence[int], targets: Sequence[int]) -> None:
        with self.burst_lock, self.network.rx_gate:
            for n, cw, tgt in zip(self.ids, cws, targets, strict=True):
                self.network.send_frame(frames.rpdo1(n, cw, tgt))
                self.last_targets[n] = tgt
            with self._cond:
                self._sync_wall = time.time()
                self._sync_t = self.now()
            self.network.send_frame(frames.sync())
        self.stats.rpdos += len(self.ids)
        self.stats.syncs += 1

    def _tick_lockstep(self, dt_s: float) -> None:
        assert self.lockstep_bus is not None
        if self.sim_t + 1e-12 >= self._next_hb:
            self.master_heartbeat()
            self._next_hb = self.sim_t + self.heartbeat_period_s
        self.lockstep_bus.advance(dt_s)
        self.sim_t += dt_s
        self.network.pump()

    def _advance_lockstep(self) -> None:
        self._tick_lockstep(self.period_s)

    # -- the exchange -------------------------------------------------------------------------
    def check_heartbeats(self) -> None:
        now = self.now()
        for n in self.ids:
            seen = self.hb_seen.get(n)
            if seen is not None and now - seen > self.heartbeat_timeout_s:
                self.raise_fault(CycleFault(
                    n, CODE_HEARTBEAT, f"heartbeat lost: none for {1000 * (now - seen):.0f} ms "
                    f"(timeout {1000 * self.heartbeat_timeout_s:.0f} ms)"))

    def exchange(self, cws: Sequence[int], targets: Sequence[int], *, check: str = "run",
                 timeout_s: float | None = None) -> dict[int, frames.Tpdo1]:
        """One tick: RPDOs + SYNC out, the TPDOs that answer it back (a dict by node).

        A node that does not answer within the wait is stale for this tick (in
        ``stale``; ``last`` keeps its newest sample) and the cycle goes on, until
        the watch (:mod:`hil.canmaster.watch`) says stop: then a CycleFault. A node
        that has not answered yet at all is judged the same way. ``check``: "run" (during motion:
        anything but OPERATION ENABLED, and a following-error bit, is a fault),
        "enable" (a drive in FAULT is reported in its statusword, not raised),
        "shutdown" (nothing raises; whatever came back).
        """
        marks = self.marks
        marks.begin = _now_ns()
        lenient = check == "shutdown"
        if self._fault is not None and not lenient:
            raise self._fault
        if not lenient:
            self.check_heartbeats()
        if self.receiving_here:
            self.network.pump(self.drain_limit)  # what came since the last tick: no SYNC of this one
        with self._cond:
            # Answers to the last SYNC that came after the wait but before this SYNC: data.
            late = {n: v for n, v in self._got.items() if n not in self._returned}
            prev_t = self._sync_t
            self._got = {}
            self._stamps = {}
            self._late_prev = {}
            self._sync_wall = math.inf  # until this SYNC goes out, anything is the last one's
            marks.decode_ns = 0
        self._take_late(late, prev_t)
        t0 = time.perf_counter()
        marks.sending = _now_ns()
        self._send_burst(cws, targets)
        marks.sent = _now_ns()
        sent = time.time()
        wait = self.tpdo_timeout_s if timeout_s is None else timeout_s
        stamped_late: list[int] = []
        if self.lockstep:
            self._advance_lockstep()
            got = dict(self._got)
        elif self.receiving_here:
            got, stamped_late = self._receive_tpdos(self.network.receive_one, t0, sent, wait, lenient)
        else:
            got, stamped_late = self._await_tpdos(t0, sent, wait, lenient)
        marks.answered = _now_ns()
        dt = time.perf_counter() - t0
        st = self.stats
        st.cycles += 1
        st.wait_sum_s += dt
        st.wait_max_s = max(st.wait_max_s, dt)
        st.tpdo_late += len(stamped_late)  # stamped past the wait, handed over in it: data
        with self._cond:
            self._returned = set(got)
            prev_late = dict(self._late_prev)
            self._late_prev = {}
            sync_t = self._sync_t
        self.last.update(got)
        self._take_late(prev_late, prev_t, got)
        missing = [n for n in self.ids if n not in got]
        self.stale = set(missing)
        if lenient:
            marks.end = _now_ns()
            return got
        if self._fault is not None:
            raise self._fault
        # The last SYNC's answers have had their chance (stamped before this SYNC went out):
        # what it still lacks is a miss, judged now; this SYNC's lack waits for the next.
        self.watch.confirm()
        self._judge()
        for n in self.ids:
            if n in got:
                self.watch.answered(n, sync_t)
            else:
                self.watch.missed(n)
        st.tpdo_missing += len(missing)
        # A node yet to answer at all is judged as one that stopped answering: a stale tick
        # is no stop (a host hiccup at the first SYNC is no fault of the drive's), three in a
        # row are. Callers that need a first reading wait for it (power.walk_to_enabled).
        # The age of the newest reading is judged now; a miss at the next SYNC (_judge).
        age = self.watch.too_old(sync_t)
        if age is not None:
            self._stop_for(*age)
        for n in got:
            self._check_status(n, got[n].statusword, check)
        marks.end = _now_ns()
        return got

    def answer_stamps(self) -> tuple[float, list[float]]:
        """The last SYNC's send time (``time.time()`` just before it) and the receive stamps
        of the answers to it that came in the wait: for the bench's split of the wait into
        the drives' answer and the master's hand-over."""
        with self._cond:
            return self._sync_wall, [stamp for stamp, _ in self._stamps.values()]

    def _judge(self) -> None:
        verdict = self.watch.verdict()
        if verdict is not None:
            self._stop_for(*verdict)

    def _stop_for(self, node: int, why: str) -> None:
        recv = self.network.receive_error
        silent = sorted(self.stale)
        self.raise_fault(CycleFault(
            node, CODE_PDO_TIMEOUT,
            f"{why}, at SYNC {self.stats.syncs}"
            + (f" (node(s) {', '.join(map(str, silent))} silent or frames lost)" if silent else "")
            + (f"; receiving stopped: {recv}" if recv else "")))

    def _take_late(self, late: dict[int, frames.Tpdo1], sync_t: float,
                   fresh: Collection[int] = ()) -> None:
        """Answers to the SYNC before this one, come too late for its tick: they count as
        answers (a late TPDO is no miss) and update ``last`` where nothing newer came."""
        for n, sample in late.items():
            took = self.watch.late(n, sync_t)
            if took:
                self.stats.tpdo_late += 1
                self.stats.tpdo_missing -= 1  # it came: late, not missing
                self.stale.discard(n)
            if (took or n not in self.last) and n not in fresh:
                self.last[n] = sample

    def _await_tpdos(self, t0: float, sent: float, wait: float,
                     lenient: bool) -> tuple[dict[int, frames.Tpdo1], list[int]]:
        """Wall clock: the TPDOs of this SYNC, and the nodes whose TPDO came too late.

        A TPDO is late by its receive timestamp, not by when this thread got to see
        it: a master descheduled past the deadline must not blame drives that
        answered in time (it shows as its own lateness). Frames still not handed
        over after a short grace are missing."""
        n = len(self.ids)

        def done() -> bool:
            return len(self._got) == n or (self._fault is not None and not lenient)

        with self._cond:
            ran_out = not self._cond.wait_for(done, wait) and not lenient
            if ran_out:
                # The rest of the period for the receiving thread to hand over frames
                # already on the bus: after this process was descheduled, the waiting
                # thread may wake before the receiver does.
                self._cond.wait_for(done, max(0.0, self.period_s - wait))
            got = dict(self._got)
            stamps = dict(self._stamps)
        if not ran_out:
            return got, []
        return got, self._stamped_late(got, stamps, t0, sent, wait)

    def _receive_tpdos(self, receive: Callable[[float], bool], t0: float, sent: float, wait: float,
                       lenient: bool) -> tuple[dict[int, frames.Tpdo1], list[int]]:
        """Wall clock, this thread receiving: as :meth:`_await_tpdos`, with no thread to
        hand over. Each frame is dispatched here as it comes (echoes of the burst, then
        the answers). When the wait runs out, the rest of the period as there (answers
        that come in it are data, judged late by their stamps)."""
        n = len(self.ids)

        def done() -> bool:
            with self._cond:
                return len(self._got) == n or (self._fault is not None and not lenient)

        def receive_until(end: float) -> None:
            while not done():
                left = end - time.perf_counter()
                if left <= 0:
                    return
                receive(left)

        start = time.perf_counter()
        receive_until(start + wait)
        ran_out = not done() and not lenient
        if ran_out:
            receive_until(start + max(wait, self.period_s))
            # What is on the bus already, however late this thread is (held by the host past
            # both ends): answers stamped in the wait are on time, not late.
            for _ in range(_DRAIN_LIMIT):
                if done() or not receive(0.0):
                    break
        with self._cond:
            got = dict(self._got)
            stamps = dict(self._stamps)
        if not ran_out:
            return got, []
        return got, self._stamped_late(got, stamps, t0, sent, wait)

    def _stamped_late(self, got: dict[int, frames.Tpdo1], stamps: dict[int, tuple[float, float]],
                      t0: float, sent: float, wait: float) -> list[int]:
        """After a wait that ran out: the nodes whose answer came after it, by stamp."""
        n = len(self.ids)
        now = time.time()
        late = []
        for node, (stamp, handed_s) in stamps.items():
            if abs(stamp - now) < _STAMP_ON_HOST_S:
                if stamp - sent > wait:
                    late.append(node)
            elif handed_s - t0 > wait:
                late.append(node)
        if len(got) == n and not late:
            self.stats.wait_ran_out += 1
        return late

    def _check_status(self, n: int, sw: int, check: str) -> None:
        state = od.decode_statusword(sw)
        warning = bool(sw & od.SW_WARNING)
        if warning:
            self.stats.warning_ticks[n] = self.stats.warning_ticks.get(n, 0) + 1
            if not self._warning_on[n]:
                emcy = self.last_emcy.get(n)
                why = "" if emcy is None else f" (last EMCY 0x{emcy.code:04X} {od.error_meaning(emcy.code)})"
                self.stats.notices.append(f"node {n}: statusword warning bit 7 set at SYNC "
                                          f"{self.stats.syncs}{why}")
        self._warning_on[n] = warning
        if check != "run":
            return
        if state in (od.State402.FAULT, od.State402.FAULT_REACTION_ACTIVE):
            emcy = self.last_emcy.get(n)
            if emcy is not None:
                self.raise_fault(CycleFault(n, emcy.code, "EMCY: " + od.error_meaning(emcy.code,
                                                                                      emcy.manufacturer)))
            if sw & od.SW_FOLLOWING_ERROR:
                self.raise_fault(CycleFault(n, CODE_FOLLOWING, f"{od.error_meaning(CODE_FOLLOWING)} "
                                            f"(statusword 0x{sw:04X}: {state.value}, bit 13; no EMCY "
                                            "received)"))
            self.raise_fault(CycleFault(n, CODE_GENERIC,
                                        f"statusword 0x{sw:04X} shows {state.value}, no EMCY received"))
        if sw & od.SW_FOLLOWING_ERROR:
            self.raise_fault(CycleFault(n, CODE_FOLLOWING, f"{od.error_meaning(CODE_FOLLOWING)} "
                                        f"(statusword 0x{sw:04X} bit 13)"))
        if state is not od.State402.OPERATION_ENABLED:
            self.raise_fault(CycleFault(n, CODE_GENERIC,
                                        f"statusword 0x{sw:04X}: {state.value} during motion"))

    def hold_targets(self) -> list[int]:
        """Every drive's last measured position as its target, inside ``target_limits``."""
        out = []
        for n in self.ids:
            lo, hi = self.target_limits[n]
            pos = self.last[n].position_counts if n in self.last else self.last_targets.get(n, lo)
            out.append(min(max(pos, lo), hi))
        return out

    def quick_stop(self) -> None:
        """Quick stop to every drive (RPDO, then the SYNC that applies it); no wait for answers."""
        self._send_burst([od.CW_QUICK_STOP] * len(self.ids), self.hold_targets())
        if self.lockstep:
            self._advance_lockstep()

    def statuses(self) -> tuple[str, ...]:
        return tuple(od.decode_statusword(self.last[n].statusword).value if n in self.last else "unknown"
                     for n in self.ids)

    def restart_heartbeat_clock(self) -> None:
        """On a change of time base (lockstep <-> wall): ages count from now."""
        with self._cond:
            now = self.now()
            for n in self.hb_seen:
                self.hb_seen[n] = now
            self._next_hb = self.sim_t
