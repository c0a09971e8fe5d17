"""Shared fixtures: designs are cached per session, they are pure."""

from __future__ import annotations

import functools

import pytest

import flatinput as fi


@functools.lru_cache(maxsize=None)
def cached_design(name: str, backend: str = "auto"):
    return fi.design(fi.load_model(name), backend=backend)


@pytest.fixture(scope="session")
def pendulum():
    return cached_design("pendulum")
