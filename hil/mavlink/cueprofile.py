"""Running a cueing profile: one core per setting, and the ground/air switch.

What a profile name stands for (the presets over [cueing], resolved into a
:class:`~hil.mavlink.mavconfig.CueProfile`) is settings, in ``hil.mavlink.mavconfig``.
:class:`ProfiledCue` runs one core (washout or attitude) per setting on every sample
and blends them by the vehicle's landed state; pure, like the cores.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from hil.mavlink.attitude import AttitudeCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.fade import Fade
from hil.mavlink.mavconfig import CueingParams, CueProfile
from hil.mavlink.washout import Array, CueOutput, Washout


class CueCore(Protocol):
    """What a cue computes from a sample: washout (hil.mavlink.washout) or attitude."""

    dof: int
    neutral: Array
    last: CueOutput

    def step(self, sample: VehicleSample, dt_s: float) -> CueOutput: ...

    def reset(self) -> None: ...

    def summary(self) -> dict[str, Any]: ...


def make_core(params: CueingParams, neutral: Array | tuple[float, ...], *, dof: int = 6,
              reach: Any = None) -> CueCore:
    """The core for ``params.mode``; ``reach`` (hil.mavlink.attitude.Reach) bounds attitude."""
    if params.mode == "attitude":
        return AttitudeCue(params, neutral, reach=reach)
    return Washout(params, neutral, dof=dof)


class ProfiledCue:
    """A profile's cue: the air core, and where the profile has one the ground core,
    both stepped on every sample and blended by ``sample.landed``.

    The blend weight (0 in the air, 1 on the ground) follows a smoothstep over
    ``ground_blend_s`` (:class:`~hil.mavlink.fade.Fade`), and the output's velocity
    and acceleration include its derivatives, so a landing or a take-off puts no
    step in the pose or its velocity. ``landed`` None (no EXTENDED_SYS_STATE) is
    the air. After a reset the first sample starts at its own setting (the cue
    fades in from neutral anyway). Without a ground core the air core's output is
    passed on untouched.
    """

    def __init__(self, profile: CueProfile, neutral: Array | tuple[float, ...], *, dof: int = 6,
                 reach: Any = None) -> None:
        self.profile = profile
        self.air = make_core(profile.air, neutral, dof=dof, reach=reach)
        self.ground = (None if profile.ground is None
                       else make_core(profile.ground, neutral, dof=dof, reach=reach))
        self.dof = self.air.dof
        self.neutral = self.air.neutral
        self.blend = Fade(profile.blend_s, profile.blend_s)
        self.time_s = {"ground": 0.0, "air": 0.0, "unknown": 0.0}
        self.switches = 0
        self._on_ground: bool | None = None
        self.reset()

    def reset(self) -> None:
        self.air.reset()
        if self.ground is not None:
            self.ground.reset()
        self._fresh = True
        self.last = CueOutput(self.neutral.copy(), np.zeros(6), np.zeros(6))

    @property
    def ground_weight(self) -> float:
        """0: the air settings, 1: the ground's, between: blending."""
        return self.blend.weight if self.ground is not None else 0.0

    def step(self, sample: VehicleSample, dt_s: float) -> CueOutput:
        landed = sample.landed
        self.time_s["unknown" if landed is None else "ground" if landed else "air"] += dt_s
        on_ground = landed is True
        if self._on_ground is not None and on_ground != self._on_ground:
            self.switches += 1
        self._on_ground = on_ground
        air = self.air.step(sample, dt_s)
        if self.ground is None:
            self.last = air
            return air
        if self._fresh:
            self.blend.phase = 1.0 if on_ground else 0.0
        self._fresh = False
        gnd = self.ground.step(sample, dt_s)
        w, dw, ddw = self.blend.update(on_ground, dt_s)
        if w == 0.0 and dw == 0.0:
            out = air
        elif w == 1.0 and dw == 0.0:
            out = gnd
        else:
            dp, dv, da = gnd.pose - air.pose, gnd.vel - air.vel, gnd.acc - air.acc
            out = CueOutput(air.pose + w * dp, air.vel + w * dv + dw * dp,
                            air.acc + w * da + 2.0 * dw * dv + ddw * dp)
        self.last = out
        return out

    def summary(self) -> dict[str, Any]:
        s: dict[str, Any] = {
            "profile": self.profile.name,
            "mode": self.profile.mode,
            "ground_settings": self.ground is not None,
            "time_on_ground_s": round(self.time_s["ground"], 3),
            "time_in_air_s": round(self.time_s["air"], 3),
            "time_landed_unknown_s": round(self.time_s["unknown"], 3),
            "ground_air_switches": self.switches,
        }
        s.update(self.air.summary())
        if self.ground is not None:
            s["ground_cue"] = self.ground.summary()
        return s
