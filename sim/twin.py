"""The digital twin: the leg tree, the free platform and six point-to-point constraints.

Usable on its own (the virtual drives of ``--backend can --twin`` set its
targets and step it, through :class:`sim.plant.TwinPlant`) or behind
:class:`sim.backend.SimBackend`.

What makes the loop close exactly (measured, see docs/twin.md):

* the platform is its own body, joined to the rod tips by ``JOINT_POINT2POINT``
  constraints whose pivots are given in each body's centre-of-mass frame, with
  ``maxForce`` raised well above what the legs can push (the default lets go);
* the Dantzig LCP solver, which solves the constraints exactly rather than
  iterating towards them;
* every passive joint's default velocity motor switched off (left on, it is a
  friction that bends the platform and pins the forces);
* the time step at the physics rate, so simulated time is command time.

The actuators are position servos with gains 1/1: the motor drives the joint
velocity to ``v_target + (q_target − q)/dt`` within its force and speed limits,
so a target given for the start of a step with the secant velocity to the next
one lands exactly on the next target (an exact one-step servo when unsaturated).
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hil.config import Config
from hil.errors import BackendError
from hil.geometry import Platform
from hil.statics import MassModel
from sim.bullet import bullet as pb
from sim.bullet import quiet
from sim.png import write_png
from sim.urdf import build_urdf, write_urdf

Array = npt.NDArray[np.float64]
TargetFn = Callable[[float], Array]

# A leg counts as saturated in a step when its motor force is this close to the limit.
SATURATION_FRACTION = 0.99
_TIME_EPS = 1e-9
# A remainder shorter than this is float noise in the requested time, not a step.
_MIN_STEP_S = 1e-7
# Goals are kept this far off both stops. A motor holding a leg *on* a stop
# shares the load with the joint limit in whatever split Dantzig picks that
# step: forces jump by hundreds of newtons and the loop chatters open by up to
# 0.03 mm. Held 1 µm off the stop it is clean (measured); 10 µm leaves margin.
# So home (stroke 0, the bottom stop) is held 10 µm above the stop.
STOP_CLEARANCE_M = 1e-5
# Forces of a leg this close to either stop are reported unknown (None): a leg
# pushed onto the stop shares its load with the limit, and the rule is
# to keep a millimetre off the stops or say so. Home is in this band, so the
# loads at home are unknown; holds that check statics stand at neutral (+100 mm).
FORCE_UNKNOWN_BAND_M = 1e-3


def euler_from_matrix(r: Array, order: str) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of R for ``zyx`` (Rz·Ry·Rx) or ``xyz`` (Rx·Ry·Rz)."""
    if order == "zyx":
        pitch = math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))
        roll = math.atan2(float(r[2, 1]), float(r[2, 2]))
        yaw = math.atan2(float(r[1, 0]), float(r[0, 0]))
    else:
        pitch = math.asin(max(-1.0, min(1.0, float(r[0, 2]))))
        roll = math.atan2(-float(r[1, 2]), float(r[2, 2]))
        yaw = math.atan2(-float(r[0, 1]), float(r[0, 0]))
    return roll, pitch, yaw


def _matrix(quat: tuple[float, ...]) -> Array:
    x, y, z, w = quat
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


class Twin:
    """One PyBullet world holding the platform; several may exist in one process."""

    def __init__(
        self,
        config: Config,
        platform: Platform,
        *,
        physics_hz: float | None = None,
        gui: bool = False,
        urdf_dir: str | Path | None = None,
    ) -> None:
        self.config = config
        self.platform = platform
        self.physics_hz = float(physics_hz if physics_hz is not None else config.sim.physics_hz)
        if not 60.0 <= self.physics_hz <= 10000.0:
            raise BackendError(f"physics rate {self.physics_hz:g} Hz outside 60 … 10000 Hz")
        self.dt_s = 1.0 / self.physics_hz
        self.steps = 0  # all physics steps taken
        self.short_steps = 0  # of which shortened to land on a requested time
        # Time is an anchor plus whole steps since, so it never drifts; the anchor
        # moves only when a shortened step lands exactly on a requested time.
        self._anchor_s = 0.0
        self._since_anchor = 0
        act = config.actuator
        self.max_force_n = act.max_force_n
        self.max_speed_m_s = act.max_speed_m_s
        self.stroke_m = act.stroke_m
        # Within this band of a stop the leg may be on it: the limit may carry part
        # of the load, so the motor force is not known to be the leg's load.
        self.stop_band_m = FORCE_UNKNOWN_BAND_M
        self.model = build_urdf(config, platform)
        self._leg_origin = np.stack([f.origin_m for f in self.model.frames])
        self._leg_rot = np.stack([f.rotation for f in self.model.frames])
        self.mass_model: MassModel = self.model.mass_model
        self._cid = -1
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if urdf_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="stewart-twin-")
            urdf_dir = self._tmp.name
        self.legs_urdf, self.top_urdf = write_urdf(self.model, urdf_dir)
        try:
            self._connect(gui)
            self._build()
        except BaseException:
            self.close()
            raise
        self._target = np.zeros(6)
        self._target_vel = np.zeros(6)
        self._target_t = 0.0
        self._requested_s = 0.0
        self._locked = np.zeros(6, dtype=bool)
        self._force_limit = np.full(6, self.max_force_n)
        self._q = np.zeros(6)
        self._qd = np.zeros(6)
        self._f = np.zeros(6)
        self._last_goal = np.zeros(6)
        self.saturation_steps = np.zeros(6, dtype=np.int64)
        self.max_tracking_error_m = np.zeros(6)
        self._read_joints()

    # -- bring-up ---------------------------------------------------------------

    def _connect(self, gui: bool) -> None:
        if gui:
            if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
                raise BackendError("--gui needs a display (DISPLAY is not set); run headless")
            with quiet():
                self._cid = pb.connect(pb.GUI)
        else:
            with quiet():
                self._cid = pb.connect(pb.DIRECT)
        if self._cid < 0:
            raise BackendError("pybullet could not open a physics server")
        c = self._cid
        with quiet():
            pb.setPhysicsEngineParameter(
                fixedTimeStep=self.dt_s,
                numSubSteps=0,
                constraintSolverType=pb.CONSTRAINT_SOLVER_LCP_DANTZIG,
                physicsClientId=c,
            )
        pb.setGravity(0.0, 0.0, -self.config.payload.gravity_m_s2, physicsClientId=c)
        if gui:
            pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=c)
            pb.resetDebugVisualizerCamera(0.9, 35.0, -25.0, [0, 0, 0.2], physicsClientId=c)

    def _build(self) -> None:
        c = self._cid
        flags = pb.URDF_USE_INERTIA_FROM_FILE
        with quiet():
            self.legs_id = pb.loadURDF(
                str(self.legs_urdf), useFixedBase=True, flags=flags, physicsClientId=c
            )
            self.top_id = pb.loadURDF(
                str(self.top_urdf),
                basePosition=[0.0, 0.0, self.platform.home_height_m],
                flags=flags,
                physicsClientId=c,
            )
        names = {
            pb.getJointInfo(self.legs_id, j, physicsClientId=c)[1].decode(): j
            for j in range(pb.getNumJoints(self.legs_id, physicsClientId=c))
        }
        try:
            self.actuators = [names[f"leg{i + 1}_actuator"] for i in range(6)]
            self.passive = [names[f"leg{i + 1}_u{k}"] for i in range(6) for k in (1, 2)]
            self.tips = [names[f"leg{i + 1}_tip_joint"] for i in range(6)]
        except KeyError as exc:
            raise BackendError(f"twin URDF lacks joint {exc}") from None
        for body in (self.legs_id, self.top_id):
            for link in range(-1, pb.getNumJoints(body, physicsClientId=c)):
                # Bullet's default 0.04 velocity damping is a drag no real leg has.
                pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0,
                                  physicsClientId=c)
        for j in self.passive:
            pb.setJointMotorControl2(self.legs_id, j, pb.VELOCITY_CONTROL, force=0.0,
                                     physicsClientId=c)
        # The top's URDF frame is the platform frame; Bullet reports its centre of mass.
        info = pb.getDynamicsInfo(self.top_id, -1, physicsClientId=c)
        self._top_com = np.asarray(info[3], dtype=np.float64)
        self._top_com_rot = _matrix(info[4])
        plat_in_com = (self.platform.plat - self._top_com) @ self._top_com_rot
        self.constraints: list[int] = []
        for i in range(6):
            rod = self.actuators[i]
            rod_com = np.asarray(
                pb.getDynamicsInfo(self.legs_id, rod, physicsClientId=c)[3], dtype=np.float64
            )
            tip = np.array([0.0, 0.0, float(self.model.home_leg_m[i])]) - rod_com
            cid = pb.createConstraint(
                self.legs_id, rod, self.top_id, -1, pb.JOINT_POINT2POINT, [0.0, 0.0, 0.0],
                tip.tolist(), plat_in_com[i].tolist(), physicsClientId=c,
            )
            pb.changeConstraint(cid, maxForce=self.config.sim.constraint_max_force_n,
                                physicsClientId=c)
            self.constraints.append(cid)

    # -- commanding and stepping ------------------------------------------------

    def set_targets(
        self,
        stroke_m: Array,
        velocity_m_s: Array | None = None,
        *,
        locked: npt.NDArray[np.bool_] | None = None,
    ) -> None:
        """Hold these stroke targets from now, moving on at ``velocity_m_s`` if given.

        Goals are kept :data:`STOP_CLEARANCE_M` inside the stroke (see there).
        ``locked`` legs are not driven (unpowered, or stalled against a load the
        motor cannot push): the self-locking screw holds them where they are
        whatever the load (their stroke target is ignored; a goal function given
        to :meth:`advance_to` must hold them too), and they never count as
        saturated.
        """
        s = np.asarray(stroke_m, dtype=np.float64).reshape(6)
        v = np.zeros(6) if velocity_m_s is None else np.asarray(velocity_m_s, np.float64)
        v = v.reshape(6)
        if not (np.isfinite(s).all() and np.isfinite(v).all()):
            raise BackendError("twin targets must be finite")
        lock = np.zeros(6, dtype=bool) if locked is None else np.asarray(locked, bool).reshape(6)
        self._target = np.where(lock, self._q, s)
        self._target_vel = np.where(lock, 0.0, v)
        self._target_t = self.time_s
        self._locked = lock
        # A screw that does not back-drive holds like the loop's own joints do.
        self._force_limit = np.where(lock, self.config.sim.constraint_max_force_n,
                                     self.max_force_n)

    def _held_target(self, t_s: float) -> Array:
        out: Array = self._target + self._target_vel * (t_s - self._target_t)
        return out

    def _step_once(self, goal_now: Array, goal_next: Array, h: float) -> None:
        c = self._cid
        lo, hi = STOP_CLEARANCE_M, self.stroke_m - STOP_CLEARANCE_M
        pos = np.clip(goal_now, lo, hi)
        nxt = np.clip(goal_next, lo, hi)
        vel = (nxt - pos) / h
        if h != self.dt_s:
            # Before the motors: pybullet turns their force limit into an impulse
            # limit with the time step in force when they are set.
            pb.setPhysicsEngineParameter(fixedTimeStep=h, physicsClientId=c)
        for i, j in enumerate(self.actuators):
            pb.setJointMotorControl2(
                self.legs_id, j, pb.POSITION_CONTROL,
                targetPosition=float(pos[i]), targetVelocity=float(vel[i]),
                positionGain=1.0, velocityGain=1.0,
                force=float(self._force_limit[i]), maxVelocity=self.max_speed_m_s,
                physicsClientId=c,
            )
        pb.stepSimulation(physicsClientId=c)
        # Bullet turns the motor's impulse into a force with the time step in
        # force when asked, so read before putting the normal step back.
        self._read_joints()
        if h != self.dt_s:
            pb.setPhysicsEngineParameter(fixedTimeStep=self.dt_s, physicsClientId=c)
        self.steps += 1
        self._last_goal = nxt
        err = np.abs(self._q - nxt)
        np.maximum(self.max_tracking_error_m, err, out=self.max_tracking_error_m)
        self.saturation_steps += self.saturated()

    def _read_joints(self) -> None:
        states = pb.getJointStates(self.legs_id, self.actuators, physicsClientId=self._cid)
        self._q = np.array([s[0] for s in states])
        self._qd = np.array([s[1] for s in states])
        self._f = np.array([s[3] for s in states])

    def advance_to(self, t_s: float, targets: TargetFn | None = None, *,
                   exact: bool = False) -> int:
        """Step the physics up to ``t_s``; return the steps taken.

        ``targets(t)`` gives the stroke goal at any physics time t; without it the
        targets from :meth:`set_targets` are held (moving at their velocity).
        Whole steps are taken while they fit, so the clock never runs ahead of
        ``t_s``; with ``exact`` one shortened step then lands on ``t_s`` itself
        (the backend does this so every reading is at its tick's time).
        """
        goal = self._held_target if targets is None else targets
        self._requested_s = max(self._requested_s, t_s)
        n = 0
        t0 = self.time_s
        now: Array | None = None
        while t0 + self.dt_s <= t_s + _TIME_EPS:
            if now is None:
                now = goal(t0)
            t1 = t0 + self.dt_s
            nxt = goal(t1)
            self._step_once(now, nxt, self.dt_s)
            self._since_anchor += 1
            # This step's end is the next one's start: evaluate each time once.
            now = nxt
            t0 = self.time_s
            n += 1
        rest = t_s - t0
        if exact and rest > _MIN_STEP_S:
            self._step_once(goal(t0) if now is None else now, goal(t_s), rest)
            self._anchor_s = t_s
            self._since_anchor = 0
            self.short_steps += 1
            n += 1
        return n

    def step(self, dt_s: float) -> int:
        """Advance the requested time by ``dt_s`` with the held targets.

        Whole physics steps are taken as they fit, so many calls shorter than a
        step (a drive's 1 ms cycle against 240 Hz physics) still add up.
        """
        return self.advance_to(self._requested_s + dt_s)

    # -- read-backs ---------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """Simulated time (s)."""
        return self._anchor_s + self._since_anchor * self.dt_s

    def strokes_m(self) -> Array:
        return self._q.copy()

    def velocities_m_s(self) -> Array:
        return self._qd.copy()

    def forces_n(self) -> Array:
        """Motor force per leg (N, + pushes the leg longer), as applied in the last step.

        Near a stop this is only the motor's share: see :meth:`forces_known`.
        """
        return self._f.copy()

    def forces_known(self) -> npt.NDArray[np.bool_]:
        """Per leg: False within :data:`FORCE_UNKNOWN_BAND_M` of a stop, where the load
        may be shared with the stop and is not known to be the motor force."""
        band = self.stop_band_m
        known: npt.NDArray[np.bool_] = (self._q >= band) & (self._q <= self.stroke_m - band)
        return known

    def goals_m(self) -> Array:
        """The stroke goal the last step aimed at (clipped to the stroke)."""
        return self._last_goal.copy()

    def saturated(self) -> npt.NDArray[np.bool_]:
        """Per leg: driven and at its force limit in the last step."""
        out: npt.NDArray[np.bool_] = (
            np.abs(self._f) >= SATURATION_FRACTION * self.max_force_n
        ) & ~self._locked
        return out

    def platform_frame(self) -> tuple[Array, Array]:
        """Position (3,) and rotation (3, 3) of the platform frame, from the body itself."""
        pos, orn = pb.getBasePositionAndOrientation(self.top_id, physicsClientId=self._cid)
        r_com = _matrix(orn)
        r = r_com @ self._top_com_rot.T
        p = np.asarray(pos, dtype=np.float64) - r @ self._top_com
        return p, r

    def platform_pose(self) -> Array:
        """(x, y, z, roll, pitch, yaw) of the platform body, translation from home."""
        p, r = self.platform_frame()
        roll, pitch, yaw = euler_from_matrix(r, self.platform.euler)
        return np.array([p[0], p[1], p[2] - self.platform.home_height_m, roll, pitch, yaw])

    def tip_positions_m(self) -> Array:
        """(6, 3) world positions of the rod tips (the platform joint centres).

        Computed from the joint coordinates along the URDF's own chain (base
        anchor, leg frame, Rx(u1)·Ry(u2), length along z): Bullet's link states
        come back in single precision, 10 nm at this size, coarser than the gaps
        worth seeing.
        """
        ang = self.passive_angles_rad().reshape(6, 2)
        a, b = ang[:, 0], ang[:, 1]
        # Rx(a)·Ry(b)·z, in each leg's home frame.
        d = np.stack([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)], axis=1)
        length = self.model.home_leg_m + self._q
        out: Array = self._leg_origin + np.einsum("nij,nj->ni", self._leg_rot, d) * length[:, None]
        return out

    def tip_positions_from_links_m(self) -> Array:
        """The same tips as Bullet's link states report them (single precision)."""
        states = pb.getLinkStates(
            self.legs_id, self.tips, computeForwardKinematics=1, physicsClientId=self._cid
        )
        return np.array([s[4] for s in states], dtype=np.float64)

    def anchor_positions_m(self) -> Array:
        """(6, 3) world positions of the platform anchors on the platform body."""
        p, r = self.platform_frame()
        out: Array = p + self.platform.plat @ r.T
        return out

    def constraint_gaps_m(self) -> Array:
        """(6,) distance between each rod tip and its platform anchor."""
        out: Array = np.linalg.norm(self.tip_positions_m() - self.anchor_positions_m(), axis=1)
        return out

    def constraint_gap_m(self) -> float:
        return float(self.constraint_gaps_m().max())

    def passive_angles_rad(self) -> Array:
        """(12,) universal-joint angles, legs in order, two per leg."""
        states = pb.getJointStates(self.legs_id, self.passive, physicsClientId=self._cid)
        return np.array([s[0] for s in states], dtype=np.float64)

    def reset_counters(self) -> None:
        self.saturation_steps[:] = 0
        self.max_tracking_error_m[:] = 0.0

    # -- pictures and teardown ------------------------------------------------------

    def snapshot_rgb(self) -> npt.NDArray[np.uint8]:
        """An (H, W, 3) picture of the platform from the software renderer."""
        w, h = self.config.sim.snapshot_width_px, self.config.sim.snapshot_height_px
        c = self._cid
        view = pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[0.0, 0.0, 0.5 * self.platform.home_height_m],
            distance=1.1, yaw=35.0, pitch=-22.0, roll=0.0, upAxisIndex=2, physicsClientId=c,
        )
        proj = pb.computeProjectionMatrixFOV(
            fov=45.0, aspect=w / h, nearVal=0.05, farVal=5.0, physicsClientId=c
        )
        img = pb.getCameraImage(
            w, h, viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER,
            physicsClientId=c,
        )
        rgba = np.asarray(img[2], dtype=np.uint8).reshape(h, w, 4)
        return np.ascontiguousarray(rgba[:, :, :3])

    def snapshot(self, path: str | Path) -> Path:
        """Write a PNG picture of the present state."""
        return write_png(path, self.snapshot_rgb())

    def snapshot_in(self, directory: Path, tag: str, who: str) -> str:
        """``twin_<tag>.png`` in ``directory``, its path; a failed write is ``who``'s error."""
        path = directory / f"twin_{tag}.png"
        try:
            self.snapshot(path)
        except OSError as exc:
            raise BackendError(f"{who}: cannot write the twin snapshot {path}: {exc.strerror}") from None
        return str(path)

    def figures(self) -> dict[str, Any]:
        """The physics' running figures, under the summary keys of both backends it serves."""
        sat = self.saturation_steps
        return {
            "physics_hz": self.physics_hz,
            "physics_steps": self.steps,
            "short_steps": self.short_steps,
            "sim_time_s": self.time_s,
            "max_tracking_error_m": [float(v) for v in self.max_tracking_error_m],
            "saturation_steps": [int(v) for v in sat],
            "saturation_s": [float(v) * self.dt_s for v in sat],
        }

    @property
    def connected(self) -> bool:
        return self._cid >= 0

    def close(self) -> None:
        """Disconnect and remove the generated URDF (if it was temporary); idempotent."""
        if self._cid >= 0:
            try:
                with quiet():
                    pb.disconnect(physicsClientId=self._cid)
            finally:
                self._cid = -1
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
