"""``stewart-hil bench`` section "gc": how long a full garbage collection holds the interpreter.

In a process with what the chain loads (numpy, python-can, canopen, ruckig, and the
twin where pybullet is present), a full collection walks every tracked object with
the interpreter lock held; the run loop and the drives therefore freeze the heap
after set-up (:func:`hil.realtime.frozen_heap`). Measured both ways, in this run.
"""

from __future__ import annotations

import gc
import time
from typing import Any

import canopen  # noqa: F401  - loaded as the master loads it
import ruckig  # noqa: F401

from hil.canmaster.plants import make_plant
from hil.config import Config
from hil.geometry import Platform

_ROUNDS = 5


def _full_collections_ms() -> list[float]:
    out = []
    for _ in range(_ROUNDS):
        t0 = time.perf_counter()
        gc.collect()
        out.append(1000.0 * (time.perf_counter() - t0))
    return out


def run_bench(config: Config, platform: Platform) -> dict[str, Any]:
    try:
        plant = make_plant(config, platform, twin=True)
    except Exception:  # no pybullet: the chain without the twin
        plant = make_plant(config, platform, twin=False)
    tracked = len(gc.get_objects())
    before = _full_collections_ms()
    gc.freeze()
    try:
        after = _full_collections_ms()
    finally:
        gc.unfreeze()
        close = getattr(plant, "close", None)
        if close is not None:
            close()
    return {
        "tracked_objects": tracked,
        "twin_loaded": hasattr(plant, "twin"),
        "full_collection_ms": {"min": min(before), "max": max(before)},
        "full_collection_after_freeze_ms": {"min": min(after), "max": max(after)},
    }
