"""The run loop: each tick, target → IK → guard → backend write → read → FK → telemetry.

Everything is passed in: the config, the platform, the backend (not yet
connected), the clock, the motion source and the stop flag. The loop never
exits the process; it returns a :class:`RunResult` with the summary and the
exit code the CLI uses.

Safe state: a stop request, a guard refusal or a planning problem mid-run
turns into a jerk-limited return home, then disable. A backend fault (a drive
in fault, a lost node) is answered by the backend's own quick stop; the loop
then disables, closes and reports the node, the code and its meaning. A
second stop request disables at once.
"""

from __future__ import annotations

import gc
import json
import logging
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil import realtime
from hil.backends.base import Backend, Feedback, Setpoint
from hil.clock import Clock
from hil.config import Config
from hil.errors import (
    EXIT_FAULT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    DriveFault,
    FaultRecord,
    InputError,
    StewartError,
    WorkspaceError,
)
from hil.geometry import Platform
from hil.guard import Guard, GuardViolation
from hil.kinematics import forward_kinematics_result, ik_one
from hil.motion import MotionSource, PlannedMotion, plan_return, plan_stop
from hil.pwm import duty, motor_angle_deg, pulses_us
from hil.scheduler import LatenessStats, Scheduler
from hil.statics import MassModel, inverse_dynamics
from hil.stopflag import StopFlag
from hil.telemetry import TelemetryWriter, TrackingError

log = logging.getLogger("stewart_hil.run")

# Leg speed by a forward difference of IK along the command velocity (s).
_SPEED_DT = 1e-4
# A live source's model forces are computed in batches: the call's fixed cost (0.5 ms
# here, 1 ms and more when ticks are far apart and the caches cold) dwarfs a row's
# (9 µs). At 50 Hz a batch of 128 lands on under 1 % of ticks; the batch shrinks with
# the period (32 at 200 Hz, some 1.5 ms cold), so that it fits in a tick's slack. A
# tick already half a period late leaves it to a later tick (until four batches wait).
_DYN_CHUNK = 128
_DYN_CHUNK_HZ = 50.0
_DYN_MIN_CHUNK = 16
_DYN_LATE_PERIODS = 0.5


def dynamics_chunk(rate_hz: float) -> int:
    """Rows per batch of a live source's model forces at ``rate_hz``."""
    return max(_DYN_MIN_CHUNK, min(_DYN_CHUNK, round(_DYN_CHUNK * _DYN_CHUNK_HZ / rate_hz)))


@dataclass
class _Resume:
    """After a stall the drives held the last setpoint: the legs are at rest where a planned
    motion was moving. Its clock then restarts at a rate rising from 0 to 1 along a quintic
    (smootherstep), over a time the leg limits allow, so the legs take the path up again
    within their acceleration and jerk instead of with a step of speed."""

    ramp_s: float = 0.0
    left_s: float = 0.0
    stalls: int = 0
    delay_s: float = 0.0

    @staticmethod
    def ramp_for(speed_m_s: float, acc_m_s2: float, jerk_m_s3: float) -> float:
        """The velocity is v r(t / T), r = 10x^3 - 15x^4 + 6x^5: its acceleration peaks at
        1.875 v / T and its jerk at 5.774 v / T^2 (both zero at the ends)."""
        if speed_m_s <= 0:
            return 0.0
        return max(1.875 * speed_m_s / acc_m_s2, math.sqrt(5.774 * speed_m_s / jerk_m_s3))

    def start(self, ramp_s: float) -> None:
        self.stalls += 1
        self.ramp_s = self.left_s = ramp_s

    def rate(self, period_s: float) -> float:
        """The motion clock's rate this tick (1 outside a ramp); the time it loses is counted."""
        if self.left_s <= 0:
            return 1.0
        x = min(1.0, 1.0 - (self.left_s - period_s) / self.ramp_s)
        self.left_s -= period_s
        r = min(1.0, x * x * x * (10.0 + x * (-15.0 + 6.0 * x)))
        self.delay_s += (1.0 - r) * period_s
        return r


@dataclass
class RunResult:
    summary: dict[str, Any]
    exit_code: int
    out_dir: Path | None = None


@dataclass
class _Peaks:
    leg_speed: float = 0.0
    meas_leg_speed: float = 0.0
    force: float | None = None
    saturated_ticks: int = 0
    fk_failures: int = 0
    stale_ticks: int = 0  # ticks with a leg's feedback missing (no fresh TPDO): no FK, no error
    limit_violations: int = 0
    model_force: float = 0.0
    model_power: float = 0.0
    dyn_rows: list[tuple[list[float], list[float], list[float]]] = field(default_factory=list)


class Runner:
    def __init__(
        self,
        config: Config,
        platform: Platform,
        backend: Backend,
        clock: Clock,
        source_factory: Callable[[np.ndarray], MotionSource],
        *,
        rate_hz: float | None = None,
        out_dir: Path | None = None,
        stop: StopFlag | None = None,
        progress: Callable[[float, float | None, str], None] | None = None,
        clock_name: str = "",
        on_tick: Callable[[int, float], None] | None = None,
        slim_telemetry: bool = False,
        annotate: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.config = config
        self.platform = platform
        self.backend = backend
        self.clock = clock
        self.source_factory = source_factory
        self.rate_hz = rate_hz or config.scheduler.rate_hz
        self.out_dir = out_dir
        self.stop = stop or StopFlag()
        self.progress = progress
        self.clock_name = clock_name
        self.on_tick = on_tick  # test hook: called before each tick's work (e.g. inject a stall)
        self.slim_telemetry = slim_telemetry
        # The command's own figures, added to the summary before it is written (once).
        self.annotate = annotate
        self.guard = Guard(platform)
        self.mass = MassModel.from_config(config)
        self.faults: list[str] = []
        self.fault_records: list[FaultRecord] = []  # one per text in faults, the same order
        self.events: list[str] = []
        self._peaks = _Peaks()
        self._source: object = None  # the main motion source, for its summary

    # -- one tick -------------------------------------------------------------------------
    def _command(self, t_s: float, pose: list[float], vel: list[float]) -> Setpoint:
        lengths = ik_one(self.platform, pose)
        ahead = ik_one(self.platform, [p + v * _SPEED_DT for p, v in zip(pose, vel, strict=True)])
        home = self.platform.home_leg_m
        stroke = [lengths[i] - float(home[i]) for i in range(6)]
        speed = [(ahead[i] - lengths[i]) / _SPEED_DT for i in range(6)]
        self.guard.check(t_s, pose, stroke)
        return Setpoint(t_s, tuple(stroke), tuple(speed),
                        pulses_us(stroke, self.config.pwm, self.config.actuator))

    def _count_sent(self, sp: Setpoint) -> None:
        # An independent count of what actually went down, against the bare stroke limits.
        top = self.platform.stroke_m + 1e-9
        if any(not (-1e-9 <= s <= top) for s in sp.stroke_m):
            self._peaks.limit_violations += 1

    def _feedback_stats(self, fb: Feedback, prev: Feedback | None, period: float) -> None:
        pk = self._peaks
        if prev is not None and fb.t_s > prev.t_s:
            dt = fb.t_s - prev.t_s
            speeds = [abs(a - b) / dt for a, b in zip(fb.stroke_m, prev.stroke_m, strict=True)
                      if math.isfinite(a) and math.isfinite(b)]
            if speeds:
                pk.meas_leg_speed = max(pk.meas_leg_speed, max(speeds))
        if fb.forces_n is not None:
            known = [abs(f) for f in fb.forces_n if f is not None]
            if known:
                pk.force = max(pk.force or 0.0, max(known))
                if max(known) >= 0.99 * self.config.actuator.max_force_n:
                    pk.saturated_ticks += 1

    def _model_dynamics(self, flush: bool = False, late: bool = False) -> None:
        """Model forces of commands that were not planned ahead (live sources), in chunks:
        one chunk a tick at most, none on a late tick unless four are waiting; all at
        the end (``flush``)."""
        rows, chunk = self._peaks.dyn_rows, dynamics_chunk(self.rate_hz)
        if not rows or (not flush and (len(rows) < chunk or (late and len(rows) < 4 * chunk))):
            return
        batch = rows if flush else rows[:chunk]
        self._add_dynamics(np.array([r[0] for r in batch]), np.array([r[1] for r in batch]),
                           np.array([r[2] for r in batch]))
        del rows[:len(batch)]

    def _add_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        res = inverse_dynamics(self.platform, self.mass, q, qd, qdd)
        self._peaks.model_force = max(self._peaks.model_force, float(res.peak_force_n.max()))
        self._peaks.model_power = max(self._peaks.model_power, float(res.peak_power_w.max()))

    def _plan_dynamics(self, source: MotionSource) -> bool:
        """A planned source's model forces, at the tick rate, before it moves: the per-tick
        path then carries no dynamics work (a batch would stall a 1 kHz tick)."""
        trajs = getattr(source, "trajectories", None)
        if trajs is None:
            return False
        for traj in trajs():
            times = np.arange(0.0, traj.duration_s + 1e-9, 1.0 / self.rate_hz)
            self._add_dynamics(*traj.sample_many(times))
        return True

    def _prepare(self, start_pose: np.ndarray, fb: Feedback,
                 period: float) -> tuple[MotionSource, bool, Feedback]:
        """The motion source from the start pose and its model forces, with the legs held.

        Planning a long run (the spiral repeated for ten minutes) takes longer than a
        drive's RPDO time-out (five periods), and a drive not written to that long
        faults (0x8250): so where the backend has such a limit, the planning runs in a
        thread while this one writes the start pose, through the guard, once a period.
        """
        def work() -> tuple[MotionSource, bool]:
            source = self.source_factory(start_pose)
            return source, self._plan_dynamics(source)

        if self.backend.idle_limit_s() is None:
            return (*work(), fb)
        hold = self._command(0.0, [float(v) for v in start_pose], [0.0] * 6)
        t0 = self.clock.now()
        held = 0
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="plan") as pool:
            job = pool.submit(work)
            while True:
                try:
                    source, planned = job.result(timeout=max(0.0, t0 + (held + 1) * period
                                                             - self.clock.now()))
                    break
                except TimeoutError:
                    pass
                self.backend.write(hold)
                fb = self.backend.read(hold.t_s)
                held += 1
        if held:
            self.events.append(f"planned for {self.clock.now() - t0:.2f} s after enable, "
                               f"the legs held meanwhile ({held} cycles)")
        return source, planned, fb

    # -- the run ----------------------------------------------------------------------------
    def run(self) -> RunResult:
        with realtime.frozen_heap() as pauses:
            return self._run(pauses)

    def _run(self, pauses: realtime.GcPauses) -> RunResult:
        period = 1.0 / self.rate_hz
        sched = Scheduler(self.clock, self.rate_hz, max_skip=self.config.scheduler.max_skip,
                          warn_interval_s=self.config.scheduler.warn_interval_s, warn=log.warning)
        telemetry = TelemetryWriter(self.out_dir / "telemetry.csv" if self.out_dir else None,
                                    slim=self.slim_telemetry)
        track = TrackingError(self.backend.latency_s(period))
        sent_lateness = LatenessStats()
        exit_code = EXIT_OK
        stopped_by: str | None = None
        source: MotionSource | None = None
        ticks = 0
        t_end = 0.0
        tm_end = 0.0  # motion time: tick time less the deadlines skipped so far
        lag = 0.0
        resume = _Resume()
        try:
            self.backend.connect()
            fb = self.backend.enable()
            gc.freeze()  # what bring-up made, out of the full collections' way too
            start_pose = self._measured_pose(fb, None)
            if start_pose is None:
                raise StewartError("the measured legs at enable give no pose (FK did not converge)")
            source, planned, fb = self._prepare(start_pose, fb, period)
            self._source = source
            meas_guess: np.ndarray | None = start_pose
            state = (start_pose, np.zeros(6), np.zeros(6))
            prev_fb: Feedback | None = fb
            # A planned motion's clock can be slowed at will (a live one follows its feed).
            planned_clock = isinstance(source, PlannedMotion)
            last_speed = 0.0
            stopping = False
            while True:
                if self.on_tick is not None:
                    self.on_tick(ticks, t_end)
                if self.stop.immediate:
                    stopped_by = stopped_by or self.stop.reason
                    self.events.append(f"immediate disable ({self.stop.reason})")
                    break
                if self.stop.requested and not stopping:
                    stopped_by = self.stop.reason
                    self.events.append(f"{stopped_by}: controlled return home")
                    # From the time of the last command sent: the return's first tick is then
                    # one tick on from it, not that command again (a one-tick stop).
                    ret = self._return_from(state, tm_end)
                    if ret is None:
                        break
                    source, planned, stopping = ret, self._plan_dynamics(ret), True
                tick = sched.wait()
                t = tick.t_s
                # Skipped deadlines delay the motion's own timeline instead of jumping it:
                # a setpoint several ticks further along is a jump a drive faults on.
                lag += tick.skipped * period
                stall = tick.skipped * period + tick.late_s
                if (tick.skipped and ticks > 0 and planned_clock and not stopping
                        and stall <= self.config.scheduler.max_stall_s):
                    resume.start(self._resume_ramp_s(last_speed))
                rate = resume.rate(period) if planned_clock else 1.0
                lag += (1.0 - rate) * period
                tm = t - lag
                if ticks > 0 and stall > self.config.scheduler.max_stall_s and not stopping:
                    # The legs held the last setpoint all along; the timeline went on. Resuming
                    # would be a jump (a drive faults on it), so return home from there.
                    self._fault("stall", f"scheduler stalled {stall * 1000:.0f} ms at t={t:.3f} s "
                                         f"({tick.skipped} deadlines skipped; limit "
                                         f"{self.config.scheduler.max_stall_s * 1000:.0f} ms)")
                    stopped_by = "stall"
                    ret = self._return_from(state, tm, moving=False)
                    if ret is None:
                        break
                    source, planned, stopping = ret, self._plan_dynamics(ret), True
                try:
                    pose, vel, acc = source.sample(tm)
                    if rate != 1.0:  # the clock runs slow: so does the motion
                        vel, acc = vel * rate, acc * rate * rate
                    sp = self._command(t, [float(v) for v in pose], [float(v) for v in vel])
                except (GuardViolation, InputError, WorkspaceError) as exc:
                    # The guard refused the next setpoint, or the source could not give one
                    # (a bad live target, a failed plan): nothing is sent for it.
                    if isinstance(exc, GuardViolation):
                        self._fault("guard", str(exc))
                    else:
                        self._fault("source", f"motion source at t={t:.3f} s: {exc}")
                    if stopping:
                        self.events.append("the return path failed: immediate disable")
                        break
                    # Going on would be going further out: stop at the last pose sent, then home.
                    stopped_by = "guard" if isinstance(exc, GuardViolation) else "source"
                    ret = self._return_from(state, tm, moving=False)
                    if ret is None:
                        break
                    source, planned, stopping = ret, self._plan_dynamics(ret), True
                    pose, vel, acc = source.sample(tm)
                    sp = self._command(t, [float(v) for v in pose], [float(v) for v in vel])
                state = (np.asarray(pose), np.asarray(vel), np.asarray(acc))
                self._count_sent(sp)
                # When the setpoint (on CAN, its SYNC) actually goes out: on a wall clock a
                # host that holds the process inside a tick's work delays it past the
                # wake-up's lateness, and the legs are sampled then, not at the deadline.
                sent_late = max(0.0, self.clock.now() - tick.deadline_s)
                sent_lateness.add(sent_late)
                self.backend.write(sp)
                fb = self.backend.read(sp.t_s)
                meas = self._measured_pose(fb, meas_guess)
                if meas is not None:
                    meas_guess = meas
                self._feedback_stats(fb, prev_fb, period)
                prev_fb = fb
                pk = self._peaks
                last_speed = max(abs(v) for v in sp.velocity_m_s)
                pk.leg_speed = max(pk.leg_speed, last_speed)
                if not planned:
                    pk.dyn_rows.append((list(pose), list(vel), list(acc)))
                    self._model_dynamics(late=self.clock.now() - tick.deadline_s
                                         > _DYN_LATE_PERIODS * period)
                cmd = [float(v) for v in pose]
                phase = source.phase(tm)
                track.add(t + sent_late, cmd, None if meas is None else [float(v) for v in meas],
                          phase)
                self._write_row(telemetry, tick, sent_late, phase, cmd, sp, fb, meas)
                ticks += 1
                t_end = t
                tm_end = tm
                if self.progress is not None:
                    self.progress(tm, getattr(source, "duration_s", None), source.phase(tm))
                if source.finished(tm):
                    break
        except DriveFault as exc:
            self._record(exc.record())
            exit_code = EXIT_FAULT
        except StewartError as exc:
            self._fault("backend", str(exc))
            exit_code = exc.exit_code if ticks == 0 else EXIT_FAULT
        except Exception as exc:  # a bug or an unexpected library error: still stop safely
            log.exception("run loop: unexpected error")
            self._fault("internal", f"internal error: {type(exc).__name__}: {exc}")
            exit_code = EXIT_FAULT
        finally:
            self._shutdown()
            telemetry.close()
        if exit_code == EXIT_OK and self.faults:
            exit_code = EXIT_FAULT
        if exit_code == EXIT_OK and stopped_by is not None:
            exit_code = EXIT_INTERRUPTED
        self._model_dynamics(flush=True)
        summary = self._summary(sched, track, ticks, t_end, stopped_by, exit_code)
        summary["motion_delay_s"] = lag
        summary["resumes"] = {"after_stalls": resume.stalls, "ramp_delay_s": resume.delay_s}
        summary.update({f"sent_{k}": v for k, v in sent_lateness.summary_ms().items()})
        summary["gc"] = pauses.as_dict()
        if self.annotate is not None:
            self.annotate(summary)
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        return RunResult(summary, exit_code, self.out_dir)

    def _resume_ramp_s(self, speed_m_s: float) -> float:
        p = self.config.planner
        return _Resume.ramp_for(speed_m_s, p.max_leg_acceleration_m_s2, p.max_leg_jerk_m_s3)

    def _return_from(self, state: tuple[np.ndarray, np.ndarray, np.ndarray], t_s: float,
                     *, moving: bool = True) -> PlannedMotion | None:
        """The return home from ``state`` (the command at ``t_s``), best first: brake, then
        home, all within the limits; else a jerk-limited stop, then home from rest if that
        is in the limits (else disable there); else, only if even the stop would leave the
        workspace, hold the last pose (a one-tick stop) and return from rest."""
        cfg, plat, rate = self.config, self.platform, self.rate_hz
        if moving:
            plan = plan_return(state, cfg, plat, t_s, rate)
            if plan is not None:
                self.events.append("return: jerk-limited brake to rest, then home, within the limits")
                return plan
            stop = plan_stop(state, cfg, plat, t_s, rate)
            if stop is not None:
                rest = stop.sample(stop.duration_s)[0]
                home = plan_return((rest, np.zeros(6), np.zeros(6)), cfg, plat, stop.duration_s, rate)
                if home is None:
                    self.events.append("no return home within the limits: jerk-limited stop, "
                                       "then disable where it stopped")
                    return stop
                self.events.append("no return from motion within the limits: jerk-limited stop, "
                                   "then home from rest")
                return PlannedMotion("return", stop.phases + home.phases)
            self.events.append("even a jerk-limited stop would leave the workspace: "
                               "holding (a one-tick stop), then returning")
        pose = state[0]
        plan = plan_return((pose, np.zeros(6), np.zeros(6)), cfg, plat, t_s, rate)
        if plan is None:
            self.events.append("no return path inside the workspace: immediate disable")
        return plan

    def _measured_pose(self, fb: Feedback, guess: np.ndarray | None) -> np.ndarray | None:
        if fb.extra.get("stale_legs"):
            self._peaks.stale_ticks += 1  # no pose from an old reading passed off as new
            return None
        lengths = [s + float(h) for s, h in zip(fb.stroke_m, self.platform.home_leg_m, strict=True)]
        if any(not math.isfinite(v) or v <= 0 for v in lengths):
            self._peaks.fk_failures += 1
            return None
        res = forward_kinematics_result(self.platform, lengths, guess)
        if not res.converged:
            self._peaks.fk_failures += 1
            return None
        return res.pose

    def _write_row(self, telemetry: TelemetryWriter, tick: Any, sent_late_s: float, phase: str,
                   cmd: list[float], sp: Setpoint, fb: Feedback, meas: np.ndarray | None) -> None:
        home = self.platform.home_leg_m
        cmd_legs = [s + float(h) for s, h in zip(sp.stroke_m, home, strict=True)]
        meas_legs = [s + float(h) for s, h in zip(fb.stroke_m, home, strict=True)]
        mp = [math.nan] * 6 if meas is None else [float(v) for v in meas]
        forces = list(fb.forces_n) if fb.forces_n is not None else [None] * 6
        body = list(fb.pose) if fb.pose is not None else [None] * 6
        act, pwm = self.config.actuator, self.config.pwm
        telemetry.write([
            tick.t_s, *cmd, *cmd_legs, *sp.pulse_us, *meas_legs, *mp, tick.late_s * 1000.0,
            phase, tick.skipped, sent_late_s * 1000.0, int(fb.extra.get("stale_legs", 0)),
            *sp.stroke_m, *sp.velocity_m_s, *forces, *body,
            *(motor_angle_deg(s, act) for s in sp.stroke_m), *(duty(p, pwm) for p in sp.pulse_us),
        ])

    def _record(self, record: FaultRecord) -> None:
        self.faults.append(record.text)
        self.fault_records.append(record)

    def _fault(self, kind: str, text: str) -> None:
        self._record(FaultRecord(kind, text))

    def _shutdown(self) -> None:
        for step in (self.backend.disable, self.backend.close):
            try:
                step()
            except StewartError as exc:
                self._fault("shutdown", f"during shutdown: {exc}")

    def _summary(self, sched: Scheduler, track: TrackingError, ticks: int, t_end: float,
                 stopped_by: str | None, exit_code: int) -> dict[str, Any]:
        pk = self._peaks
        out: dict[str, Any] = {
            "ticks": ticks,
            **sched.summary(),
            "duration_s": t_end,
            "max_err_mm": track.max_mm,
            "max_err_deg": track.max_deg,
            "max_err_unaligned_mm": track.max_raw_mm,
            "max_err_by_phase": {k: dict(v) for k, v in track.by_phase.items()},
            "tracking_latency_s": track.latency_s,
            "limit_violations": pk.limit_violations,
            "guard_checks": self.guard.checked,
            "guard_refusals": self.guard.refused,
            "peak_leg_speed_m_s": pk.leg_speed,
            "peak_meas_leg_speed_m_s": pk.meas_leg_speed,
            "peak_leg_force_n": pk.force,
            "peak_leg_force_model_n": pk.model_force,
            "peak_leg_power_model_w": pk.model_power,
            "force_limit_n": self.config.actuator.max_force_n,
            "force_saturated_ticks": pk.saturated_ticks,
            "fk_failures": pk.fk_failures,
            "stale_ticks": pk.stale_ticks,
            "faults": list(self.faults),
            "fault_records": [r.to_json() for r in self.fault_records],
            "events": list(self.events),
            "stopped_by": stopped_by,
            "exit_code": exit_code,
            "backend": self.backend.name,
            "clock": self.clock_name,
        }
        out["backend_summary"] = self.backend.summary()
        source_summary = getattr(self._source, "summary", None)
        if callable(source_summary):
            out["source"] = source_summary()
        return out
