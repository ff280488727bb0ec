"""The twin's servo model (sim.servo): its lag on a ramp, the smooth acceleration it makes
of a drive's linearly interpolated demand, resets, and refused settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.servo import Servo

PERIOD_S = 0.02  # SYNC period and PWM frame
CYCLE_S = 0.001  # the drives' cycle


def demand(t_s: float, setpoint: float) -> float:
    """What a CSP drive makes of setpoints c(kT): linear between SYNCs, one period behind."""
    k = math.floor(t_s / PERIOD_S + 1e-9)
    u = t_s / PERIOD_S - k
    c0 = 0.0 if k < 1 else setpoint * ((k - 1) * PERIOD_S) ** 2
    c1 = setpoint * (k * PERIOD_S) ** 2
    return c0 + (c1 - c0) * u


def run(servo: Servo, command: object, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Drive the servo one cycle at a time; its positions and velocities after each."""
    xs, vs = [], []
    for n in range(1, round(seconds / CYCLE_S) + 1):
        servo.finish(servo.plan(np.array([command(n * CYCLE_S)]), CYCLE_S))  # type: ignore[operator]
        xs.append(servo.x[0])
        vs.append(servo.v[0])
    return np.array(xs), np.array(vs)


@pytest.mark.parametrize(("average_s", "tau_s"), [(PERIOD_S, 0.01), (0.0, 0.01), (PERIOD_S, 0.0),
                                                  (0.0, 0.0)])
def test_a_ramp_lags_by_half_the_average_plus_tau(average_s: float, tau_s: float) -> None:
    speed = 0.05
    servo = Servo(np.zeros(1), tau_s, average_s)
    assert servo.latency_s == pytest.approx(average_s / 2 + tau_s)
    xs, vs = run(servo, lambda t: speed * t, 0.5)
    assert xs[-1] == pytest.approx(speed * (0.5 - servo.latency_s), abs=1e-9)
    assert vs[-1] == pytest.approx(speed, rel=1e-6)


def test_the_drives_demand_becomes_a_smooth_acceleration() -> None:
    # Setpoints of a constant acceleration: the drive's demand has the right mean
    # acceleration but all of it in impulses at the SYNCs.
    accel = 2.0
    half = accel / 2

    def ripple(average_s: float, tau_s: float) -> tuple[float, float]:
        _, vs = run(Servo(np.zeros(1), tau_s, average_s), lambda t: demand(t, half), 0.6)
        acc = np.diff(vs)[300:] / CYCLE_S  # settled
        return float(acc.min()), float(acc.max())

    lo, hi = ripple(PERIOD_S, 0.01)  # the twin's servo: averaged over one frame
    assert lo == pytest.approx(accel, rel=1e-3) and hi == pytest.approx(accel, rel=1e-3)
    lo, hi = ripple(0.0, 0.01)  # the position loop alone leaves a 50 Hz ripple
    assert lo < 0.5 * accel and hi > 1.5 * accel
    lo, hi = ripple(0.0, 0.0)  # the demand itself: still, then a jump at every SYNC
    assert lo == pytest.approx(0.0, abs=1e-6) and hi > 10 * accel


def test_the_loop_is_sampled_inside_a_cycle() -> None:
    servo = Servo(np.zeros(1), 0.01, PERIOD_S)
    run(servo, lambda t: 0.05 * t, 0.2)
    step = servo.plan(np.array([0.05 * (0.2 + CYCLE_S)]), CYCLE_S)
    inside = [servo.position_at(step, s)[0] for s in np.linspace(0.0, CYCLE_S, 5)]
    assert inside[0] == pytest.approx(servo.x[0], abs=1e-15)
    assert np.all(np.diff(inside) > 0)
    servo.finish(step)
    assert inside[-1] == pytest.approx(servo.x[0], abs=1e-15)


def test_reset_starts_afresh_where_the_leg_is() -> None:
    servo = Servo(np.zeros(2), 0.01, PERIOD_S)
    for n in range(1, 101):
        servo.finish(servo.plan(np.array([0.05 * n * CYCLE_S] * 2), CYCLE_S))
    servo.reset(np.array([True, False]), np.array([0.001, 0.0]))
    assert servo.x[0] == 0.001 and servo.v[0] == 0.0 and servo.v[1] > 0
    # Held where it was put: a command there leaves it there (no memory of the ramp).
    for _ in range(50):
        servo.finish(servo.plan(np.array([0.001, 0.006]), CYCLE_S))
    assert servo.x[0] == pytest.approx(0.001, abs=1e-12)


@pytest.mark.parametrize(("tau_s", "average_s"), [(-0.01, 0.02), (math.nan, 0.02), (0.01, -1.0),
                                                  (0.01, math.inf)])
def test_bad_settings_refused(tau_s: float, average_s: float) -> None:
    with pytest.raises(ValueError, match="servo"):
        Servo(np.zeros(1), tau_s, average_s)
