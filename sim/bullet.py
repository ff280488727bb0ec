"""The one place pybullet is imported, with its console chatter kept off stdout.

pybullet prints from C (its build time on import, the solver switch, URDF
warnings) straight to file descriptor 1, which would corrupt the JSON or
tables a command prints there; :func:`quiet` sends those lines to /dev/null.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator
from typing import Any


def _flush_c_stdio() -> None:
    # C stdio buffers when stdout is a pipe; flush it while still redirected,
    # or the text would come out later on the real stdout.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Send file descriptor 1 to /dev/null for the duration (Python's stdout too)."""
    # C code writes to descriptor 1 whatever Python's sys.stdout is (a test
    # runner may have replaced it), so that descriptor is the one redirected.
    fd = 1
    try:
        os.fstat(fd)
    except OSError:
        yield
        return
    with contextlib.suppress(OSError, ValueError):
        sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            try:
                yield
            finally:
                with contextlib.suppress(OSError, ValueError):
                    sys.stdout.flush()
                _flush_c_stdio()
                os.dup2(saved, fd)
    finally:
        os.close(saved)


with quiet():
    import pybullet

bullet: Any = pybullet
