"""``stewart-hil bench`` sections: each module has ``run_bench(config, platform) -> dict``.

Benchmarks measure and print; they never assert. Comparisons are always
against a baseline measured in the same run, on the same machine.
"""

from __future__ import annotations

# section name → module providing run_bench(config, platform) -> dict
SECTIONS: dict[str, str] = {
    "model": "lab.bench.model",
    "planner": "lab.bench.planner",
    "scheduler": "lab.bench.bridge",
    "sim": "lab.bench.twin",
    "can": "lab.bench.canmaster",
    "gc": "lab.bench.gcpause",
    "mavlink": "lab.bench.mavlink",
    "legs": "lab.bench.legs",
    "attitude": "lab.bench.attitude",
    "firmware": "lab.bench.firmware",
}
