"""Shaping 50 Hz commands to the physics rate: latency, causality, smoothness, holds."""

from __future__ import annotations

import numpy as np
import pytest

from hil.errors import BackendError
from sim.shaping import LATENCY_PERIODS, CommandShaper

T = 0.02


def feed(shaper: CommandShaper, fn: object, upto: int) -> None:
    for k in range(upto + 1):
        shaper.add(k * T, np.full(6, fn(k * T)))  # type: ignore[operator]


@pytest.mark.parametrize("mode", ["bspline", "linear", "hold"])
def test_ramp_comes_out_delayed_by_the_documented_latency(mode: str) -> None:
    s = CommandShaper(T, mode, np.zeros(6))  # type: ignore[arg-type]
    assert s.latency_s == pytest.approx(LATENCY_PERIODS[mode] * T)
    ramp = 0.05  # m/s, starting well after the seed so the history is all ramp
    feed(s, lambda t: ramp * t, 200)
    for t in np.arange(1.0, 3.9, 1 / 240):
        got = s.evaluate(float(t))[0]
        want = ramp * (t - s.latency_s)
        if mode == "hold":
            # Each sample from its own time on: the lag runs from 0 to one period.
            assert got == pytest.approx(ramp * np.floor(t / T + 1e-9) * T, abs=1e-12)
            assert -1e-12 <= ramp * t - got < ramp * T
        else:
            assert got == pytest.approx(want, abs=1e-12)


def test_bspline_bias_is_t_squared_over_six_times_acceleration() -> None:
    s = CommandShaper(T, "bspline", np.zeros(6))
    a = 0.8
    feed(s, lambda t: 0.5 * a * t * t, 300)
    for t in (2.0, 3.3, 4.71):
        want = 0.5 * a * (t - 2 * T) ** 2 + T * T / 6 * a
        assert s.evaluate(t)[0] == pytest.approx(want, abs=1e-12)


def test_a_sample_is_not_used_before_its_time() -> None:
    s = CommandShaper(T, "linear", np.zeros(6))
    for k in range(10):
        s.add(k * T, np.zeros(6))
    before = s.evaluate(9 * T + 0.5 * T)
    s.add(10 * T, np.full(6, 1.0))
    # Times before t_10 give the same value whether or not sample 10 exists.
    np.testing.assert_array_equal(s.evaluate(9 * T + 0.5 * T), before)
    assert s.evaluate(10 * T + 0.5 * T)[0] == pytest.approx(0.5)


def test_bspline_is_c2_across_samples() -> None:
    rng = np.random.default_rng(1)
    s = CommandShaper(T, "bspline", np.zeros(6))
    for k in range(40):
        s.add(k * T, np.full(6, rng.uniform(-0.01, 0.01)))
    h = 1e-5
    for k in range(5, 35):
        t = k * T

        def f(x: float) -> float:
            return float(s.evaluate(x)[0])

        # One-sided first and second differences agree on both sides of a knot.
        d1l = (f(t) - f(t - h)) / h
        d1r = (f(t + h) - f(t)) / h
        d2l = (f(t) - 2 * f(t - h) + f(t - 2 * h)) / h**2
        d2r = (f(t + 2 * h) - 2 * f(t + h) + f(t)) / h**2
        assert d1l == pytest.approx(d1r, abs=1e-3)
        assert d2l == pytest.approx(d2r, abs=0.5)


def test_output_starts_at_the_seed_and_settles_on_the_last_command() -> None:
    seed = np.linspace(0.01, 0.06, 6)
    s = CommandShaper(T, "bspline", seed)
    np.testing.assert_allclose(s.evaluate(0.0), seed)
    s.add(0.0, seed + 0.01)
    s.add(T, seed + 0.02)
    # Commands stop: the last one repeats, and the output comes to rest on it.
    np.testing.assert_allclose(s.evaluate(10 * T), seed + 0.02, atol=1e-15)


def test_skipped_ticks_hold_the_previous_sample() -> None:
    s = CommandShaper(T, "linear", np.zeros(6))
    s.add(0.0, np.full(6, 1.0))
    s.add(5 * T, np.full(6, 2.0))  # ticks 1 … 4 missing
    assert s.evaluate(3 * T)[0] == pytest.approx(1.0)
    assert s.evaluate(5.5 * T)[0] == pytest.approx(1.5)


def test_refuses_times_off_the_grid_or_going_back() -> None:
    s = CommandShaper(T, "bspline", np.zeros(6))
    s.add(0.0, np.zeros(6))
    s.add(T, np.zeros(6))
    with pytest.raises(BackendError, match="off the"):
        s.add(1.5 * T, np.zeros(6))
    with pytest.raises(BackendError, match="back"):
        s.add(0.0, np.zeros(6))
    with pytest.raises(BackendError, match="interpolation"):
        CommandShaper(T, "cubic", np.zeros(6))  # type: ignore[arg-type]


def test_history_stays_bounded() -> None:
    s = CommandShaper(T, "bspline", np.zeros(6))
    for k in range(5000):
        s.add(k * T, np.full(6, float(k)))
        s.evaluate((k - 1) * T)
    assert len(s._samples) < 40
