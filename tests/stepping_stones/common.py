"""What the SteppingStones tests share: a fixed layout and the env built from its class.

The env is built from its class (the registration lives in ``safe_envs/__init__.py``); the
registry-wide tests (``tests/test_envs.py``, ``tests/test_wrappers.py``,
``tests/test_env_interface.py``) run on it once it is registered.
"""

from __future__ import annotations

from typing import Any

from safe_envs.stepping_stones import SteppingStonesEnv

#: a layout whose second stone lies where the fixed-step gait (0.55 m steps) cannot land:
#: stone 1 spans [0.25, 0.45] (the stance foot starts 0.1 m behind stone 0's front edge)
LAYOUT = [(-1.0, 0.0, 0.0), (0.25, 0.45, 0.02), (0.65, 0.9, -0.01), (1.1, 1.35, 0.0)]


def make_env(**kwargs: Any) -> SteppingStonesEnv:
    """A :class:`SteppingStonesEnv` of ``kwargs`` (built from its class)."""
    return SteppingStonesEnv(**kwargs)
