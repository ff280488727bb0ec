"""Bring-up against six virtual drives on the virtual bus: what each drive ends up
configured to (read from the drive itself, not from the master), the 402 walk,
a fault reset at enable, and the refusals before anything moves."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can
import pytest

from firmware_proto import Frame, LeadScrewPlant, Nmt, State402
from hil.backends.base import Setpoint
from hil.canmaster import frames
from hil.canmaster.backend import CanBackend
from hil.cli import main
from hil.config import Config
from hil.errors import EXIT_USAGE, BackendError, InputError
from hil.testing.injectors import DriveBusTap

START = (0.030, 0.031, 0.032, 0.033, 0.034, 0.035)


def test_bringup_configures_every_drive(backend_factory: Callable[..., CanBackend]) -> None:
    b = backend_factory(start_stroke_m=START)
    b.connect()
    for i, (n, d) in enumerate(b.group.drives.items()):
        core = d.core
        want = {
            (0x1017, 0): 100,  # heartbeat producer, ms
            (0x1016, 1): (127 << 16) | 350,  # consumer of the master's heartbeat, 350 ms
            (0x1400, 1): 0x200 + n, (0x1400, 2): 1,
            (0x1600, 0): 2, (0x1600, 1): 0x60400010, (0x1600, 2): 0x607A0020,
            (0x1800, 1): 0x180 + n, (0x1800, 2): 1, (0x1800, 3): 0, (0x1800, 5): 0,
            (0x1A00, 0): 2, (0x1A00, 1): 0x60410010, (0x1A00, 2): 0x60640020,
            (0x60C2, 1): 20, (0x60C2, 2): 0xFD,  # 20 x 10^-3 s: the 50 Hz tick, whole ms at index -3
            (0x607D, 1): 0, (0x607D, 2): 190_000,  # the stroke, 1 count = 1 um
            (0x6065, 0): 5000, (0x6066, 0): 50,  # following error: 5 mm for 50 ms
            (0x605A, 0): 6, (0x6060, 0): 8, (0x6061, 0): 8,
            (0x2000, 0): 1000, (0x2001, 0): 2000, (0x2002, 0): 5000, (0x2003, 0): 190_000,
            (0x607A, 0): round(START[i] * 1e6),  # target = actual before enabling
        }
        got = {key: core.read(*key) for key in want}
        assert got == want, f"node {n}"
        assert core.nmt_state is Nmt.OPERATIONAL
        assert core.state is State402.SWITCH_ON_DISABLED
    s = b.summary()
    assert s["device_types"] == {str(n): "0x00020192" for n in range(1, 7)}
    assert s["lockstep"] is True and s["drives"] == "inprocess"


def test_enable_walks_to_operation_enabled_and_holds(backend_factory: Callable[..., CanBackend]) -> None:
    b = backend_factory(start_stroke_m=START)
    b.connect()
    fb = b.enable()
    assert fb.stroke_m == pytest.approx(START, abs=1e-6)
    assert fb.status == ("OPERATION ENABLED",) * 6
    for d in b.group.drives.values():
        assert d.state is State402.OPERATION_ENABLED
        assert d.core.statusword & 0x1000  # following the command
    # Nothing moved while enabling and ramping in (but for the 1 ns PWM step: 0.19 um).
    assert b.plant.positions_m() == pytest.approx(list(START), abs=1e-6)
    s = b.summary()
    # 3 transitions, then ramp_in_s = 0.1 s at 50 Hz.
    assert s["syncs_sent"] == 3 + 5 and s["rpdos_sent"] == 6 * 8 and s["tpdos_received"] == 6 * 8


def test_fault_at_enable_is_reset(backend_factory: Callable[..., CanBackend]) -> None:
    b = backend_factory(start_stroke_m=START)
    b.connect()
    # Drive 3 enabled by someone else with a stale target (0 against 32 mm): it faults.
    for cw in (0x06, 0x07, 0x0F):
        b.group.deliver(Frame(0x203, frames.rpdo1(3, cw, 0).data))
        b.group.deliver(Frame(0x080))
    b.group.step(0.002)
    assert b.group.drives[3].state is State402.FAULT
    b.enable()
    assert all(d.state is State402.OPERATION_ENABLED for d in b.group.drives.values())
    want = "node 3 in FAULT at enable (0x8611 following error: target not at the actual position"
    assert any(want in e for e in b.summary()["events"])


def test_missing_node_fails_bringup(config: Config, backend_factory: Callable[..., CanBackend]) -> None:
    def wrap(bus: can.BusABC) -> Any:
        lossy = DriveBusTap(bus)
        lossy.drop = lambda m: (m.arbitration_id & 0x7F) == 6
        return lossy

    b = backend_factory(config.replace("can", bootup_timeout_s=0.3), drive_bus_wrap=wrap)
    with pytest.raises(BackendError, match=r"no boot-up from node\(s\) 6 within 0.3 s"):
        b.connect()


def test_rate_over_the_bus_budget_is_refused(backend_factory: Callable[..., CanBackend],
                                             channel: str, capsys: pytest.CaptureFixture[str]) -> None:
    b = backend_factory(rate_hz=500.0)
    with pytest.raises(InputError) as err:
        b.connect()
    text = str(err.value)
    assert "500 Hz needs 72.2 % of 1000 kbit/s" in text and "at most 485 Hz" in text
    assert b.group is None  # refused before anything was started
    code = main(["run", "test2", "--backend", "can", "--clock", "sim", "--rate", "500",
                 "--channel", channel, "--quiet"])
    assert code == EXIT_USAGE
    cap = capsys.readouterr()
    # One line on stderr, as for any bad input: no summary table of a run that never ticked.
    assert cap.out == ""
    assert cap.err.startswith("stewart-hil run: can: rate refused: 500 Hz needs 72.2 %")
    assert cap.err.count("\n") == 1
    # 125 kbit/s: 50 Hz is fine (61 %), 60 Hz is not.
    assert backend_factory(bitrate=125_000).budget().ok
    assert not backend_factory(bitrate=125_000, rate_hz=60.0).budget().ok


def test_rate_too_slow_for_the_following_window(backend_factory: Callable[..., CanBackend]) -> None:
    with pytest.raises(InputError, match=r"moves 20\.0 mm per tick at 5 Hz, not less than the following"):
        backend_factory(rate_hz=5.0).connect()


@pytest.mark.parametrize(("options", "needle"), [
    ({"twin": True, "gui": True, "drives": "external", "interface": "udp_multicast",
      "clock": "wall"}, "with --drives external it runs in the drives'"),
    ({"twin": True, "snapshot_dir": "x", "drives": "external", "interface": "udp_multicast",
      "clock": "wall"}, "with --drives external it runs in the drives'"),
    ({"drives": "external", "interface": "udp_multicast"}, "--clock sim steps the drives"),
    ({"drives": "external", "clock": "wall"}, "virtual interface is in-process only"),
    ({"drives": "elsewhere"}, "must be inprocess or external"),
])
def test_inconsistent_options(backend_factory: Callable[..., CanBackend], options: dict[str, Any],
                              needle: str) -> None:
    with pytest.raises(InputError, match=needle):
        backend_factory(**options)


def test_external_drives_moving_the_twin_lag_as_the_twin_does(
        backend_factory: Callable[..., CanBackend], config: Config) -> None:
    # The master cannot see what external drives move; --twin tells it, for the legs' lag.
    ext = {"drives": "external", "interface": "udp_multicast", "clock": "wall"}
    twin = backend_factory(twin=True, **ext).latency_s(0.02)
    # The same as the in-process twin's, read from the plant once it is built.
    local = backend_factory(twin=True)
    local.connect()
    assert local.plant is not None and local.plant.servo_input == "demand"
    assert twin == pytest.approx(local.latency_s(0.02))
    assert twin == pytest.approx(0.02 + config.actuator.time_constant_s
                                 + 0.5 / config.pwm.frequency_hz + 0.5 / config.sim.physics_hz)
    # Without it: the lead-screw servo's, which waits for the 50 Hz frame.
    assert backend_factory(**ext).latency_s(0.02) == pytest.approx(
        backend_factory().latency_s(0.02))
    assert backend_factory(**ext).latency_s(0.02) > twin


def test_plant_left_unmoved_when_unpowered(backend_factory: Callable[..., CanBackend]) -> None:
    plant = LeadScrewPlant(6, initial_m=list(START))
    b = backend_factory(plant=plant)
    b.connect()
    b.enable()
    b.disable()
    assert plant.positions_m() == pytest.approx(list(START), abs=1e-6)
    for d in b.group.drives.values():
        assert d.state is State402.SWITCH_ON_DISABLED and d.core.pulse_ns == 0


class _ShowsStatusword:
    """Around the drives' bus: node 3's TPDOs carry a fixed statusword, as from a drive
    that cannot (or will not say it does) leave a state, whatever it is told."""

    def __init__(self, inner: can.BusABC, word: int) -> None:
        self.inner, self.word = inner, word

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == 0x183:
            data = bytearray(msg.data)
            data[0:2] = self.word.to_bytes(2, "little")
            msg = can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False)
        self.inner.send(msg, timeout)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


@pytest.mark.parametrize(("word", "message"), [
    (0x0008, "can: node 3 stays in FAULT after fault reset: statusword 0x0008"),
    (0x0040, "can: not OPERATION ENABLED: no state change within 5 s ([can] state_timeout_s): "
             "node 3: SWITCH ON DISABLED"),
    (0x0027, "can: after enable, not following the command (statusword bit 12): node 3 0x0027"),
])
def test_enable_refuses_a_drive_that_does_not_get_there(
        backend_factory: Callable[..., CanBackend], word: int, message: str) -> None:
    b = backend_factory(start_stroke_m=START,
                        drive_bus_wrap=lambda bus: _ShowsStatusword(bus, word))
    b.connect()
    with pytest.raises(BackendError) as err:
        b.enable()
    assert str(err.value) == message
    with pytest.raises(BackendError, match="write in state enabling"):
        b.write(Setpoint(0.0, (0.1,) * 6, (0.0,) * 6, (1500.0,) * 6))
    # Nothing moved: every target stayed at the actual position; and the drives that did
    # get enabled are switched off again, not left holding.
    assert b.plant.positions_m() == pytest.approx(list(START), abs=1e-6)
    assert any(d.state is State402.OPERATION_ENABLED for d in b.group.drives.values())
    b.disable()
    assert all(d.state is State402.SWITCH_ON_DISABLED for d in b.group.drives.values())
