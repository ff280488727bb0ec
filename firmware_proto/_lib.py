"""Find and load the host build of the drive core (a plain C shared library).

``pip install`` compiles it as the extension file ``firmware_proto/_drive*.so``
(see ``setup.py``); ``make -C firmware_proto host`` builds
``firmware_proto/build/libstewartdrive.so`` for work on the C side.
``STEWART_DRIVE_LIB`` overrides both; otherwise the newest of the two wins, so
an editable install whose extension predates a C change still runs the C that
``make host`` just built.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
import os
from functools import cache
from pathlib import Path

from hil.errors import BackendError

_HERE = Path(__file__).resolve().parent

u8, u16, u32, i32, i64 = ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_int32, ctypes.c_int64
vp = ctypes.c_void_p
P = ctypes.POINTER


def candidates() -> list[Path]:
    env = os.environ.get("STEWART_DRIVE_LIB")
    if env:
        return [Path(env)]
    found = [_HERE / f"_drive{suffix}" for suffix in importlib.machinery.EXTENSION_SUFFIXES]
    found.append(_HERE / "build" / "libstewartdrive.so")
    present = sorted((p for p in found if p.is_file()), key=lambda p: p.stat().st_mtime, reverse=True)
    return present or found


def _declare(lib: ctypes.CDLL) -> None:
    sig: dict[str, tuple[type | None, list[type]]] = {
        "host_drive_size": (u32, []),
        "host_drive_init": (None, [vp, u8, u32]),
        "host_drive_rx": (None, [vp, u32, u8, P(u8), u8]),
        "host_drive_process": (None, [vp, u32]),
        "host_drive_set_position": (None, [vp, i32]),
        "host_drive_pop_tx": (ctypes.c_int, [vp, P(u16), P(u8), P(u8)]),
        "host_drive_pulse_ns": (u32, [vp]),
        "host_drive_fault_output": (ctypes.c_int, [vp]),
        "host_drive_nmt_state": (u8, [vp]),
        "host_drive_402_state": (u8, [vp]),
        "host_drive_read": (u32, [vp, u16, u8, P(u32)]),
        "host_drive_write": (u32, [vp, u16, u8, u32, u8]),
        "host_od_entry": (
            ctypes.c_int,
            [u16, P(u16), P(u8), P(u8), P(u16), P(u8), P(i64), P(i64), P(i64), P(ctypes.c_char_p)],
        ),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args


@cache
def load(path: str | None = None) -> ctypes.CDLL:
    """The loaded library; ``path`` forces one file (the EDS tool uses it)."""
    tried = [Path(path)] if path else candidates()
    for p in tried:
        if p.is_file():
            try:
                lib = ctypes.CDLL(str(p))
            except OSError as exc:
                raise BackendError(f"cannot load drive core {p}: {exc}") from exc
            _declare(lib)
            return lib
    names = ", ".join(str(p) for p in tried)
    raise BackendError(
        f"drive core library not found (tried {names}); reinstall with "
        "'pip install -e .' or run 'make -C firmware_proto host'"
    )
