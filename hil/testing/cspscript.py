"""The scripted CSP run of one drive, in the shared vector format (``vectors/frames.txt``).

Recorded, not written by hand: the CAN master (:class:`hil.canmaster.backend.CanBackend`,
lockstep, six in-process virtual drives on a virtual bus, the default config at
``RATE_HZ``) brings the drives up and runs ``test2``; everything node ``NODE``'s C core
is given (each frame on the bus, each ``drive_process`` call, each new sensor reading)
and everything it sends is written down as it happens. So the bring-up is the master's
own: NMT reset communication, boot-up, identity reads, the SDO configuration of
:func:`hil.canmaster.plan.configuration_steps` in its order with its read-backs, NMT
start, the 402 walk and the ramp-in; then ``CYCLES`` SYNC cycles of test2's setpoints.

After that the script goes on with the master's frame builders and controlwords on the
same bus (the six drives held where they are, node ``NODE`` scripted): a setpoint jump
past the following-error window (a fault, EMCY 0x8611), the master's fault-reset walk
(``TOWARDS_ENABLED``: fault reset, shutdown, switch on, enable at the actual position),
a ramp, the master's quick stop (controlword 0x0002 at the held targets) on the 0x6085
ramp the master configured, then disable voltage and NMT stop.

Phases are marked in the script by ``# phase: NAME`` comments.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from unittest import mock

from firmware_proto import virtual_drive
from firmware_proto.binding import DriveCore
from firmware_proto.frames import Frame
from hil.backends.base import BackendOptions, Setpoint
from hil.canmaster import frames as fr
from hil.canmaster import objects as od
from hil.canmaster.backend import CanBackend
from hil.config import Config, load_config
from hil.geometry import Platform
from hil.kinematics import ik_one
from hil.pwm import pulses_us
from trajectories.library import build

NODE = 1
RATE_HZ = 100.0
CYCLES = 1000
TRAJECTORY = "test2"
CASE = "csp_run_test2"
PHASES = ("bring-up", "enable", "test2", "fault", "fault-reset", "ramp", "quick-stop", "disable")


def _hex(frame: Frame) -> str:
    return " ".join([f"{frame.cob_id:03X}", *(f"{b:02X}" for b in frame.data)])


@dataclass
class Recording:
    lines: list[str] = field(default_factory=list)
    syncs: dict[str, int] = field(default_factory=dict)  # SYNCs node NODE received, by phase
    phase: str = ""

    def mark(self, phase: str) -> None:
        self.phase = phase
        self.syncs.setdefault(phase, 0)
        self.lines.append(f"# phase: {phase}")

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


class _RecordingCore(DriveCore):
    """Node NODE's core: every input and output written down in the vector format."""

    def __init__(self, rec: Recording, node_id: int, serial: int) -> None:
        super().__init__(node_id, serial)
        self._rec = rec
        self._pos: int | None = None
        rec.lines.append(f"case {CASE}")
        rec.lines.append(f"init {node_id} {serial:X}")
        # The boot-up is sent by drive_init: listed right after it, handed on at the next pop.
        self._pending = super().pop_tx()
        rec.lines += [f"tx {_hex(f)}" for f in self._pending]

    def rx(self, frame: Frame) -> None:
        if frame.flags != 0:
            raise ValueError(f"frame {frame} has flags {frame.flags}: the vector format has none")
        self._rec.lines.append(f"rx {_hex(frame)}")
        if frame.cob_id == 0x080:
            self._rec.syncs[self._rec.phase] = self._rec.syncs.get(self._rec.phase, 0) + 1
        super().rx(frame)
        self._log_tx()

    def process(self, elapsed_us: int) -> None:
        self._rec.lines.append(f"time {elapsed_us}")
        super().process(elapsed_us)
        self._log_tx()

    def set_position_counts(self, counts: int) -> None:
        if counts != self._pos:
            self._rec.lines.append(f"pos {counts}")
            self._pos = counts
        super().set_position_counts(counts)

    def _log_tx(self) -> None:
        sent = super().pop_tx()
        self._rec.lines += [f"tx {_hex(f)}" for f in sent]
        self._pending += sent

    def pop_tx(self) -> list[Frame]:
        out, self._pending = self._pending + super().pop_tx(), []
        return out


@contextlib.contextmanager
def _recording_node(rec: Recording) -> Iterator[None]:
    def make(node_id: int, serial: int = 0) -> DriveCore:
        return _RecordingCore(rec, node_id, serial) if node_id == NODE else DriveCore(node_id, serial)

    with mock.patch.object(virtual_drive, "DriveCore", make):
        yield


def record(cycles: int = CYCLES, rate_hz: float = RATE_HZ) -> Recording:
    """Run the master on the virtual drives and return node NODE's script."""
    config = load_config(None).replace("scheduler", rate_hz=rate_hz)
    platform = Platform.from_config(config)
    traj = build(TRAJECTORY, config, platform, rate_hz=rate_hz)
    home = [float(h) for h in platform.home_leg_m]
    period = 1.0 / rate_hz
    rec = Recording()
    rec.lines += [
        f"# The scripted CSP run of node {NODE}: generated by hil.testing.cspscript",
        f"# from the CAN master in lockstep ({rate_hz:g} Hz, six in-process drives, default",
        f"# config), {cycles} SYNC cycles of {TRAJECTORY}, then a fault, its reset, a quick stop.",
    ]
    with _recording_node(rec):
        rec.mark("bring-up")
        b = CanBackend(config, platform, BackendOptions(
            {"channel": f"cspscript-{uuid.uuid4().hex[:12]}", "clock": "sim"}))
        try:
            b.connect()
            rec.mark("enable")
            b.enable()
            rec.mark("test2")
            for k in range(cycles):
                t = k * period
                pose, _, _ = traj.sample(t)
                lengths = ik_one(platform, [float(v) for v in pose])
                stroke = tuple(lengths[i] - home[i] for i in range(6))
                b.write(Setpoint(t, stroke, (0.0,) * 6, tuple(pulses_us(list(stroke), config.pwm,
                                                                        config.actuator))))
                b.read(t)
            _scripted_tail(b, rec, config)
        finally:
            b.close()
    return rec


def _scripted_tail(b: CanBackend, rec: Recording, config: Config) -> None:
    """Fault, reset, ramp, quick stop, disable: the master's frames, scripted for node NODE."""
    assert b.network is not None and b.local is not None
    net, local = b.network, b.local
    drives = local.group.drives
    core = drives[NODE].core
    period = b.period_s
    hb_every = max(1, round(config.can.heartbeat_period_s / period))
    held = {n: d.core.read(0x6064) for n, d in drives.items()}
    tick = 0

    def cycle(cw: int, target: int) -> int:
        """One cycle as the master makes it: RPDO1 to every node, SYNC, the period; returns
        node NODE's statusword from its TPDO."""
        nonlocal tick
        if tick % hb_every == 0:
            net.send_frame(fr.heartbeat(config.can.master_node_id, od.HB_OPERATIONAL))
        tick += 1
        for n in drives:
            net.send_frame(fr.rpdo1(n, cw if n == NODE else od.CW_ENABLE_OPERATION,
                                    target if n == NODE else held[n]))
        net.send_frame(fr.sync())
        local.step(period)
        net.pump()
        return int(core.read(0x6041))

    rec.mark("fault")
    target = core.read(0x6064)
    for _ in range(5):
        cycle(od.CW_ENABLE_OPERATION, target)
    window = core.read(0x6065)
    cycle(od.CW_ENABLE_OPERATION, target + 2 * window)  # a jump: past the following-error window
    for _ in range(5):
        cycle(od.CW_ENABLE_OPERATION, target)
    rec.mark("fault-reset")
    sw = core.read(0x6041)
    for _ in range(20):  # the master's walk (power.walk_to_enabled): one step per cycle
        state = od.decode_statusword(sw)
        if state is od.State402.OPERATION_ENABLED:
            break
        target = core.read(0x6064)  # target = actual for the enable
        sw = cycle(od.TOWARDS_ENABLED.get(state, od.CW_SHUTDOWN), target)
    rec.mark("ramp")
    step = round(0.05 * period * 1e6)  # 0.05 m/s of stroke, 1 count = 1 um
    for _ in range(30):
        target += step
        cycle(od.CW_ENABLE_OPERATION, target)
    rec.mark("quick-stop")
    hold = core.read(0x6064)
    for _ in range(60):  # the master's quick stop: controlword 0x0002 at the held target
        cycle(od.CW_QUICK_STOP, hold)
    rec.mark("disable")
    for _ in range(5):
        cycle(od.CW_DISABLE_VOLTAGE, hold)
    net.send_frame(fr.nmt(od.NMT_STOP, NODE))
    local.step(period)
    net.pump()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Write the scripted CSP run of one drive.")
    ap.add_argument("out", type=Path, help="the script to write (vector format)")
    ap.add_argument("--cycles", type=int, default=CYCLES)
    a = ap.parse_args(argv)
    rec = record(a.cycles)
    a.out.write_text(rec.text())
    print(f"{a.out}: {len(rec.lines)} lines, SYNCs by phase {rec.syncs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
