"""Shared fixtures: the default config and platform, built once per test session."""

from __future__ import annotations

import pytest
from hypothesis import settings

from hil.config import Config, load_config
from hil.geometry import Platform

settings.register_profile("project", derandomize=True, deadline=None, max_examples=200)
settings.load_profile("project")


@pytest.fixture(scope="session")
def config() -> Config:
    return load_config()


@pytest.fixture(scope="session")
def platform(config: Config) -> Platform:
    return Platform.from_config(config)
