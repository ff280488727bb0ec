"""The ``[spiral]`` config section: the shape of the named trajectory ``spiral``.

Apart from ``trajectories.spiral`` so that loading a config never imports the planner
(and Ruckig with it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from hil.configbase import finite, positive


@dataclass(frozen=True)
class SpiralParams:
    """The ``[spiral]`` config section: the named trajectory ``spiral``'s shape.

    Whether a given shape fits the workspace is the pre-flight's to say (``check spiral``).
    """

    SECTION: ClassVar[str] = "spiral"
    radius_m: float = 0.040
    rise_m: float = 0.030
    turns: float = 3.0
    tilt_deg: float = 6.0
    yaw_deg: float = 10.0
    duration_s: float = 20.0

    def __post_init__(self) -> None:
        for key in ("radius_m", "rise_m", "tilt_deg", "yaw_deg"):
            finite(self, key)
        positive(self, "turns")
        positive(self, "duration_s")
