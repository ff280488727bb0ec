"""The twin world and its backend: closure at home, lockstep time, overload, long holds,
snapshots, several twins per process, the bring-up errors."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from hil.backends import create_backend
from hil.backends.base import BackendOptions, Setpoint
from hil.config import Config
from hil.errors import BackendError, InputError
from hil.geometry import Platform
from hil.kinematics import inverse_kinematics
from hil.statics import MassModel, static_leg_forces
from hil.testing.twinruns import drive, rise_then, smoothstep
from sim.backend import SimBackend
from sim.twin import FORCE_UNKNOWN_BAND_M, STOP_CLEARANCE_M, Twin


def test_home_is_all_zero_and_closed(leg_config: Config, leg_platform: Platform) -> None:
    twin = Twin(leg_config, leg_platform)
    try:
        # Before any step: the frames were laid along the home legs.
        np.testing.assert_array_equal(twin.passive_angles_rad(), np.zeros(12))
        np.testing.assert_array_equal(twin.strokes_m(), np.zeros(6))
        np.testing.assert_allclose(twin.platform_pose(), np.zeros(6), atol=1e-12)
        assert twin.constraint_gap_m() <= 1e-12
        # Bullet's own link frames agree, to their single precision.
        np.testing.assert_allclose(twin.tip_positions_from_links_m(), twin.tip_positions_m(),
                                   atol=5e-8)
        # Held at home for a second: lifted to the stop clearance, closed, no drift.
        twin.set_targets(np.zeros(6))
        twin.step(1.0)
        np.testing.assert_allclose(twin.strokes_m(), STOP_CLEARANCE_M, atol=1e-9)
        assert twin.constraint_gap_m() <= 0.01e-3
        np.testing.assert_allclose(twin.tip_positions_from_links_m(), twin.tip_positions_m(),
                                   atol=5e-8)
        assert np.abs(twin.passive_angles_rad()).max() < 1e-4
        # Home is within a millimetre of the stop: its loads are reported unknown.
        assert not twin.forces_known().any()
        for stroke, known in ((0.9 * FORCE_UNKNOWN_BAND_M, False), (1.1 * FORCE_UNKNOWN_BAND_M, True),
                              (leg_config.actuator.stroke_m - 0.9 * FORCE_UNKNOWN_BAND_M, False)):
            twin.set_targets(np.full(6, stroke))
            twin.step(2.0)  # up to 0.1 m/s
            assert (twin.forces_known() == known).all(), stroke
    finally:
        twin.close()


def test_lockstep_simulated_time_is_command_time(leg_config: Config,
                                                 leg_platform: Platform) -> None:
    # 240 Hz: 4 whole steps of 1/240 s fit in a 20 ms tick, a 3.3 ms step lands
    # on the tick. 1 kHz: 20 whole steps per tick exactly.
    for hz, whole, short in ((240.0, 1000, 250), (1000.0, 5000, 0)):
        run = drive(leg_config, leg_platform, lambda t: leg_platform.neutral_pose
                    * smoothstep(t / 4.0), 5.0, physics_hz=hz)
        assert run.summary["short_steps"] == short
        assert run.summary["physics_steps"] == whole + short
        assert run.summary["sim_time_s"] == pytest.approx(5.0, abs=1e-12)
        commanded = np.arange(run.t_s.size) / leg_config.scheduler.rate_hz
        np.testing.assert_allclose(run.t_s, commanded, atol=1e-12)
        assert run.gap.max() <= 0.01e-3


def test_twin_alone_never_runs_ahead(leg_config: Config, leg_platform: Platform) -> None:
    twin = Twin(leg_config, leg_platform)
    try:
        for k in range(1, 51):
            twin.advance_to(k * 0.02)
            assert 0.0 <= k * 0.02 - twin.time_s < twin.dt_s
        assert twin.short_steps == 0
        assert twin.steps == 240
        assert twin.time_s == pytest.approx(1.0, abs=1e-12)
    finally:
        twin.close()


def test_overload_sags_and_is_reported(leg_config: Config, leg_platform: Platform) -> None:
    heavy = leg_config.replace("payload", payload_mass_kg=160.0)
    need = static_leg_forces(leg_platform, MassModel.from_config(heavy),
                             leg_platform.neutral_pose)[0]
    assert need.min() > heavy.actuator.max_force_n  # the premise: 250 N cannot hold it
    pose_fn, start = rise_then(leg_platform, lambda t: leg_platform.neutral_pose)
    run = drive(heavy, leg_platform, pose_fn, start + 1.0)
    s = run.summary
    assert s["saturated"] is True
    assert min(s["saturation_steps"]) > 0  # every leg, counted
    last = run.feedback[-1]
    assert last.status is not None and all(st == "saturated" for st in last.status)
    assert last.extra["saturated_legs"] == 6
    # The platform sags: it never gets near the commanded +100 mm.
    assert run.pose[-1][2] < 0.01
    assert max(s["max_tracking_error_m"]) > 0.05
    assert last.extra["tracking_error_m"] > 0.05
    # Pressed onto the stops, the leg loads are not the motor forces: unknown.
    assert last.forces_n is not None and all(f is None for f in last.forces_n)


def test_partial_overload_saturates_some_legs(leg_config: Config,
                                              leg_platform: Platform) -> None:
    # An off-centre payload that only the nearest legs cannot carry.
    heavy = leg_config.replace("payload", payload_mass_kg=60.0, com_offset_m=(0.15, 0.0, 0.05))
    need = static_leg_forces(leg_platform, MassModel.from_config(heavy),
                             leg_platform.neutral_pose)[0]
    over = need > heavy.actuator.max_force_n
    assert over.any() and not over.all()
    pose_fn, start = rise_then(leg_platform, lambda t: leg_platform.neutral_pose)
    run = drive(heavy, leg_platform, pose_fn, start + 1.0)
    sat = np.array(run.summary["saturation_steps"]) > 0
    assert sat[over].all()
    assert run.summary["saturated"] is True
    assert max(run.summary["max_tracking_error_m"]) > 1e-3


def test_sixty_second_hold_does_not_drift(leg_config: Config, leg_platform: Platform) -> None:
    pose_fn, start = rise_then(leg_platform, lambda t: leg_platform.neutral_pose)
    run = drive(leg_config, leg_platform, pose_fn, start + 60.0)
    assert run.summary["sim_time_s"] == pytest.approx(start + 60.0, abs=1 / 240)
    held = run.t_s >= start
    p = run.pose[held]
    drift = np.abs(p - p[0]).max(axis=0)
    assert drift[:3].max() < 1e-7  # m
    assert np.degrees(drift[3:]).max() < 1e-5
    assert run.gap[held].max() <= 0.01e-3
    f = np.array([run.forces[i] for i in np.flatnonzero(held)], dtype=np.float64)
    assert np.abs(f - f[0]).max() < 1e-3
    want = static_leg_forces(leg_platform, MassModel.from_config(leg_config),
                             leg_platform.neutral_pose)[0]
    np.testing.assert_allclose(f[-1], want, rtol=0.02)


def _png_size(path: Path) -> tuple[int, int, bytes]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    # Concatenated IDAT payloads, decompressed: every row is filter byte + RGB.
    pos, idat = 8, b""
    while pos < len(data):
        n = struct.unpack(">I", data[pos:pos + 4])[0]
        if data[pos + 4:pos + 8] == b"IDAT":
            idat += data[pos + 8:pos + 8 + n]
        pos += 12 + n
    return w, h, zlib.decompress(idat)


def test_snapshots_headless(tmp_path: Path, leg_config: Config,
                            leg_platform: Platform) -> None:
    cfg = leg_config.replace("sim", snapshot_width_px=160, snapshot_height_px=120)
    backend = SimBackend(cfg, leg_platform, BackendOptions(snapshot_dir=str(tmp_path)))
    with backend:
        backend.enable()
        for k in range(60):
            t = k / 50
            pose = leg_platform.neutral_pose * smoothstep(t)
            stroke = inverse_kinematics(leg_platform, pose)[0] - leg_platform.home_leg_m
            backend.write(Setpoint(t, tuple(stroke), (0.0,) * 6, (0.0,) * 6))
            backend.read(t)
        backend.disable()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["twin_end.png", "twin_start.png"]
    assert backend.summary()["snapshots"] == [str(tmp_path / "twin_start.png"),
                                              str(tmp_path / "twin_end.png")]
    w, h, raw = _png_size(tmp_path / "twin_end.png")
    assert (w, h) == (160, 120)
    assert len(raw) == h * (1 + 3 * w)
    pixels = np.frombuffer(raw, dtype=np.uint8).reshape(h, 1 + 3 * w)[:, 1:].reshape(h, w, 3)
    # Something was drawn: more than background, and the two states differ.
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 10
    _, _, raw0 = _png_size(tmp_path / "twin_start.png")
    assert raw0 != raw


def test_twins_are_independent(leg_config: Config, leg_platform: Platform) -> None:
    a = Twin(leg_config, leg_platform)
    b = Twin(leg_config, leg_platform)
    try:
        a.set_targets(np.full(6, 0.05))
        a.step(1.0)
        b.step(0.5)
        np.testing.assert_allclose(a.strokes_m(), 0.05, atol=1e-9)
        np.testing.assert_allclose(b.strokes_m(), STOP_CLEARANCE_M, atol=1e-9)
        assert a.time_s == pytest.approx(1.0) and b.time_s == pytest.approx(0.5)
    finally:
        a.close()
        b.close()
    a.close()  # idempotent


def test_twin_alone_follows_position_and_velocity(leg_config: Config,
                                                  leg_platform: Platform) -> None:
    # The --twin drives' way in: targets with a velocity, stepped by the caller.
    twin = Twin(leg_config, leg_platform, physics_hz=1000.0)
    try:
        twin.set_targets(np.full(6, 0.02))
        twin.advance_to(0.5)
        twin.set_targets(np.full(6, 0.02), np.full(6, 0.05))
        twin.step(0.4)
        np.testing.assert_allclose(twin.strokes_m(), 0.02 + 0.05 * 0.4, atol=1e-9)
        np.testing.assert_allclose(twin.velocities_m_s(), 0.05, atol=1e-9)
        assert twin.time_s == pytest.approx(0.9)
        assert twin.constraint_gap_m() <= 0.01e-3
        # Faster than the actuators can go: the speed limit holds and it shows.
        twin.reset_counters()
        twin.set_targets(twin.strokes_m(), np.full(6, 0.3))
        twin.step(0.2)
        assert np.abs(twin.velocities_m_s()).max() <= leg_config.actuator.max_speed_m_s + 1e-9
        assert twin.max_tracking_error_m.min() > 0.03
    finally:
        twin.close()


def test_backend_lifecycle_and_errors(leg_config: Config, leg_platform: Platform,
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    backend = create_backend("sim", leg_config, leg_platform, {"physics_hz": 1000})
    assert isinstance(backend, SimBackend)
    with pytest.raises(BackendError, match=r"^sim: enable in state closed$"):
        backend.enable()
    backend.connect()
    with pytest.raises(BackendError, match=r"^sim: write in state connected$"):
        backend.write(Setpoint(0.0, (0.0,) * 6, (0.0,) * 6, (0.0,) * 6))
    fb = backend.enable()
    assert fb.pose is not None and fb.forces_n is not None and "constraint_gap_m" in fb.extra
    with pytest.raises(BackendError, match="sim: a setpoint needs 6 finite strokes"):
        backend.write(Setpoint(0.0, (0.0,) * 5, (0.0,) * 6, (0.0,) * 6))
    backend.write(Setpoint(0.0, (0.01,) * 6, (0.0,) * 6, (0.0,) * 6))
    backend.write(Setpoint(0.02, (0.01,) * 6, (0.0,) * 6, (0.0,) * 6))
    with pytest.raises(BackendError, match="back"):
        backend.write(Setpoint(0.0, (0.01,) * 6, (0.0,) * 6, (0.0,) * 6))
    backend.disable()
    backend.close()
    backend.close()
    assert backend.summary()["physics_hz"] == 1000.0
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    gui = SimBackend(leg_config, leg_platform, BackendOptions(gui=True))
    with pytest.raises(BackendError, match="display"):
        gui.connect()
    gui.close()
    with pytest.raises(InputError, match=r"^sim option physics_hz='fast': must be a number > 0$"):
        SimBackend(leg_config, leg_platform, BackendOptions(physics_hz="fast"))
    with pytest.raises(InputError, match=r"^sim: unknown backend option 'channel'; allowed: clock, gui, "):
        SimBackend(leg_config, leg_platform, BackendOptions(channel="can0"))
    with pytest.raises(BackendError, match="physics rate"):
        SimBackend(leg_config, leg_platform, BackendOptions(physics_hz=10.0)).connect()


def test_massless_config_uses_and_reports_leg_floors(config: Config,
                                                     platform: Platform) -> None:
    # The shipped config has massless legs; the twin gives them a small floor
    # mass and says so, so statics against its own mass model still hold.
    twin = Twin(config, platform)
    try:
        assert twin.mass_model.cylinder_mass_kg > 0 and twin.mass_model.rod_mass_kg > 0
        pose = platform.neutral_pose
        twin.set_targets(inverse_kinematics(platform, pose)[0] - platform.home_leg_m)
        twin.step(2.0)  # a jump of 90 mm at the 0.1 m/s speed limit, then at rest
        own = static_leg_forces(platform, twin.mass_model, pose)[0]
        np.testing.assert_allclose(twin.forces_n(), own, rtol=1e-4)
        massless = static_leg_forces(platform, MassModel.from_config(config), pose)[0]
        np.testing.assert_allclose(twin.forces_n(), massless, rtol=0.01)
    finally:
        twin.close()


def test_twin_as_the_drives_plant(leg_config: Config, leg_platform: Platform) -> None:
    from firmware_proto.plant import Plant
    from sim.bullet import bullet as pb
    from sim.plant import TwinPlant

    twin = Twin(leg_config, leg_platform)
    try:
        plant = TwinPlant(twin)
        assert isinstance(plant, Plant) and plant.servo_input == "demand"
        target = inverse_kinematics(leg_platform, leg_platform.neutral_pose)[0] \
            - leg_platform.home_leg_m
        plant.set_targets([float(v) for v in target])
        # A drive's 1 ms cycle against 240 Hz physics: the short steps add up.
        for _ in range(1500):
            plant.step(0.001)
        assert twin.time_s == pytest.approx(1.5, abs=twin.dt_s)
        np.testing.assert_allclose(plant.positions_m(), target, atol=1e-9)
        want = static_leg_forces(leg_platform, MassModel.from_config(leg_config),
                                 leg_platform.neutral_pose)[0]
        np.testing.assert_allclose(plant.forces_n(), want, rtol=1e-3)
        assert plant.reading.forces_n == pytest.approx(plant.forces_n())
        # Unpowered legs (None) stay put under a top 250 N could not hold...
        pb.changeDynamics(twin.top_id, -1, mass=250.0, physicsClientId=twin._cid)
        plant.set_targets([None] * 6)
        plant.step(0.5)
        np.testing.assert_allclose(plant.positions_m(), target, atol=1e-7)
        heavy = min(plant.forces_n())
        assert heavy > 300.0
        assert not twin.saturated().any()
        # ... nor can driven ones lift it: they stall, and the self-locking screws hold
        # them where they are rather than let the top push them down.
        up = [float(v) + 0.005 for v in target]
        for _ in range(200):
            plant.set_targets(up)
            plant.step(0.001)
        assert (plant.stall_steps > 0).all() and plant.summary()["saturated"] is True
        np.testing.assert_allclose(plant.positions_m(), target, atol=1e-7)
        assert min(plant.forces_n()) == pytest.approx(heavy, rel=1e-3)
        # Light again, the load is within the motors' force: the legs move on.
        pb.changeDynamics(twin.top_id, -1, mass=34.0, physicsClientId=twin._cid)
        stalled = plant.stall_steps.copy()
        for _ in range(300):
            plant.set_targets(up)
            plant.step(0.001)
        np.testing.assert_allclose(plant.positions_m(), up, atol=1e-9)
        assert (plant.stall_steps - stalled).max() <= 1
        assert max(plant.forces_n()) < leg_config.actuator.max_force_n
    finally:
        twin.close()


def test_twin_plant_servo_follows_the_demand_smoothly(leg_config: Config,
                                                      leg_platform: Platform) -> None:
    # The drives' demand, linear between 50 Hz SYNCs, through the config's servo: the legs'
    # velocity never jumps, so the loads stay the statics plus a smooth inertial part.
    from sim.plant import TwinPlant

    twin = Twin(leg_config, leg_platform)
    try:
        plant = TwinPlant(twin, leg_config.actuator.time_constant_s, command_average_s=0.02)
        start = inverse_kinematics(leg_platform, leg_platform.neutral_pose)[0] \
            - leg_platform.home_leg_m
        plant.set_targets([float(v) for v in start])
        for _ in range(2000):
            plant.step(0.001)
        speeds: list[np.ndarray] = []
        for n in range(1, 1001):  # a 0.05 m/s ramp of every leg, at the drives' pace
            k = (n - 1) // 20
            demand = start + 0.05 * 0.02 * (k + ((n - 1) % 20 + 1) / 20)
            plant.set_targets([float(v) for v in demand])
            plant.step(0.001)
            speeds.append(twin.velocities_m_s())
        v = np.array(speeds)[500:]
        assert np.abs(v - 0.05).max() < 1e-6
        assert np.abs(plant.positions_m() - (demand - 0.05 * plant.latency_s)).max() < 1e-6
    finally:
        twin.close()
