"""``--prove`` and ``--check`` of ``python -m wrappers.certify``: the proof's command line.

    python -m wrappers.certify --env safe_envs/AdaptiveCruise-v0 --prove --out proof.json
    python -m wrappers.certify --check proof.json
    python -m wrappers.certify --env safe_envs/AdaptiveCruise-v0 --prove --parameters

``--parameters`` proves the env's ``parametric_safety()`` spec instead: the
certificate's parameters as constant state coordinates, one proof for a whole range.

``--prove`` prints the proof's figures and exits 0 when every cell is proved or empty,
1 otherwise (the unproved cells and counterexamples are listed); ``--check`` exits 0
when the file re-verifies. A mistake (no such file, a spec without enclosures) is one
line naming the parameter, the value and what is allowed, exit status 2.
"""

from __future__ import annotations

from typing import Any

from wrappers.prove.specs import env_spec

__all__ = ["run_check", "run_prove"]


def run_prove(
    env_id: str,
    kwargs: dict[str, Any],
    out: str | None,
    *,
    max_cells: int,
    max_depth: int,
    parameters: bool = False,
) -> int:
    """Prove the spec of ``env_id`` at ``kwargs``; print the figures; write ``out``."""
    from wrappers.prove.artifact import write_proof
    from wrappers.prove.search import prove

    spec = env_spec(env_id, kwargs, parameters)
    result = prove(spec, max_cells=max_cells, max_depth=max_depth)
    print(f"== {env_id} {kwargs or '(defaults)'}")
    print(result.summary())
    for leaf in [f for f in result.leaves if f.verdict in "UR"][:10]:
        print(f"open cell {leaf.lo} .. {leaf.hi}: {leaf.counterexample or 'no counterexample'}")
    if out is not None:
        path = write_proof(
            result, spec, out, env_id=env_id, env_kwargs=kwargs, parameters=parameters
        )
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
