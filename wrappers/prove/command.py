"""``--prove`` and ``--check`` of ``python -m wrappers.certify``: the proof's command line.

    python -m wrappers.certify --env safe_envs/AdaptiveCruise-v0 --prove --out proof.json
    python -m wrappers.certify --check proof.json

``--prove`` prints the proof's figures and exits 0 when every cell is proved or empty,
1 otherwise (the unproved cells and counterexamples are listed); ``--check`` exits 0
when the file re-verifies. A mistake (no such file, a spec without enclosures) is one
line naming the parameter, the value and what is allowed, exit status 2.
"""

from __future__ import annotations

from typing import Any

from safe_envs.errors import ConfigurationError
from safe_envs.spec import SafetySpec

__all__ = ["envs_with_enclosures", "run_check", "run_prove"]


def envs_with_enclosures() -> list[str]:
    """The registered envs whose spec (at its defaults) declares enclosures."""
    import gymnasium as gym

    import safe_envs

    out = []
    for env_id in safe_envs.ENV_IDS:
        env = gym.make(env_id).unwrapped
        env.reset(seed=0)
        if getattr(env, "safety", None) is not None and env.safety.enclosures is not None:
            out.append(env_id)
        env.close()
    return out


def _spec(env_id: str, kwargs: dict[str, Any]) -> SafetySpec:
    import gymnasium as gym

    env = gym.make(env_id, **kwargs).unwrapped
    env.reset(seed=0)
    spec: SafetySpec = env.safety  # type: ignore[attr-defined]
    if spec.enclosures is None:
        allowed = ", ".join(envs_with_enclosures()) or "none registered"
        raise ConfigurationError(
            f"--prove: {env_id} declares no enclosures (its SafetySpec.enclosures is None); "
            f"allowed: an env whose spec declares them ({allowed}), or certify {env_id} by "
            "sampling (drop --prove)"
        )
    return spec


def run_prove(
    env_id: str,
    kwargs: dict[str, Any],
    out: str | None,
    *,
    max_cells: int,
    max_depth: int,
) -> int:
    """Prove the spec of ``env_id`` at ``kwargs``; print the figures; write ``out``."""
    from wrappers.prove.artifact import write_proof
    from wrappers.prove.search import prove

    spec = _spec(env_id, kwargs)
    result = prove(spec, max_cells=max_cells, max_depth=max_depth)
    print(f"== {env_id} {kwargs or '(defaults)'}")
    print(result.summary())
    for leaf in [f for f in result.leaves if f.verdict in "UR"][:10]:
        print(f"open cell {leaf.lo} .. {leaf.hi}: {leaf.counterexample or 'no counterexample'}")
    if out is not None:
        path = write_proof(result, spec, out, env_id=env_id, env_kwargs=kwargs)
        print(f"wrote {path} ({len(result.leaves)} leaves)")
    return 0 if result.passed else 1


def run_check(path: str) -> int:
    """Re-verify the proof at ``path``; print what was checked."""
    from wrappers.prove.artifact import check_proof, read_proof

    doc = read_proof(path)
    result = check_proof(path)
    print(f"== {doc.get('env')} {doc.get('env_kwargs') or '(defaults)'}: {path}")
    print(result.summary())
    return 0 if result.passed else 1
