"""Several virtual drives on one python-can bus, sharing one plant.

Two ways to run time: ``step(dt_s)`` for lockstep tests (the caller is the
clock), or ``start()`` for a thread that follows a wall clock. Never both.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence

import can

from firmware_proto.frames import FLAG_EXT, FLAG_RTR, Frame
from firmware_proto.plant import LeadScrewPlant, Plant
from firmware_proto.virtual_drive import ServoCalibration, VirtualDrive

# Drives talking to each other (loopback) could in principle answer each other
# forever; a delivery round is cut off well above any real exchange.
_MAX_ROUND = 256
# Wall clock: ticks later than this are kept with their time, so a late answer the
# master saw can be laid beside what held this thread (the host probe's stalls).
LATE_EVENT_S = 0.005
MAX_LATE_EVENTS = 1000
# Frames taken ahead of each tick on the wall clock, at most (a cycle brings 7 to 20).
MAX_FRAMES_PER_TICK = 64
# Wall clock: a frame's stamp further ahead of this thread's clock than this is from
# another clock (an adapter's own) and brings no catching up.
STAMP_SLACK_S = 0.001


def to_frame(msg: can.Message) -> Frame | None:
    if msg.is_error_frame:
        return None
    flags = (FLAG_EXT if msg.is_extended_id else 0) | (FLAG_RTR if msg.is_remote_frame else 0)
    return Frame(int(msg.arbitration_id), bytes(msg.data), flags)


def to_message(frame: Frame) -> can.Message:
    return can.Message(arbitration_id=frame.cob_id, data=frame.data, is_extended_id=False)


class DriveGroup:
    """Virtual drives ``nodes`` (default 1..6) on ``bus``; axis i = i-th node."""

    def __init__(self, bus: can.BusABC, nodes: Sequence[int] = (1, 2, 3, 4, 5, 6),
                 plant: Plant | None = None, servo: ServoCalibration | None = None,
                 loopback: bool = True) -> None:
        if len(set(nodes)) != len(nodes) or not nodes:
            raise ValueError(f"node ids must be distinct and non-empty: {list(nodes)}")
        self.bus = bus
        self.plant: Plant = plant if plant is not None else LeadScrewPlant(len(nodes))
        if self.plant.n_axes < len(nodes):
            raise ValueError(f"{len(nodes)} drives on a {self.plant.n_axes}-axis plant")
        self.drives = {n: VirtualDrive(n, self.plant, i, servo) for i, n in enumerate(nodes)}
        follows = getattr(self.plant, "servo_input", "pulse")
        if follows not in ("pulse", "demand"):
            raise ValueError(f"plant servo_input {follows!r}: must be pulse or demand")
        self._follows_demand = follows == "demand"
        self.loopback = loopback
        self.send_errors = 0
        self.frames_in = 0
        self.late_max_s = 0.0  # wall clock: the latest a drive tick ran after it was due
        # Wall clock: (when due, how late) of ticks over LATE_EVENT_S, in the clock's time;
        # and the longest a tick's work and a frame's delivery took.
        self.late_events: list[tuple[float, float]] = []
        self.deliver_max_s = 0.0
        # The longest tick's work, split: drives, plant, frames out (wall clock, s).
        self.slowest_advance: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._clock: Callable[[], float] = time.monotonic
        self._tick_s = 0.001
        self._advanced_to = 0.0  # wall clock: the clock time drives and plant have reached
        self.caught_up = 0  # wall clock: frames that found the plant behind and brought it up
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        # Boot-up messages of the freshly initialised cores.
        self._emit([(n, f) for n, d in self.drives.items() for f in d.core.pop_tx()])

    # -- frames -------------------------------------------------------------
    def _emit(self, out: Iterable[tuple[int, Frame]]) -> None:
        queue = deque(out)
        sent = 0
        while queue and sent < _MAX_ROUND:
            # All the frames the drives have ready go out before any is looped back to the
            # others, as six controllers' transmit buffers fill at once: the sixth TPDO of a
            # SYNC is not held behind 25 deliveries of the first five (which no drive uses).
            batch = [queue.popleft() for _ in range(min(len(queue), _MAX_ROUND - sent))]
            sent += len(batch)
            for _, frame in batch:
                try:
                    self.bus.send(to_message(frame))
                except can.CanError:
                    self.send_errors += 1
            if self.loopback:
                for sender, frame in batch:
                    for n, d in self.drives.items():
                        if n != sender:
                            queue.extend((n, f) for f in d.receive(frame))

    def deliver(self, frame: Frame) -> None:
        """A frame from the bus reaches every drive (as on a real wire)."""
        with self._lock:
            self.frames_in += 1
            self._emit([(n, f) for n, d in self.drives.items() for f in d.receive(frame)])

    def _drain(self, limit: int | None = None) -> None:
        """Deliver what is waiting on the bus (at most ``limit`` frames)."""
        n = 0
        while (limit is None or n < limit) and (msg := self.bus.recv(timeout=0)) is not None:
            self._take(msg)
            n += 1

    def _advance(self, dt_s: float) -> None:
        clock = self._clock
        with self._lock:
            t0 = clock()
            out = [(n, f) for n, d in self.drives.items() for f in d.advance(dt_s)]
            t1 = clock()
            self.plant.set_targets(self._targets())
            self.plant.step(dt_s)
            loads = self.plant.forces_n()
            for d in self.drives.values():
                d.sense_load(loads[d.axis])
            t2 = clock()
            self._emit(out)
            t3 = clock()
        if t3 - t0 > self.slowest_advance[0]:
            self.slowest_advance = (t3 - t0, t1 - t0, t2 - t1, t3 - t2)

    def _targets(self) -> list[float | None]:
        targets: list[float | None] = [None] * self.plant.n_axes
        for d in self.drives.values():
            targets[d.axis] = d.demand_target_m() if self._follows_demand else d.servo_target_m()
        return targets

    def loads_n(self) -> dict[int, float]:
        """Per node: the load its drive last read (N, + = compressive)."""
        return {n: d.load_n for n, d in self.drives.items()}

    def peak_loads_n(self) -> dict[int, float]:
        """Per node: the largest |load| its drive has read."""
        return {n: d.peak_load_n for n, d in self.drives.items()}

    def locked(self) -> threading.Lock:
        """Hold it to use the plant from another thread (a twin snapshot): on the wall
        clock the group's own thread steps drives and plant under this lock."""
        return self._lock

    # -- lockstep -------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Deliver what is waiting on the bus, then advance drives and plant by dt_s."""
        if self._thread is not None:
            raise RuntimeError("the group runs on its own clock; stop() it before step()")
        self._drain()
        self._advance(dt_s)
        self._drain()

    # -- wall clock -------------------------------------------------------------
    def start(self, tick_s: float = 0.001, clock: Callable[[], float] = time.monotonic) -> None:
        """Run in a thread: frames are answered as they arrive, time advances every tick."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._clock = clock
        self._tick_s = tick_s
        self._thread = threading.Thread(target=self._run, name="virtual-drives", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _take(self, msg: can.Message | None) -> None:
        if msg is not None and (frame := to_frame(msg)) is not None:
            if self._thread is not None:
                self._catch_up(msg)
            t0 = self._clock()
            self.deliver(frame)
            self.deliver_max_s = max(self.deliver_max_s, self._clock() - t0)

    def _catch_up(self, msg: can.Message) -> None:
        """Wall clock: a frame stamped over two ticks after the time drives and plant have
        reached (this thread was held: by the host, by the GIL) finds them brought up to
        its stamp first. A SYNC is then answered with the legs as they were when it came,
        not as they were before the hold: a real drive's control loop is never held."""
        now = self._clock()
        # python-can stamps frames on the epoch clock (virtual, udp_multicast, socketcan).
        stamp = msg.timestamp - (time.time() - now)
        if self._advanced_to + 2 * self._tick_s < stamp <= now + STAMP_SLACK_S:
            self.caught_up += 1
            self._advance_to(stamp)

    def _advance_to(self, t: float) -> None:
        """Wall clock: advance to clock time ``t`` in one step. Not in tick-long steps
        after a hold: the frame waiting behind them is a SYNC whose answer is due, and a
        plant slower than the tick would fall further behind."""
        if t > self._advanced_to:
            self._advance(t - self._advanced_to)
            self._advanced_to = t

    def _run(self) -> None:
        tick_s, clock = self._tick_s, self._clock
        self._advanced_to = clock()
        deadline = self._advanced_to + tick_s
        while not self._stop.is_set():
            wait = deadline - clock()
            if wait > 0:
                self._take(self.bus.recv(timeout=wait))
                continue
            # Frames first, as a drive's CAN interrupt takes them ahead of its control
            # loop: with a plant slower than the tick (a loaded host, the twin catching
            # up after a stall) ticks would otherwise follow ticks and a SYNC would wait
            # unanswered behind them. Bounded, so a flood cannot stop time.
            self._drain(MAX_FRAMES_PER_TICK)
            now = clock()
            late = now - deadline
            self.late_max_s = max(self.late_max_s, late)
            if late > LATE_EVENT_S and len(self.late_events) < MAX_LATE_EVENTS:
                self.late_events.append((deadline, late))
            self._advance_to(now)
            done = clock()
            deadline += tick_s
            if deadline < done:  # fell behind (slow host or plant): skip, do not burst
                deadline = done + tick_s

    def __enter__(self) -> DriveGroup:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def parse_nodes(spec: str) -> list[int]:
    """'1-6', '1,3,5', '2-4,6' -> node ids (each 1..127, no repeats)."""
    nodes: list[int] = []
    for part in spec.split(","):
        part = part.strip()
        if not part:
            raise ValueError(f"empty item in node list {spec!r}")
        lo_s, sep, hi_s = part.partition("-")
        try:
            lo = int(lo_s)
            hi = int(hi_s) if sep else lo
        except ValueError:
            raise ValueError(f"not a node range: {part!r}") from None
        if not 1 <= lo <= hi <= 127:
            raise ValueError(f"node ids must be 1..127 and ascending: {part!r}")
        nodes.extend(range(lo, hi + 1))
    if len(set(nodes)) != len(nodes):
        raise ValueError(f"node listed twice in {spec!r}")
    return nodes
