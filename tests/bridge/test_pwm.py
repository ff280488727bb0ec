import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.config import Config
from hil.pwm import motor_angle_deg, pulse_us, pwm_level, servo_command, stroke_from_pulse


def test_pulse_spans_the_stroke(config: Config) -> None:
    pwm, act = config.pwm, config.actuator
    assert pulse_us(0.0, pwm, act) == 1000.0
    assert pulse_us(act.stroke_m, pwm, act) == pytest.approx(2000.0)
    assert pulse_us(act.stroke_m / 2, pwm, act) == pytest.approx(1500.0)


def test_servo_command_through_the_lead_screw(config: Config) -> None:
    cmd = servo_command(0.095, config.pwm, config.actuator)
    assert cmd.motor_angle_deg == pytest.approx(0.095 / 0.005 * 360.0)  # 19 turns
    assert cmd.duty == pytest.approx(1500e-6 * 50)
    assert motor_angle_deg(0.005, config.actuator) == pytest.approx(360.0)


@given(st.floats(0.0, 0.19))
def test_pulse_round_trip(stroke: float) -> None:
    from hil.config import load_config

    c = load_config()
    assert stroke_from_pulse(pulse_us(stroke, c.pwm, c.actuator), c.pwm, c.actuator) == pytest.approx(
        stroke, abs=1e-12)


@pytest.mark.parametrize("width", [1000.0, 1234.0, 1500.0, 1999.0])
def test_waveform_high_for_exactly_the_pulse(config: Config, width: float) -> None:
    # Every 20 ms frame is high for exactly `width` µs, in every frame (the paper's
    # float gate `i*T % T < high` is true or false pseudo-randomly instead).
    for frame in range(3):
        start = frame * 20_000
        high = sum(pwm_level(t, width, config.pwm) for t in range(start, start + 20_000))
        assert high == int(width)
        assert pwm_level(start, width, config.pwm)
        assert not pwm_level(start + int(width), width, config.pwm)
