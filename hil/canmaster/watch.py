"""The master's watch over each drive's TPDOs: when a missing answer is a stop.

A drive that misses one SYNC's answer (a host hiccup, a frame lost) has no
fresh feedback for that tick, and the cycle goes on; no industrial master stops
on one missed PDO. All six stop when one node

- misses ``miss_cycles`` SYNCs in a row (3 = 60 ms at 50 Hz), or
- trips its leaky counter: +``miss_weight`` per miss, -1 per answer, a stop at
  ``leak_limit`` (as EtherCAT drives count sync errors: with 3 and 10, a quarter
  of the answers may go missing for ever, a third may not), or
- has newest feedback older than ``max_age_s`` at a SYNC.

An answer that comes after the master stopped waiting but before the next SYNC
is valid data (counted as late): a miss is a SYNC still unanswered when the next
one goes out. So the stop for a silent node comes at the SYNC after its
``miss_cycles``-th unanswered one, ``miss_cycles`` periods after the first.
Pure: the cycle passes the times in.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class TpdoPolicy:
    miss_cycles: int = 3
    miss_weight: int = 3
    leak_limit: int = 10
    max_age_s: float = 0.1


@dataclass
class _Node:
    streak: int = 0
    leak: int = 0
    fresh_at: float | None = None  # the SYNC time of the newest sample (fresh or late)
    misses: int = 0
    late: int = 0
    longest_streak: int = 0
    missed_last: bool = False


@dataclass
class TpdoWatch:
    policy: TpdoPolicy
    ids: list[int]
    nodes: dict[int, _Node] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.nodes = {n: _Node() for n in self.ids}

    def answered(self, n: int, sync_t: float) -> None:
        w = self.nodes[n]
        w.streak, w.leak, w.missed_last = 0, max(0, w.leak - 1), False
        w.fresh_at = sync_t if w.fresh_at is None else max(w.fresh_at, sync_t)

    def missed(self, n: int) -> None:
        """No answer within the wait: pending until the next SYNC (see :meth:`confirm`)."""
        self.nodes[n].missed_last = True

    def late(self, n: int, sync_t: float) -> bool:
        """The answer to the last SYNC, after the wait but before the next: an answer, no miss.
        False if that SYNC was not waiting for one (nothing to undo)."""
        w = self.nodes[n]
        if not w.missed_last:
            return False
        w.late += 1
        self.answered(n, sync_t)
        return True

    def confirm(self) -> None:
        """At the next SYNC: what is still unanswered is a miss."""
        for w in self.nodes.values():
            if w.missed_last:
                w.missed_last = False
                w.streak += 1
                w.leak += self.policy.miss_weight
                w.misses += 1
                w.longest_streak = max(w.longest_streak, w.streak)

    def verdict(self) -> tuple[int, str] | None:
        """The first node whose misses stop the run, with why."""
        p = self.policy
        for n in self.ids:
            w = self.nodes[n]
            if w.streak >= p.miss_cycles:
                return n, (f"TPDO1 missing {w.streak} SYNCs in a row (limit [can] tpdo_miss_cycles "
                           f"= {p.miss_cycles})")
            if w.leak >= p.leak_limit:
                return n, (f"TPDO1 missing too often: leaky counter {w.leak} >= {p.leak_limit} "
                           f"(+{p.miss_weight} a miss, -1 an answer; {w.misses} missed in all)")
        return None

    def too_old(self, sync_t: float) -> tuple[int, str] | None:
        """The first node whose newest reading is older than the bound at the SYNC of ``sync_t``."""
        p = self.policy
        for n in self.ids:
            w = self.nodes[n]
            if w.fresh_at is not None and sync_t - w.fresh_at > p.max_age_s + 1e-9:
                return n, (f"newest feedback {1000 * (sync_t - w.fresh_at):.0f} ms old (limit [can] "
                           f"feedback_max_age_s = {1000 * p.max_age_s:.0f} ms)")
        return None

    def summary(self) -> dict[str, dict[str, int]]:
        return {str(n): {"missed": w.misses, "late": w.late, "longest_run": w.longest_streak}
                for n, w in self.nodes.items() if w.misses or w.late}
