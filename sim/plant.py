"""The twin as the virtual drives' plant (``firmware_proto.plant.Plant``).

For ``--backend can --twin``: the drives' servo commands move the twin's
prismatic joints, and the twin's measured strokes and loads go back to the
drives. A target of ``None`` is an unpowered servo: the self-locking screw
holds that leg where it is, whatever the load.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.twin import Twin


class TwinPlant:
    """Six axes, one per leg, in leg order; satisfies the ``Plant`` protocol structurally."""

    def __init__(self, twin: Twin) -> None:
        self.twin = twin

    @property
    def n_axes(self) -> int:
        return 6

    def set_targets(self, positions_m: Sequence[float | None]) -> None:
        if len(positions_m) != 6:
            raise ValueError(f"the twin has 6 axes, got {len(positions_m)} targets")
        here = self.twin.strokes_m()
        locked = np.array([p is None for p in positions_m])
        stroke = np.array([here[i] if p is None else float(p) for i, p in enumerate(positions_m)])
        self.twin.set_targets(stroke, locked=locked)

    def step(self, dt_s: float) -> None:
        self.twin.step(dt_s)

    def positions_m(self) -> list[float]:
        return [float(v) for v in self.twin.strokes_m()]

    def forces_n(self) -> list[float]:
        """Motor force per leg (+ = pushing, i.e. carrying a compressive load)."""
        return [float(v) for v in self.twin.forces_n()]
