"""Build hook: compile the drive firmware core into firmware_proto/_drive*.so.

The file is a plain C shared library (no Python API); firmware_proto._lib loads
it with ctypes. setuptools builds it on every install, editable or not, so
there is no manual compile step. Metadata lives in pyproject.toml.
"""

from pathlib import Path

from setuptools import Extension, setup

FW = Path("firmware_proto")
SOURCES = [*sorted(str(p) for p in (FW / "core" / "src").glob("*.c")), str(FW / "host" / "host_drive.c")]

setup(
    ext_modules=[
        Extension(
            "firmware_proto._drive",
            sources=SOURCES,
            include_dirs=[str(FW / "core" / "include"), str(FW / "host")],
            depends=sorted(str(p) for p in FW.glob("**/*.h")),
            extra_compile_args=["-std=c99", "-O2", "-Wall", "-Wextra"],
        )
    ],
)
