"""One error hierarchy for the whole bridge.

Every error carries the process exit code the CLI uses for it, so a refusal
anywhere maps to one documented code (see README, "Exit codes").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

EXIT_OK = 0
EXIT_FAULT = 1  # a fault during a run; the run ended in a controlled stop
EXIT_USAGE = 2  # bad input: arguments, config, files; nothing moved
EXIT_UNREACHABLE = 3  # a pose or trajectory outside the workspace; nothing moved
EXIT_INTERRUPTED = 4  # SIGINT/SIGTERM: returned home and disabled
EXIT_BACKEND = 5  # the backend could not be brought up; nothing moved


class StewartError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code: int = EXIT_FAULT


class InputError(StewartError, ValueError):
    """A value, file or argument that is refused before anything moves."""

    exit_code = EXIT_USAGE


class ConfigError(InputError):
    """A configuration key with a bad value, an unknown key, or a malformed file."""


class WorkspaceError(StewartError):
    """A pose or trajectory that leaves the workspace (stroke, joint cones, singularity)."""

    exit_code = EXIT_UNREACHABLE


class ConvergenceError(StewartError):
    """Forward kinematics did not converge: there is no pose to return."""

    exit_code = EXIT_UNREACHABLE


class PlanningError(InputError):
    """A trajectory that cannot be planned within the limits as asked."""


class BackendError(StewartError):
    """Bring-up, I/O or state problem below the backend seam."""

    exit_code = EXIT_BACKEND


@dataclass(frozen=True)
class FaultRecord:
    """One fault of a run as the summary keeps it beside its text (``fault_records``):
    what kind of stop it was, and for a drive's its node and error code, so that what
    reads a summary compares fields, never searches the text.

    Kinds: ``drive`` (a drive's fault or its loss: node and CiA code), ``stall`` (the
    host held the loop past ``max_stall_s``), ``guard`` (the workspace guard refused a
    setpoint), ``source`` (the motion source could give none), ``backend`` (bring-up or
    I/O), ``internal`` (a bug, stopped safely), ``shutdown`` (while disabling).
    ``link``: for the loss of the master's own adapter, which way failed (``send`` or
    ``receive``).
    """

    kind: str
    text: str
    node: int | None = None
    code: int | None = None
    link: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "node": self.node, "code": self.code, "text": self.text,
                "link": self.link}


class DriveFault(BackendError):
    """A drive reported or caused a fault during motion.

    ``node`` is the drive's node id (or leg number for non-CAN backends),
    ``code`` its error code, ``meaning`` the decoded text.
    """

    exit_code = EXIT_FAULT

    def __init__(self, node: int, code: int, meaning: str, *, link: str | None = None) -> None:
        super().__init__(f"node {node}: fault 0x{code:04X} ({meaning})")
        self.node = node
        self.code = code
        self.meaning = meaning
        self.link = link  # the master's adapter failed: "send" or "receive"

    def record(self) -> FaultRecord:
        return FaultRecord("drive", str(self), self.node, self.code, self.link)


class Interrupted(StewartError):
    """The operator asked the run to stop (SIGINT/SIGTERM)."""

    exit_code = EXIT_INTERRUPTED
