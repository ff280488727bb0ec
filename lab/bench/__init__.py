"""``stewart-hil bench`` sections: each module has ``run_bench(config, platform) -> dict``.

Benchmarks measure and print; they never assert. Comparisons are always
against a baseline measured in the same run, on the same machine.
"""

from __future__ import annotations

# section name → module providing run_bench(config, platform) -> dict
SECTIONS: dict[str, str] = {
    "model": "hil.bench.model",
    "planner": "trajectories.bench",
    "scheduler": "hil.bench.scheduler",
    "sim": "sim.bench",
    "can": "hil.canmaster.bench",
    "gc": "hil.bench.gc",
    "mavlink": "hil.mavlink.bench",
    "legs": "hil.mavlink.benchlegs",
    "attitude": "hil.mavlink.benchattitude",
    "firmware": "firmware_proto.target.bench",
}
