"""Where a training run's time goes: the env steps (with the shield) and the policy's forwards.

:func:`time_parts` sums, while active, the wall time of the calls that a shield
can make slower in an SB3 on-policy run (``benchmarks/train_overhead.py``
attributes the shield's training overhead with it):

* ``"env steps"``: the vector env's step (``DummyVecEnv.step_wait`` or the
  native adapter's :meth:`train.vec_env.GymnasiumVecEnv.step_wait`: the env
  steps, the shield's filter and ``info["shield"]`` when shielded, the resets,
  the copy or split of the infos) and the logging callback
  (:meth:`train.callbacks.SafetyLogger._on_step`);
* ``"forwards"``: the policy's forward passes (``ActorCriticPolicy.forward``),
  which PPO and A2C call only while collecting rollouts (their updates call
  ``evaluate_actions``): the same computation with and without a shield, so
  extra time there is the shield's indirect cost (its code and data evicting the
  policy's from the caches), within the run-to-run noise.

The methods are patched on their classes for the duration and restored after.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["PARTS", "time_parts"]

#: the parts :func:`time_parts` sums, in the order of its counters
PARTS = ("env steps", "forwards")


@contextlib.contextmanager
def time_parts() -> Iterator[list[int]]:
    """While active, ``spent[i]`` sums the nanoseconds spent in ``PARTS[i]`` (reset it freely)."""
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.callbacks import SafetyLogger
    from train.vec_env import GymnasiumVecEnv

    spent = [0] * len(PARTS)
    patched = [
        (DummyVecEnv, "step_wait", 0),
        (GymnasiumVecEnv, "step_wait", 0),
        (SafetyLogger, "_on_step", 0),
        (ActorCriticPolicy, "forward", 1),
    ]
    saved = [cls.__dict__[name] for cls, name, _ in patched]  # each defined on its class

    def timed(method: Callable[..., Any], slot: int) -> Callable[..., Any]:
        def run(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter_ns()
            try:
                return method(*args, **kwargs)
            finally:
                spent[slot] += time.perf_counter_ns() - t0

        return run

    for (cls, name, slot), method in zip(patched, saved, strict=True):
        setattr(cls, name, timed(method, slot))
    try:
        yield spent
    finally:
        for (cls, name, _), method in zip(patched, saved, strict=True):
            setattr(cls, name, method)
