"""The named flights of ``stewart-hil feed-sim``: phases, timing and magnitudes.

Each is a :class:`~hil.mavlink.flights.Profile` (pure data) flown by
:class:`~hil.mavlink.flights.Flight`; docs/mavlink.md tabulates them.
"""

from __future__ import annotations

from hil.mavlink.flights import Phase, Profile, Setpoint


def circuit_profile() -> Profile:
    """Standing start, take-off roll, rotation, climb, level-off, then turns both ways."""
    def air(bank_deg: float = 0.0, accel: float = 0.0) -> Setpoint:
        return Setpoint(accel_m_s2=accel, bank_deg=bank_deg, pitch_deg=2.0, turbulence=1.0)
    return Profile(
        "circuit",
        "standing start, take-off roll, rotation, climb, level-off, coordinated turns "
        "both ways; turbulence once airborne",
        initial=Setpoint(),
        phases=(
            Phase("standing", 8.0, Setpoint()),
            Phase("take-off roll", 12.0, Setpoint(accel_m_s2=2.5), ease_s=1.5),
            Phase("rotation", 3.0, Setpoint(accel_m_s2=1.0, pitch_deg=8.0, climb_m_s=2.0),
                  ease_s=2.5),
            Phase("climb", 25.0, Setpoint(accel_m_s2=0.3, pitch_deg=8.0, climb_m_s=4.0,
                                          turbulence=1.0), ease_s=4.0),
            Phase("level-off", 6.0, air(accel=0.5), ease_s=4.0),
            Phase("left turn", 14.0, air(-25.0), ease_s=4.0),
            Phase("wings level", 8.0, air(), ease_s=4.0),
            Phase("right turn", 14.0, air(25.0), ease_s=4.0),
            Phase("wings level", 8.0, air(), ease_s=4.0),
        ),
        speed_m_s=0.0,
        altitude_m=0.0,
        repeat_from=5,
    )


def turns_profile(*, speed_m_s: float = 50.0, bank_deg: float = 25.0,
                  turbulence: float = 1.0) -> Profile:
    """Alternating coordinated turns with a throttle pulse in each level leg, in turbulence."""
    def half(sign: float, side: str) -> tuple[Phase, ...]:
        def sp(accel: float = 0.0, bank: float = 0.0) -> Setpoint:
            return Setpoint(accel_m_s2=accel, bank_deg=bank, pitch_deg=2.0,
                            turbulence=turbulence)
        return (
            Phase(f"{side} turn", 10.0, sp(bank=sign * bank_deg), ease_s=4.0),
            Phase("wings level", 5.0, sp(), ease_s=4.0),
            # Speed up and back down again: the speed returns to where it was.
            Phase("surge", 3.0, sp(accel=1.5), ease_s=1.5),
            Phase("slow down", 3.0, sp(accel=-1.5), ease_s=1.5),
            Phase("steady", 3.0, sp(), ease_s=1.5),
        )
    return Profile(
        "turns",
        f"alternating coordinated ±{bank_deg:g}° turns at {speed_m_s:g} m/s, throttle pulses, "
        "turbulence",
        initial=Setpoint(pitch_deg=2.0, turbulence=turbulence),
        phases=(*half(1.0, "right"), *half(-1.0, "left")),
        speed_m_s=speed_m_s,
        altitude_m=300.0,
    )


def turbulence_profile() -> Profile:
    """Straight and level cruise in turbulence twice the circuit's."""
    cruise = Setpoint(pitch_deg=2.0, turbulence=2.0)
    return Profile("turbulence", "level cruise at 45 m/s in turbulence (level 2)",
                   initial=cruise, phases=(Phase("cruise", 60.0, cruise),), speed_m_s=45.0,
                   altitude_m=300.0)


PROFILES: dict[str, Profile] = {
    p.name: p for p in (circuit_profile(), turns_profile(), turbulence_profile())
}
