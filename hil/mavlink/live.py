"""The live motion source of ``stewart-hil follow``: a vehicle's motion, tick by tick.

Phases, as the run loop sees them (``phase(t)``):

* ``ramp-in``: a jerk-limited move from the measured start pose (normally
  home) to neutral, at rest. The feed is polled all along, so the source
  locks and our HEARTBEAT goes out, but nothing is cued yet.
* ``follow``: each tick ``feed.poll()`` → ``cue.step`` (washout, faded by
  feed health) → ``follower.update`` (jerk-limited, clamped to the
  workspace). Without a duration this lasts until the run loop's own stop.
* ``park`` (only with a duration): the follower tracks a planned move from
  its present state to neutral, then a planned descent to home ends the run.

Nothing here does I/O except through the feed passed in, and nothing reads a
clock: time is the run loop's tick time ``t_s``, so the same ticks give the
same commands.

This class must not grow a ``trajectories()`` method: the run loop would take
it for a fully planned source and skip the per-tick model dynamics.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from hil.config import Config
from hil.errors import WorkspaceError
from hil.geometry import Platform
from hil.kinematics import ik_one
from hil.mavlink.cue import CueState, MotionCue
from hil.mavlink.decode import VehicleSample
from trajectories import preflight
from trajectories.planner import plan_move
from trajectories.streaming import Follower
from trajectories.trajectory import PoseTrajectory

Array = npt.NDArray[np.float64]
State = tuple[Array, Array, Array]

# A tick time within this of a boundary belongs to it (tick times are k/rate).
_T_EPS = 1e-9
# Below this distance (m or rad) the start pose already is neutral: no ramp.
_AT_POSE = 1e-6
# "Back at neutral" after a loss: there and at rest, not passing through on an
# overshoot (the fade's end has a step in acceleration the follower smooths).
NEUTRAL_TOL = 1e-6
# After an overrun the follower is advanced once per missed tick, but at most
# this many times in one call, so catching up cannot itself overrun without end.
# Advancing fewer ticks than elapsed only makes the motion slower than planned.
MAX_CATCH_UP_TICKS = 50
# A park move ends when the follower is at rest within REST_TOL (m/s, m/s², and
# per radian); after this many extra ticks the next move is planned from motion.
REST_TOL = 1e-7
MAX_SETTLE_TICKS = 50
# The event log is for people; a flapping feed must not grow it without end.
MAX_EVENTS = 500


# The fastest leg by a central difference of the scalar IK along the velocity: ten
# times cheaper per tick than the Jacobian, and within 1e-8 m/s of it for the
# platform's speeds (the step's error is second order). A leg is over a limit when it
# is more than LEG_SPEED_TOL past it: the follower holds legs to the limit exactly.
_SPEED_STEP_S = 1e-4
LEG_SPEED_TOL = 1e-7


def leg_speed(platform: Platform, pose: Array, vel: Array) -> float:
    """The largest |l̇| of the six legs at ``pose`` moving at ``vel`` (m/s)."""
    h = _SPEED_STEP_S
    p = pose.tolist()
    dv = (vel * h).tolist()
    ahead = ik_one(platform, [a + b for a, b in zip(p, dv, strict=True)])
    behind = ik_one(platform, [a - b for a, b in zip(p, dv, strict=True)])
    return max(abs(a - b) for a, b in zip(ahead, behind, strict=True)) / (2.0 * h)


def _far(a: Array, b: Array) -> bool:
    return float(np.max(np.abs(a - b))) > _AT_POSE


def _at_rest(state: State, tol: float = REST_TOL) -> bool:
    return float(max(np.max(np.abs(state[1])), np.max(np.abs(state[2])))) <= tol


class Feed(Protocol):
    """What the source needs from :class:`hil.mavlink.feed.MavlinkFeed`."""

    @property
    def ok(self) -> bool: ...

    def poll(self) -> VehicleSample | None: ...


class LiveMotion:
    """A :class:`hil.motion.MotionSource` that follows the cue of a live feed."""

    name = "follow"

    def __init__(
        self,
        feed: Feed,
        cue: MotionCue,
        config: Config,
        platform: Platform,
        start_pose: Array,
        *,
        rate_hz: float,
        duration_s: float | None = None,
    ) -> None:
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"duration {duration_s!r} s must be finite and > 0")
        self.feed = feed
        self.cue = cue
        self.config = config
        self.platform = platform
        self.rate_hz = rate_hz
        self.period_s = 1.0 / rate_hz
        self.follow_for_s = duration_s
        self.neutral = np.asarray(platform.neutral_pose, dtype=np.float64)
        self._neutral = self.neutral.tolist()
        self.home = np.zeros(6)
        self._vmax = config.actuator.max_speed_m_s
        zero = np.zeros(6)
        start = np.asarray(start_pose, dtype=np.float64)
        self._ramp: PoseTrajectory | None = None
        if _far(start, self.neutral):
            self._ramp = plan_move(start, zero, zero, self.neutral, config.planner,
                                   rate_hz=rate_hz, label="ramp-in", platform=platform)
            preflight.require_ok(self._ramp, platform, rate_hz, max_leg_speed_m_s=self._vmax)
        self.follow_start_s = self._ramp.duration_s if self._ramp is not None else 0.0
        # Planned now, so a descent that could not be flown refuses the run before
        # anything moves rather than at its end; the flown one starts from the
        # follower's exact state at the end of the park's move to neutral.
        self._nominal_descent = plan_move(self.neutral, zero, zero, self.home, config.planner,
                                          rate_hz=rate_hz, label="park", platform=platform)
        preflight.require_ok(self._nominal_descent, platform, rate_hz,
                             max_leg_speed_m_s=self._vmax)
        self.follower = Follower(config, platform, rate_hz, self.neutral)

        self._phase = "ramp-in" if self._ramp is not None else "follow"
        self._t_last = self.follow_start_s  # tick time of the follower's state
        self._pending: VehicleSample | None = None
        self._park_stage = ""
        self._move: PoseTrajectory | None = None  # the park move the follower tracks
        self._move_tau = 0.0  # time along it of the follower's state
        self._settle_ticks = 0
        self._descent: PoseTrajectory | None = None
        self._descent_start_s = 0.0
        self._done = False

        self.follow_ticks = 0
        self.catch_up_ticks = 0  # follower steps for ticks the run loop skipped
        self.dropped_ticks = 0  # skipped ticks beyond MAX_CATCH_UP_TICKS, not advanced
        self.samples = 0
        self.events: list[tuple[float, str]] = []
        self.events_dropped = 0
        self._err_sq_m = 0.0  # sums of squared tracking errors
        self._err_sq_rad = 0.0
        self._err_n = 0
        self.max_err_m = 0.0
        self.max_err_rad = 0.0
        self.max_dev_m = 0.0
        self.max_dev_rad = 0.0
        self.peak_leg_speed = 0.0
        self.over_leg_limit_ticks = 0
        self.over_actuator_ticks = 0
        self._feed_ok = False
        self._cue_state: CueState = cue.state
        self._last_sample_s: float | None = None
        self._silence_from_s: float | None = None  # last sample before a loss
        self._lost_at_s: float | None = None
        self._awaiting_neutral = False
        self.loss_to_neutral_s: list[float] = []
        self.silence_to_neutral_s: list[float] = []
        self.recovery_to_following_s: list[float] = []
        self._recovered_at_s: float | None = None

    # --- MotionSource ----------------------------------------------------------

    @property
    def duration_s(self) -> float | None:
        """The run's expected length, for progress; None while it follows without end."""
        if self.follow_for_s is None:
            return None
        if self._descent is not None:
            return self._descent_start_s + self._descent.duration_s
        return self.follow_start_s + self.follow_for_s + self._nominal_descent.duration_s

    def phase(self, t_s: float) -> str:
        return self._phase

    def finished(self, t_s: float) -> bool:
        return self._done

    def sample(self, t_s: float) -> State:
        if self._phase == "ramp-in":
            assert self._ramp is not None
            if t_s < self.follow_start_s - _T_EPS:
                # Keep the socket drained and the heartbeat going; only the newest
                # sample is kept, for the first tick of following.
                s = self.feed.poll()
                if s is not None:
                    self._pending = s
                return self._ramp.sample(t_s)
            self._phase = "follow"
            self._note(self.follow_start_s, "follow")
        if self._phase == "follow":
            end = self._follow_end_s
            if end is None or t_s < end - _T_EPS:
                return self._follow(t_s)
            # The follower's last state is the one at or just before the end.
            self._follow(min(t_s, end))
            self._start_park(t_s)
        return self._park(t_s)

    # --- the phases --------------------------------------------------------------

    @property
    def _follow_end_s(self) -> float | None:
        if self.follow_for_s is None:
            return None
        return self.follow_start_s + self.follow_for_s

    def _ticks_since(self, t_s: float) -> int:
        n = round((t_s - self._t_last) * self.rate_hz)
        if n > MAX_CATCH_UP_TICKS:
            self.dropped_ticks += n - MAX_CATCH_UP_TICKS
            n = MAX_CATCH_UP_TICKS
        self._t_last = max(self._t_last, t_s)
        return max(n, 0)

    def _follow(self, t_s: float) -> State:
        n = self._ticks_since(t_s)
        sample = self.feed.poll()
        if sample is None:
            sample = self._pending
        self._pending = None
        ok = self.feed.ok
        if sample is not None:
            self.samples += 1
            self._last_sample_s = t_s
        state = self.follower.state
        for k in range(n):
            # The sample arrived by now, so it drives the last of the ticks caught up;
            # the earlier ones keep the previous sample, as they would have.
            out = self.cue.step(sample if k == n - 1 else None, ok, self.period_s)
            aim = out.pose + out.vel * self.period_s + 0.5 * out.acc * self.period_s**2
            state = self.follower.update(out.pose, out.vel, out.acc)
            self._track(state, aim)
            self.follow_ticks += 1
        self.catch_up_ticks += max(n - 1, 0)
        self._watch(t_s, ok, state)
        return state

    def _start_park(self, t_s: float) -> None:
        self._phase = "park"
        self._note(t_s, "park")
        pose, vel, acc = self.follower.state
        # A planned move is consistent: given its exact state one tick ahead, the
        # follower meets it exactly. Its own extrapolation (for the cue, which has
        # no future) leaves out the jerk, and that mismatch would make it overshoot.
        self.follower.predict = False
        # Not straight home: from a rotated pose a direct line to the retracted stops
        # would pull some legs below them, and a move planned from motion cannot be
        # held to the leg speed limits. So: brake (back to where braking began),
        # then from rest a straight, leg-limited move to neutral, both through the
        # follower (which keeps them inside the workspace), then the descent.
        self._start_move("brake", plan_move(pose, vel, acc, pose, self.config.planner,
                                            rate_hz=self.rate_hz, label="park"))

    def _start_move(self, stage: str, move: PoseTrajectory) -> None:
        self._park_stage = stage
        self._move = move
        self._move_tau = 0.0
        self._settle_ticks = 0

    def _park(self, t_s: float) -> State:
        self.feed.poll()  # heartbeat and drain only: nothing is cued any more
        if self._descent is None:
            n = self._ticks_since(t_s)
            state = self.follower.state
            for _ in range(n):
                state = self._park_tick()
                if self._descent is not None:
                    self._descent_start_s = t_s
                    self._note(t_s, "descend")
                    break
            if self._descent is None:
                return state
        tau = t_s - self._descent_start_s
        if tau >= self._descent.duration_s - _T_EPS:
            if not self._done:
                self._note(t_s, "home")
            self._done = True
            tau = self._descent.duration_s
        return self._descent.sample(tau)

    def _park_tick(self) -> State:
        """One tick of the follower along the present park move; plans the next one."""
        move = self._move
        assert move is not None
        self._move_tau += self.period_s
        target = move.sample(min(self._move_tau, move.duration_s))
        state = self.follower.update(*target)
        if self._move_tau < move.duration_s - _T_EPS:
            return state
        rest = _at_rest(state)
        self._settle_ticks += 1
        if not rest and self._settle_ticks <= MAX_SETTLE_TICKS:
            return state
        # Within REST_TOL the residue is below Ruckig's precision: plan from rest, so
        # the move is a straight line held to the leg limits.
        here = state if not rest else (state[0], np.zeros(6), np.zeros(6))
        limits = self.config.planner
        if self._park_stage == "brake" and _far(state[0], self.neutral):
            self._start_move("neutral", plan_move(*here, self.neutral, limits, rate_hz=self.rate_hz,
                                                  label="park", platform=self.platform))
            return state
        self._park_stage = "descend"
        descent = plan_move(*here, self.home, limits, rate_hz=self.rate_hz, label="park",
                            platform=self.platform)
        report = preflight.check(descent, self.platform, self.rate_hz,
                                 max_leg_speed_m_s=self._vmax)
        if not report.ok:  # pragma: no cover - at rest at neutral it is the nominal descent
            raise WorkspaceError(f"park: {report.describe()}")
        self._descent = descent
        return state

    # --- bookkeeping ----------------------------------------------------------------

    def _note(self, t_s: float, event: str) -> None:
        if len(self.events) < MAX_EVENTS:
            self.events.append((t_s, event))
        else:
            self.events_dropped += 1

    def _at_neutral(self, state: State) -> bool:
        off = float(np.max(np.abs(state[0] - self.neutral)))
        return off <= NEUTRAL_TOL and _at_rest(state, NEUTRAL_TOL)

    def _track(self, state: State, aim: Array) -> None:
        # In plain floats: a dozen small numpy calls here cost more than the arithmetic.
        pose, vel, _ = state
        p = pose.tolist()
        e = [abs(x - y) for x, y in zip(p, aim.tolist(), strict=True)]
        self.max_err_m = max(self.max_err_m, e[0], e[1], e[2])
        self.max_err_rad = max(self.max_err_rad, e[3], e[4], e[5])
        self._err_sq_m += e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        self._err_sq_rad += e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
        d = [abs(x - y) for x, y in zip(p, self._neutral, strict=True)]
        self.max_dev_m = max(self.max_dev_m, d[0], d[1], d[2])
        self.max_dev_rad = max(self.max_dev_rad, d[3], d[4], d[5])
        # The follower holds every leg to the planner's leg speed (the cue may ask
        # more); counted here from the state sent, so summary.json shows that it did.
        leg = leg_speed(self.platform, pose, vel)
        self.peak_leg_speed = max(self.peak_leg_speed, leg)
        self.over_leg_limit_ticks += leg > self.config.planner.max_leg_speed_m_s + LEG_SPEED_TOL
        self.over_actuator_ticks += leg > self._vmax + LEG_SPEED_TOL

    def _watch(self, t_s: float, ok: bool, state: State) -> None:
        """Feed and cue transitions in run time, and how long the easing took."""
        if ok != self._feed_ok:
            self._feed_ok = ok
            if ok:
                self._note(t_s, "feed ok")
                self._recovered_at_s = t_s
            else:
                self._note(t_s, "feed lost")
                self._lost_at_s = t_s
                self._silence_from_s = self._last_sample_s
                self._awaiting_neutral = True
        if self.cue.state != self._cue_state:
            self._cue_state = self.cue.state
            self._note(t_s, f"cue {self._cue_state}")
            if self._cue_state == "following" and self._recovered_at_s is not None:
                self.recovery_to_following_s.append(t_s - self._recovered_at_s)
                self._recovered_at_s = None
        if self._awaiting_neutral and not ok and self._at_neutral(state):
            self._awaiting_neutral = False
            self._note(t_s, "at neutral")
            if self._lost_at_s is not None:
                self.loss_to_neutral_s.append(t_s - self._lost_at_s)
            if self._silence_from_s is not None:
                self.silence_to_neutral_s.append(t_s - self._silence_from_s)
        if ok:
            self._awaiting_neutral = False

    def summary(self) -> dict[str, Any]:
        """JSON-ready: phases, the follower's tracking of the cue, the loss timings."""
        n = max(self._err_n, 1)
        return {
            "dof": self.cue.washout.dof,
            "follow_start_s": self.follow_start_s,
            "follow_for_s": self.follow_for_s,
            "follow_ticks": self.follow_ticks,
            "catch_up_ticks": self.catch_up_ticks,
            "dropped_ticks": self.dropped_ticks,
            "samples": self.samples,
            "tracking_max_err_mm": self.max_err_m * 1000.0,
            "tracking_max_err_deg": math.degrees(self.max_err_rad),
            "tracking_rms_err_mm": math.sqrt(self._err_sq_m / n) * 1000.0,
            "tracking_rms_err_deg": math.degrees(math.sqrt(self._err_sq_rad / n)),
            "max_excursion_mm": self.max_dev_m * 1000.0,
            "max_excursion_deg": math.degrees(self.max_dev_rad),
            "peak_leg_speed_m_s": self.peak_leg_speed,
            "ticks_over_leg_limit": self.over_leg_limit_ticks,
            "ticks_over_actuator_speed": self.over_actuator_ticks,
            "loss_to_neutral_s": [round(v, 6) for v in self.loss_to_neutral_s],
            "silence_to_neutral_s": [round(v, 6) for v in self.silence_to_neutral_s],
            "recovery_to_following_s": [round(v, 6) for v in self.recovery_to_following_s],
            "parked": self._done,
            "events": [{"t_s": round(t, 6), "event": e} for t, e in self.events],
            "events_dropped": self.events_dropped,
        }
