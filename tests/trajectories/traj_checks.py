"""Checks shared by the trajectory tests (fixtures: tests/conftest.py)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


def fd_rates(poses: Array, h: float) -> tuple[Array, Array, Array]:
    """Velocity, acceleration and jerk of sampled poses by finite differences."""
    return (
        np.diff(poses, 1, axis=0) / h,
        np.diff(poses, 2, axis=0) / h**2,
        np.diff(poses, 3, axis=0) / h**3,
    )


def assert_within_limits(poses: Array, h: float, limits: Any, rel: float = 1e-6) -> None:
    v, a, j = fd_rates(poses, h)
    for name, rates, lim in (
        ("velocity", v, limits.max_velocity),
        ("acceleration", a, limits.max_acceleration),
        ("jerk", j, limits.max_jerk),
    ):
        bound = np.asarray(lim) * (1 + rel) + 1e-9
        worst = np.abs(rates).max(axis=0)
        assert (worst <= bound).all(), f"{name}: {worst} exceeds {bound}"
