"""The motion cue the run loop follows: the profile's cue of the newest sample, faded by feed health.

The cue itself is a :class:`~hil.mavlink.cueprofile.ProfiledCue`: the profile's
washout or attitude core (air and, where the profile has one, ground settings
blended by the landed state). Per control tick the loop calls
``step(feed.poll(), feed.ok, dt_s)``:

* feed ok: the cue steps on the newest sample (held between samples)
  and the fade weight rises to 1 over ``fade_in_s``;
* feed lost: the cue is frozen at its last output and the weight falls to
  0 over ``fade_out_s``, easing the platform to neutral; at 0 the cue is
  reset and the platform holds neutral until the feed returns.

The output is ``neutral + w·(cue − neutral)`` with velocity and acceleration
differentiated through the weight, so the follower's target stays smooth.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from hil.geometry import Platform
from hil.mavlink.attitude import workspace_reach
from hil.mavlink.cueprofile import ProfiledCue
from hil.mavlink.decode import VehicleSample
from hil.mavlink.fade import Fade
from hil.mavlink.mavconfig import CueingConfig, CueProfile, MavlinkConfig, resolve
from hil.mavlink.washout import Array, CueOutput

CueState = Literal["waiting", "fading_in", "following", "fading_out", "holding"]


class MotionCue:
    """``profile``: a resolved :class:`CueProfile`, or a preset name (default:
    ``cueing.profile``) resolved with ``mode`` (``follow --cueing``). ``platform``
    bounds the attitude mode by the platform's reach at neutral; without it only the
    configured limits do."""

    def __init__(
        self,
        cueing: CueingConfig,
        mavlink: MavlinkConfig,
        neutral: Array | tuple[float, ...],
        *,
        dof: int = 6,
        profile: CueProfile | str | None = None,
        mode: str | None = None,
        platform: Platform | None = None,
    ) -> None:
        if not isinstance(profile, CueProfile):
            profile = resolve(cueing, profile, mode)
        elif mode is not None and mode != profile.mode:
            raise ValueError(f"mode {mode!r} given with a resolved {profile.mode!r} profile")
        reach = None
        if platform is not None and "attitude" in (profile.mode, getattr(profile.ground, "mode", "")):
            reach = workspace_reach(platform, math.radians(profile.air.yaw.limit_deg))
        self.profile = profile
        self.core = ProfiledCue(profile, neutral, dof=dof, reach=reach)
        self.neutral = self.core.neutral
        self.fade = Fade(mavlink.fade_out_s, mavlink.fade_in_s)
        self.state: CueState = "waiting"
        self.fade_outs = 0
        self.fade_ins = 0
        self.time_s: dict[CueState, float] = dict.fromkeys(
            ("waiting", "fading_in", "following", "fading_out", "holding"), 0.0
        )
        self._sample: VehicleSample | None = None
        self._offset = CueOutput(np.zeros(6), np.zeros(6), np.zeros(6))

    def step(self, sample: VehicleSample | None, feed_ok: bool, dt_s: float) -> CueOutput:
        if sample is not None:
            self._sample = sample
        active = feed_ok and self._sample is not None
        if active and self._sample is not None:
            out = self.core.step(self._sample, dt_s)
            self._offset = CueOutput(out.pose - self.neutral, out.vel, out.acc)
        else:
            self._offset = CueOutput(self._offset.pose, np.zeros(6), np.zeros(6))
        w, dw, ddw = self.fade.update(active, dt_s)
        self._advance_state(active, w)
        if self.state == "holding":
            # Stale filter state must not leak into the next fade-in.
            self.core.reset()
            self._sample = None
            self._offset = CueOutput(np.zeros(6), np.zeros(6), np.zeros(6))
        self.time_s[self.state] += dt_s
        off = self._offset
        return CueOutput(
            self.neutral + w * off.pose,
            w * off.vel + dw * off.pose,
            w * off.acc + 2.0 * dw * off.vel + ddw * off.pose,
        )

    def _advance_state(self, active: bool, w: float) -> None:
        before = self.state
        if active:
            self.state = "following" if w >= 1.0 else "fading_in"
            if before in ("waiting", "holding", "fading_out"):
                self.fade_ins += 1
        elif before != "waiting":
            self.state = "holding" if w <= 0.0 else "fading_out"
            if before in ("following", "fading_in"):
                self.fade_outs += 1

    @property
    def washout(self) -> ProfiledCue:
        """The cue core (its name from before profiles; it has ``dof``)."""
        return self.core

    @property
    def dof(self) -> int:
        return self.core.dof

    def summary(self) -> dict[str, Any]:
        s: dict[str, Any] = {
            "state": self.state,
            "dof": self.core.dof,
            "fade_ins": self.fade_ins,
            "fade_outs": self.fade_outs,
            "time_s": {k: round(v, 3) for k, v in self.time_s.items()},
        }
        s.update(self.core.summary())
        return s
