"""Which spec a proof is about: an env's (episode 0), or its parametric spec.

``python -m wrappers.certify --prove`` proves, and ``--check`` rebuilds, the spec of
``gym.make(env_id, **kwargs)`` after ``reset(seed=0)``, or with ``--parameters`` the
env's ``parametric_safety()`` (the certificate's parameters as constant state
coordinates). A spec without enclosures cannot be proved: one line says so.
"""

from __future__ import annotations

from typing import Any

from safe_envs.errors import ConfigurationError
from safe_envs.spec import SafetySpec

__all__ = ["env_spec", "envs_with_enclosures"]


def envs_with_enclosures() -> list[str]:
    """The registered envs whose spec (at its defaults) declares enclosures."""
    import gymnasium as gym

    import safe_envs

    out = []
    for env_id in safe_envs.ENV_IDS:
        env = gym.make(env_id).unwrapped
        env.reset(seed=0)
        spec = getattr(env, "safety", None)
        if spec is not None and spec.enclosures is not None:
            out.append(env_id)
        env.close()
    return out


def env_spec(env_id: str, kwargs: dict[str, Any], parameters: bool = False) -> SafetySpec:
    """The spec ``--prove`` proves: the env's (episode 0), or its ``parametric_safety()``.

    Raises:
        ConfigurationError: the env declares no parametric spec, or no enclosures.
    """
    import gymnasium as gym

    import safe_envs  # noqa: F401 - registers the envs

    env = gym.make(env_id, **kwargs).unwrapped
    env.reset(seed=0)
    spec: SafetySpec | None = env.safety  # type: ignore[attr-defined]
    if parameters:
        of = getattr(env, "parametric_safety", None)
        spec = of() if of is not None else None
        if spec is None:
            raise ConfigurationError(
                f"--parameters: {env_id} declares no parametric spec (parametric_safety() "
                "is None); allowed: an env that declares one (its parametric_safety() "
                "returns a spec), or drop --parameters"
            )
    assert spec is not None
    if spec.enclosures is None:
        allowed = ", ".join(envs_with_enclosures()) or "none registered"
        raise ConfigurationError(
            f"--prove: {env_id} declares no enclosures (its SafetySpec.enclosures is None); "
            f"allowed: an env whose spec declares them ({allowed}), or certify {env_id} by "
            "sampling (drop --prove)"
        )
    return spec
