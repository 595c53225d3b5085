"""Shared fixtures: headless rendering and the registered environment ids."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import pytest

import safe_envs

ENV_IDS = sorted(safe_envs.ENV_IDS)


@pytest.fixture(params=ENV_IDS, ids=lambda e: e.split("/")[-1])
def env_id(request: pytest.FixtureRequest) -> str:
    return request.param
