"""Fixtures for the twin's tests."""

from __future__ import annotations

import pytest

from hil.config import Config
from hil.geometry import Platform
from hil.testing.twinruns import legged_config


@pytest.fixture(scope="session")
def leg_config() -> Config:
    return legged_config()


@pytest.fixture(scope="session")
def leg_platform(leg_config: Config) -> Platform:
    return Platform.from_config(leg_config)
