"""Fuzzing every command's argument parsing and input validation, in-process through
``hil.cli.main``: the exit code is a documented one, a refusal (2, or 3 with a message) is
one line on stderr, and nothing prints a traceback or an internal error.

Each command has a spec below: its options with values both good and bad, and pins that
keep it cheap and safe whatever else is drawn (argparse takes the last of a repeated
option, so a pin after the fuzzed words wins, one before them is only a default):

* run, demo: the stepped clock; run a tiny sequence when the backend is fuzzed;
  demo always ends on a refused --rate (a full demo is minutes, not a fuzz example);
* follow: a connection that never works (a UDP port this test holds, or a bad string),
  so it is refused at the feed, after all its own checks; --duration a fraction of a
  second all the same;
* feed-sim: only to 127.0.0.1 port 9 (discard), --duration a fraction of a second;
* servos: the in-process virtual bus and --duration a fraction of a second;
* soak, faults: --only always names one unknown part, so they stop at their checks;
* bench: --only is ``gc`` (a fraction of a second) or names an unknown section;
* nowhere a valid --rt-priority (the test process would become SCHED_FIFO), --gui only
  without a display, no network beyond 127.0.0.1. Files are all in a scratch directory
  that is also the working directory, so relative paths land there too.
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from hil.cli import COMMANDS
from hil.commands.feedsim import FAULTS, PROFILES  # whatever module they come from
from hil.config import load_config
from hil.errors import EXIT_USAGE
from hil.geometry import Platform
from hil.kinematics import ik_one
from tests.fuzz.clirun import check_documented, run_cli

PLATFORM = Platform.from_config(load_config())
NEUTRAL_LEGS = ",".join(f"{v:.6f}" for v in ik_one(PLATFORM, list(PLATFORM.neutral_pose)))

NUM = ["0", "-1", "1", "50", "nan", "inf", "-inf", "1e9", "x", "", "1e-9", "3"]
RATES = ["50", "20", "1", "0", "-1", "nan", "inf", "1e9", "x", "1001", "0.5"]
SMALL_S = ["0.05", "0.02", "0", "-1", "nan", "inf", "x", ""]  # durations: never a long one
RT = ["0", "-1", "100", "x", "1e3"]  # never a valid SCHED_FIFO priority
OUT = ["{tmp}/out", "{tmp}/blocker/out", "{good}", "out2", ""]
FILE_OUT = ["{tmp}/f.json", "{tmp}", "{tmp}/blocker/f.json", "f2.json", ""]
TRAJ = ["test1", "test1-fit", "test2", "spiral", "{seq}", "{badseq}", "{junk}", "nope", "{tmp}",
        "/nonexistent.toml", ""]
CAN_OPTS: dict[str, list[str] | None] = {
    "--interface": ["virtual", "socketcan", "nope", ""],
    "--channel": ["{channel}", "vcan0", ""],
    "--bitrate": ["500000", "1000000", "125000", "0", "-1", "x", "1e6"],
    "--can-log": ["{tmp}/c.asc", "{tmp}/c.blf", "{tmp}/c.log", "{tmp}/c.txt", "{tmp}",
                  "{tmp}/blocker/c.asc"],
    "--drives": ["inprocess", "external", "x"],
    "--twin": None, "--gui": None, "--snapshot": None,
}
RUN_OPTS: dict[str, list[str] | None] = {
    "--dof": ["3", "6", "4", "x"], "--rate": RATES, "--out": OUT,
    "--telemetry": ["full", "slim", "x"], "--quiet": None, "--rt-priority": RT,
    "--clock": ["sim", "wall", "x"],
}
KEYS = ["{key}", "{hexkey}", "{badkey}", "/nonexistent.key", "{tmp}", ""]
# Never "" (follow takes an empty connection for "the configured one").
OWNED_OR_BAD = ["udpin:127.0.0.1:{owned}", "udpin:127.0.0.1:{owned}", "bogus", "udpin:127.0.0.1:99999",
                "udpout:127.0.0.1", "tcp:127.0.0.1:", "udpin::1", "COM3,x",
                "/dev/nonexistent-mavlink,57600"]


class Spec:
    def __init__(self, options: dict[str, list[str] | None], *, positional: list[str] | None = None,
                 first: list[str] | None = None, prefix: tuple[str, ...] = (),
                 suffix: st.SearchStrategy[list[str]] | None = None, required: str | None = None
                 ) -> None:
        self.options = options  # flag -> values (None: a switch)
        self.required = required  # an option always given in well-formed examples
        self.positional = positional  # drawn among the options' words, or left out
        self.first = first  # drawn, always right after the command
        self.prefix = prefix  # pinned defaults, before the fuzzed words
        self.suffix = suffix  # pins after them


def unknown_plus(names: list[str]) -> st.SearchStrategy[list[str]]:
    """``--only`` naming at least one unknown entry, among known ones."""
    return st.lists(st.sampled_from(names), max_size=2).flatmap(
        lambda known: st.sampled_from(["nope", " ", "x,", "ALL"]).map(
            lambda bad: ["--only", ",".join([*known, bad])]))


RUN_B = {**RUN_OPTS, "--backend": ["mirror", "sim", "can", "bogus"], **CAN_OPTS}
SPECS: dict[str, Spec] = {
    "ik": Spec({"--pose": ["0,0,0.1,0,0,0", "-0.01,0,0.1,0,0,0", "0,0,nan,0,0,0", "1,2,3",
                           "0,0,0.1,0,0,0,0", "a,b,c,d,e,f", "0,0,0.5,0,0,0", "0,0,0.1,3,0,0",
                           "0,0,0.1,0,0,1e308", ""],
                "--poses": ["{poses}", "{junk}", "/nonexistent.csv", "{tmp}", "{good}", ""],
                "--euler": ["zyx", "xyz", "abc"], "--degrees": None, "--json": None}),
    "fk": Spec(required="--legs", options={
        "--legs": [NEUTRAL_LEGS, "0,0,0,0,0,0", "1,1,1,1,1,1", "0.3,0.3,0.3,0.3,0.3,nan", "1,2",
                   "-1,-1,-1,-1,-1,-1", "1e308,1,1,1,1,1", ""],
        "--euler": ["zyx", "xyz", "abc"], "--degrees": None, "--json": None}),
    "sizing": Spec({"--json": None}),
    "check": Spec({"--dof": ["3", "6", "4", "x"], "--rate": RATES, "--limits": None},
                  positional=TRAJ),
    # A: the trajectory fuzzed, on the mirror. B: the backend and its options fuzzed, on a
    # tiny sequence (a full trajectory on the drives or the twin is seconds).
    "run": Spec({**RUN_OPTS, "--no-park": None, "--repeat": ["1", "2", "0", "-1", "x"]},
                positional=TRAJ, suffix=st.just(["--clock", "sim", "--backend", "mirror"])),
    "run-backends": Spec(RUN_B, first=["{seq}"], suffix=st.just(["--clock", "sim"])),
    "plot": Spec({}, positional=["{tmp}/none", "{tmp}/empty", "{good}", "{tmp}/notele", ""]),
    "demo": Spec({**RUN_OPTS, "--backend": ["auto", "mirror", "sim", "can", "x"], **CAN_OPTS},
                 suffix=st.sampled_from(["0", "-1", "nan", "1e9", "x", "inf"]).map(
                     lambda r: ["--rate", r])),
    "follow": Spec({**RUN_B, "--source": ["1", "1:1", "0", "256", "1:x", "", "255:255"],
                    "--signing-key": KEYS, "--dof": ["3", "6", "4"], "--duration": SMALL_S,
                    "--loss-timeout": ["0.5", "0", "-1", "nan", "inf", "x"]},
                   first=OWNED_OR_BAD, prefix=("--duration", "0.05")),
    "feed-sim": Spec({"--profile": [*PROFILES, "nope", ""],
                      "--rate": ["50", "0", "-1", "nan", "inf", "1e9", "10000", "1e-9", "x"],
                      "--duration": SMALL_S, "--system-id": ["1", "0", "256", "x", "255"],
                      "--component-id": ["1", "0", "256", "x"], "--signing-key": KEYS,
                      "--fault": [*FAULTS, "nope", ""], "--fault-rate": ["2", "0", "-1", "nan",
                                                                          "inf", "1e9"],
                      "--quaternion": None, "--no-imu": None, "--seed": ["1", "-1", "x"]},
                     first=["udpout:127.0.0.1:9", "udpout:127.0.0.1:9", "bogus", "udpin:127.0.0.1:{owned}",
                            "udpout:127.0.0.1:99999", "tcp:127.0.0.1:",
                            "/dev/nonexistent-mavlink,57600"],
                     prefix=("--duration", "0.05")),
    "servos": Spec({"--interface": ["virtual", "nope", ""], "--channel": ["{channel}", ""],
                    "--bitrate": CAN_OPTS["--bitrate"],
                    "--nodes": ["1-6", "1,3,5", "1-3", "0", "1-200", "6-1", "x", "1,1", "", "127"],
                    "--tick-ms": ["1", "0", "0.05", "1000", "nan", "x", "10"],
                    "--duration": SMALL_S, "--twin": None, "--report": FILE_OUT,
                    "--rt-priority": RT},
                   prefix=("--interface", "virtual", "--channel", "{channel}", "--duration", "0.05")),
    "soak": Spec({"--sim-s": NUM, "--sim-rate": NUM, "--can-rate": NUM, "--wall-s": NUM,
                  "--wall-rate": NUM, "--out": OUT, "--rt-priority": ["0", "50", *RT]},
                 suffix=unknown_plus(["sim-can", "sim-twin", "wall-spiral", "wall-follow"])),
    "faults": Spec({"--fast": None, "--out": OUT},
                   suffix=unknown_plus(["emcy", "sigint", "drive-silent"])),
    # Read-only bus commands on an empty virtual bus: nothing answers, fast (no LSS, no wait).
    "can": Spec({"--interface": ["virtual", "nope", ""], "--channel": ["{channel}", ""],
                 "--bitrate": CAN_OPTS["--bitrate"], "--json": None, "--no-lss": None,
                 "--can-opt": ["fd=true", "x", "=1", "receive_own_messages=false", "bitrate=5", ""],
                 "--listen": ["0", "0.01", "-1", "nan", "inf", "x", "61"]},
                first=["scan"], prefix=("--listen", "0", "--no-lss", "--channel", "{channel}")),
    "can-probe": Spec({"--interface": ["virtual", "nope"], "--json": None, "--configure": None,
                       "--node": ["1", "0", "200", "x", "-1"], "--rate": RATES,
                       "--can-opt": ["fd=true", "x", ""]},
                      first=["probe"], prefix=("--channel", "{channel}")),
    "bench": Spec({"--json": FILE_OUT},
                  suffix=st.sampled_from(["gc", " gc", "gc,", "gc,nope", "GC", "nope"]).map(
                      lambda only: ["--only", only])),
}
ALL_FLAGS = sorted({f for s in SPECS.values() for f in s.options} | {"--help", "--config", "-h"})


def test_every_command_has_a_spec() -> None:
    assert set(COMMANDS) <= set(SPECS), f"fuzz these too: {sorted(set(COMMANDS) - set(SPECS))}"


@st.composite
def words(draw: st.DrawFn, spec: Spec) -> list[str]:
    """The fuzzed part of an argv: options (with, without or with an ``=`` value), the
    positional somewhere, and now and then a stray word or another command's flag."""
    out: list[str] = []
    flags = sorted(spec.options)
    # Half the examples well formed, so that they get past argparse to the command's checks.
    sloppy = draw(st.booleans())
    if spec.required is not None and not sloppy:
        out += [spec.required, draw(st.sampled_from(spec.options[spec.required] or []))]
    for _ in range(draw(st.integers(0, 5 if flags else 1))):
        choice = draw(st.integers(0, 9) if sloppy else st.integers(2, 9))
        if choice == 0 or not flags:
            if not sloppy:
                continue
            out.append(draw(st.sampled_from([*ALL_FLAGS, "junk", "-", "--", "-x"])))
            continue
        flag = draw(st.sampled_from(flags))
        values = spec.options[flag]
        if values is None:
            out.append(flag)
        elif choice == 1:
            out.append(flag)  # its value missing, or taken from the next word
        elif choice == 2:
            out.append(f"{flag}={draw(st.sampled_from(values))}")
        else:
            out += [flag, draw(st.sampled_from(values))]
    if spec.positional is not None and (not sloppy or draw(st.booleans())):
        out.insert(draw(st.integers(0, len(out))), draw(st.sampled_from(spec.positional)))
    return out


@st.composite
def argvs(draw: st.DrawFn, name: str) -> list[str]:
    spec = SPECS[name]
    command = {"run-backends": "run", "can-probe": "can"}.get(name, name)
    head: list[str] = []
    if draw(st.integers(0, 3)) == 0:
        head = ["--config", draw(st.sampled_from(["{good}", "{bad}", "{junk}", "/nonexistent.toml",
                                                  "{tmp}", ""]))]
    first = [draw(st.sampled_from(spec.first))] if spec.first is not None else []
    tail = draw(spec.suffix) if spec.suffix is not None else []
    return [*head, command, *first, *spec.prefix, *draw(words(spec)), *tail]


@pytest.fixture(autouse=True)
def _no_display(monkeypatch: pytest.MonkeyPatch) -> None:
    # --gui must be refused for the want of a display, never open a window here.
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)


@pytest.mark.parametrize("name", sorted(SPECS))
@given(data=st.data())
@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
def test_cli_arguments_give_documented_errors_only(name: str, data: st.DataObject) -> None:
    template = data.draw(argvs(name), label="argv")
    code, out, err, argv = run_cli(template)
    event(f"exit {code}" + (" (argparse)" if ": error:" in err else ""))  # --hypothesis-show-statistics
    check_documented(code, out, err, argv)


@pytest.mark.parametrize("argv", [
    ["ik", "--pose=-0.01,0,0.1,0,0,0"],
    ["follow", "udpin:127.0.0.1:{owned}", "--duration", "0.05"],
    ["feed-sim", "udpout:127.0.0.1:9", "--duration", "0.05"],
    ["servos", "--interface", "virtual", "--channel", "{channel}", "--duration", "0.02"],
    ["bench", "--only", "gc", "--json", "{tmp}/b.json"],
])
def test_the_pins_leave_working_commands(argv: list[str]) -> None:
    # The safe forms the fuzz relies on do what they say: these run (or, for follow on a
    # port in use, are refused at the feed) rather than fail earlier for another reason.
    code, out, err, real = run_cli(argv)
    check_documented(code, out, err, real)
    if argv[0] == "follow":
        assert code == EXIT_USAGE and "cannot open MAVLink connection" in err, err
    else:
        assert code == 0, (real, err)


# Found by this fuzz, and fixed: a serial connection raised ModuleNotFoundError (pyserial
# was no dependency); soak --sim-s inf raised OverflowError in plan_parts.


@pytest.mark.parametrize("argv", [["follow", "/dev/nonexistent-mavlink", "--duration", "0.05"],
                                  ["feed-sim", "/dev/nonexistent-mavlink", "--duration", "0.05"]])
def test_serial_connection_is_refused_in_one_line(argv: list[str]) -> None:
    code, out, err, real = run_cli(argv)
    check_documented(code, out, err, real)
    assert code == EXIT_USAGE


@pytest.mark.parametrize("flag", ["--sim-s", "--wall-s"])
def test_soak_infinite_duration_is_refused_in_one_line(flag: str) -> None:
    code, out, err, real = run_cli(["soak", flag, "inf", "--only", "nope"])
    check_documented(code, out, err, real)
    assert code == EXIT_USAGE
