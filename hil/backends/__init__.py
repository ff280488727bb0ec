"""The one seam between the scheduler and whatever moves the legs.

Shaped like ros2_control's hardware interface: connect → enable → (write, read)
per tick → disable → close. Backends are found by name in :data:`REGISTRY` and
imported only when created, so a CAN run never imports pybullet and nothing
above this seam imports python-can or pybullet.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from hil.backends.base import Backend, BackendOptions, Feedback, Setpoint
from hil.config import Config
from hil.errors import InputError
from hil.geometry import Platform

__all__ = ["REGISTRY", "Backend", "BackendOptions", "Feedback", "Setpoint", "create_backend"]

# name → "module:Class"
REGISTRY: dict[str, str] = {
    "mirror": "hil.backends.mirror:MirrorBackend",
    "sim": "sim.backend:SimBackend",
    "can": "hil.canmaster.backend:CanBackend",
}


def create_backend(
    name: str, config: Config, platform: Platform, options: Mapping[str, Any] | None = None,
    **hooks: Any,
) -> Backend:
    """Construct the named backend (not yet connected). ``options`` become the backend's
    typed options (an unknown one refused in one line); ``hooks`` are what tests and the
    lab inject (the can backend's ``plant``, ``drive_bus_wrap``)."""
    target = REGISTRY.get(name)
    if target is None:
        raise InputError(f"unknown backend {name!r}; allowed: {', '.join(REGISTRY)}")
    module_name, cls_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise InputError(f"backend {name!r} is not available: {exc}") from None
    cls = getattr(module, cls_name)
    backend: Backend = cls(config, platform, BackendOptions(dict(options or {})), **hooks)
    return backend
