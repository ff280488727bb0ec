"""The servo command for a stroke position: motor angle, PWM pulse width, duty cycle.

The paper's linear-actuator function, done right: setpoints are absolute
positions, the pulse width is a linear map of the stroke (``min_pulse_us`` at
fully retracted, ``max_pulse_us`` at fully extended), and the PWM waveform is
computed in integer microseconds (the paper's ``i*T % T < high`` gate is
floating-point noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.config import ActuatorConfig, PwmConfig


@dataclass(frozen=True)
class ServoCommand:
    stroke_m: float
    motor_angle_deg: float  # screw angle from the retracted end
    pulse_us: float
    duty: float  # pulse / PWM period


def pulse_us(stroke_m: float, pwm: PwmConfig, act: ActuatorConfig) -> float:
    frac = stroke_m / act.stroke_m
    return pwm.min_pulse_us + (pwm.max_pulse_us - pwm.min_pulse_us) * frac


def stroke_from_pulse(pulse: float, pwm: PwmConfig, act: ActuatorConfig) -> float:
    return (pulse - pwm.min_pulse_us) / (pwm.max_pulse_us - pwm.min_pulse_us) * act.stroke_m


def motor_angle_deg(stroke_m: float, act: ActuatorConfig) -> float:
    """The lead screw advances ``lead_m`` per turn."""
    return stroke_m / act.lead_m * 360.0


def duty(pulse: float, pwm: PwmConfig) -> float:
    """The fraction of each PWM period the output is high."""
    return pulse * 1e-6 * pwm.frequency_hz


def servo_command(stroke_m: float, pwm: PwmConfig, act: ActuatorConfig) -> ServoCommand:
    p = pulse_us(stroke_m, pwm, act)
    return ServoCommand(stroke_m, motor_angle_deg(stroke_m, act), p, duty(p, pwm))


def pulses_us(strokes_m: list[float], pwm: PwmConfig, act: ActuatorConfig) -> tuple[float, ...]:
    span = (pwm.max_pulse_us - pwm.min_pulse_us) / act.stroke_m
    return tuple(pwm.min_pulse_us + span * s for s in strokes_m)


def pwm_level(t_us: int, pulse: float, pwm: PwmConfig) -> bool:
    """The PWM output at integer time ``t_us``: high for the first ``pulse`` µs of each period."""
    period_us = round(1e6 / pwm.frequency_hz)
    return (t_us % period_us) < math.floor(pulse + 0.5)
