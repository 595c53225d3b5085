"""The reference (nominal) policy of an environment: what a safety filter corrects.

Each env declares its own safety-blind controller ``k(x)`` (chapter eq. 9.33)
through :meth:`safe_envs.interface.SafeEnv.nominal_policy`; the controller
classes live in the env's module. :func:`nominal_policy` is the generic way to
get it from a (possibly wrapped) env.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from safe_envs.interface import safe_env

__all__ = ["nominal_policy"]


def nominal_policy(env: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The env's reference policy ``obs -> action`` (``env`` may be wrapped).

    ``env.unwrapped.nominal_policy()``; a ``TypeError`` if the env does not
    declare the :class:`~safe_envs.interface.SafeEnv` interface.
    """
    try:
        base = safe_env(env)
    except TypeError as exc:
        raise TypeError(f"no nominal policy: {exc}; pass your own policy callable") from None
    return base.nominal_policy()
